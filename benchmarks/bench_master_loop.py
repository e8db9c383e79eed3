"""Benchmark: the master's per-step cost, this tree's loop against another revision's.

Run from the project folder::

    .venv/bin/python benchmarks/bench_master_loop.py               # against git's main
    .venv/bin/python benchmarks/bench_master_loop.py --baseline REV --reps 15 --json FILE

The baseline is ``orchestrator/lic/master.py`` as it is at ``REV`` (``git show``), loaded as
a module of this tree's ``lic`` package beside :mod:`lic.master`. Both masters get their own
:class:`~lic.master.CoSimulation` on the same two FMUs (built into ``build/`` if needed) and
run the same trial of the default scenario (learning off, so every trial does the same work)
for each case (Gauss-Seidel; Jacobi; Gauss-Seidel with measurement noise), alternating
baseline and tree in ABBA order so that a loaded machine slows them alike. The figures are
the stepping loop's cost per sample (the FMI calls and the master's Python, not the reset
and initialisation), as wall time (``TrialRecord.wall_time_s / N``) and as the thread's CPU
time over the same span (each master's clock read through ``time.thread_time`` in a second
trial: on a shared machine the CPU time does not count the waits for a core); the median
and the minimum over the repetitions of each, and the ratio tree / baseline of the medians.
Every pair of records is checked to be bit-identical.

A second part prices the loops themselves, without the FMUs: each master's loop runs on
stand-in FMUs whose ``fmi2GetReal``/``fmi2SetReal``/``fmi2DoStep`` are a C function that
returns at once (libc's ``labs`` of a NULL component, i.e. ``fmi2OK``), ABBA, thread CPU
time; the difference per step is the master's own Python, which the noise of a shared
machine hides in the first part. Nothing here asserts a time.
"""
from __future__ import annotations

import argparse
import ctypes
import importlib.util
import json
import os
import statistics
import subprocess
import sys
import time
import types
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

CASES = {
    "gauss-seidel": {},
    "jacobi": {"master": {"algorithm": "jacobi"}, "controller": {"lead": 2}},
    "gauss-seidel+noise": {"noise": {"position_std": 1e-5, "velocity_std": 2e-3,
                                     "force_std": 0.5}},
}
"""Scenario overrides of the default (the paper's experiment) per case."""

_THREAD_CLOCK = types.SimpleNamespace(perf_counter=time.thread_time)
"""Put in place of a master module's ``time``: its trial clock then reads CPU time."""


def baseline_master(revision: str):
    """``lic.master`` as it is at ``revision``, as the module ``lic._baseline_master``."""
    import lic.master

    source = subprocess.run(["git", "show", f"{revision}:orchestrator/lic/master.py"], cwd=ROOT,
                            check=True, capture_output=True, text=True).stdout
    spec = importlib.util.spec_from_loader("lic._baseline_master", loader=None)
    module = importlib.util.module_from_spec(spec)
    module.__package__ = "lic"
    module.__file__ = f"{revision}:orchestrator/lic/master.py"
    sys.modules[spec.name] = module
    exec(compile(source, module.__file__, "exec"), module.__dict__)
    # one FMI logger callback per process (see lic.master._LogRouter): share this tree's
    module._ROUTER = lic.master._log_router()
    return module


class _StandInFmu:
    """An FMU whose FMI functions return ``fmi2OK`` at once (libc's ``labs`` of NULL)."""

    def __init__(self):
        libc = ctypes.CDLL(None)
        self.component = self.component_p = None
        # libc["labs"] is a new function object each time: the doStep one gets its argtypes
        self._get_real_p, self._set_real_p, self._do_step_p = (libc["labs"] for _ in range(3))
        for function in (self._get_real_p, self._set_real_p, self._do_step_p):
            function.restype = ctypes.c_int
        self._do_step_p.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double,
                                    ctypes.c_int]

    def references(self, names):
        return (ctypes.c_uint * len(names))(*range(len(names))), ctypes.c_size_t(len(names))

    def fail(self, call, status):
        raise RuntimeError(f"stand-in FMU: {call} returned {status}")


def _loop_of(module, algorithm: str, n: int, h: float, noise):
    """A callable running ``module``'s stepping loop for one trial on stand-in FMUs."""
    cosim = module.CoSimulation.__new__(module.CoSimulation)
    cosim.algorithm = algorithm
    cosim.controller, cosim.plant = _StandInFmu(), _StandInFmu()
    if hasattr(cosim, "_calls"):                       # the loop over ORDERINGS
        calls = cosim._calls(n, h, noise)
        return lambda: cosim._step(n, h, calls)
    buf, rows = cosim._buffer(n)                       # the two inline loops before it
    return lambda: cosim._loop(n, h, rows, buf, noise)


def loop_overhead(base, tree, reps: int) -> dict:
    """The loops' own cost per step [us] (thread CPU time, minimum and median of ``reps``)."""
    from lic.scenario import default_scenario
    from lic.trial import MeasurementNoise

    scenario = default_scenario()
    n, h = scenario.grid.samples, scenario.grid.step_size
    out = {}
    for case, overrides in CASES.items():
        s = scenario.with_overrides(overrides)
        noise = MeasurementNoise(s.noise, s.seed, 0, n)
        loops = {"baseline": _loop_of(base, s.master, n, h, noise),
                 "tree": _loop_of(tree, s.master, n, h, noise)}
        times = {"baseline": [], "tree": []}
        for rep in range(reps):
            for label in (("baseline", "tree") if rep % 2 == 0 else ("tree", "baseline")):
                start = time.thread_time()
                loops[label]()
                times[label].append((time.thread_time() - start) / n * 1e6)
        r = out[case] = {f"{label}_{stat}_us": fn(v) for label, v in times.items()
                         for stat, fn in (("min", min), ("median", statistics.median))}
        r["difference_min_us"] = r["tree_min_us"] - r["baseline_min_us"]
        print(f"{case:20s} loop alone: baseline {r['baseline_min_us']:.3f}, tree "
              f"{r['tree_min_us']:.3f} us/step (min of {reps}); medians "
              f"{r['baseline_median_us']:.3f}, {r['tree_median_us']:.3f}; tree - baseline "
              f"{r['difference_min_us']:+.3f} us/step", flush=True)
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", default="main", help="git revision of the baseline (main)")
    parser.add_argument("--reps", type=int, default=15, help="ABBA repetitions per case (15)")
    parser.add_argument("--build-dir", default=str(ROOT / "build"), help="FMU build folder")
    parser.add_argument("--json", metavar="FILE", help="also write the numbers as JSON")
    args = parser.parse_args(argv)

    import lic.master as tree
    from lic.build import build_fmus
    from lic.scenario import default_scenario
    from lic_controller.memory import default_store

    paths = build_fmus(args.build_dir)
    base = baseline_master(args.baseline)
    out = {"baseline": args.baseline, "reps": args.reps, "cases": {},
           "load_average_before": os.getloadavg()}
    for case, overrides in CASES.items():
        scenario = default_scenario().with_overrides(overrides)
        height = scenario.contact_heights()[0]
        n = scenario.grid.samples
        masters = {}
        for label, module in (("baseline", base), ("tree", tree)):
            masters[label] = module.CoSimulation(
                paths["controller"], paths["plant"], controller_name=f"bench-loop-{label}-{case}",
                plant_name=f"bench-plant-{label}-{case}", algorithm=scenario.master)
        wall = {"baseline": [], "tree": []}
        cpu = {"baseline": [], "tree": []}
        modules = {"baseline": base, "tree": tree}
        try:
            for label, cosim in masters.items():      # warm-up, not counted
                cosim.run_trial(scenario, 0, height, learning=False)
            for rep in range(args.reps):
                order = ("baseline", "tree") if rep % 2 == 0 else ("tree", "baseline")
                records = {}
                for label in order:
                    module = modules[label]
                    rec = masters[label].run_trial(scenario, 0, height, learning=False)
                    wall[label].append(rec.wall_time_s / n)
                    module.time = _THREAD_CLOCK        # the same span, in CPU time
                    try:
                        again = masters[label].run_trial(scenario, 0, height, learning=False)
                    finally:
                        module.time = time
                    cpu[label].append(again.wall_time_s / n)
                    records[label] = rec
                for signal, data in records["tree"].signals().items():
                    if not np.array_equal(data, getattr(records["baseline"], signal)):
                        raise SystemExit(f"{case}: the two masters' {signal} differ")
        finally:
            for label, cosim in masters.items():
                cosim.close()
                default_store.forget(f"bench-loop-{label}-{case}")
        c = out["cases"][case] = {}
        for clock, values in (("wall", wall), ("cpu", cpu)):
            med = {label: statistics.median(v) for label, v in values.items()}
            c[clock] = {"baseline_us_per_step": med["baseline"] * 1e6,
                        "tree_us_per_step": med["tree"] * 1e6,
                        "ratio_tree_over_baseline": med["tree"] / med["baseline"],
                        "baseline_min_us": min(values["baseline"]) * 1e6,
                        "tree_min_us": min(values["tree"]) * 1e6,
                        "baseline_us_all": [v * 1e6 for v in values["baseline"]],
                        "tree_us_all": [v * 1e6 for v in values["tree"]]}
            r = c[clock]
            print(f"{case:20s} {clock:4s} median baseline {r['baseline_us_per_step']:7.2f}, tree "
                  f"{r['tree_us_per_step']:7.2f} us/step, ratio {r['ratio_tree_over_baseline']:.4f}"
                  f"; min {r['baseline_min_us']:.2f}, {r['tree_min_us']:.2f} us/step; "
                  f"{args.reps} reps", flush=True)
    out["loop_alone"] = loop_overhead(base, tree, max(args.reps, 30))
    out["load_average_after"] = os.getloadavg()
    print(f"load average before {' '.join(f'{v:.2f}' for v in out['load_average_before'])}, "
          f"after {' '.join(f'{v:.2f}' for v in out['load_average_after'])} "
          f"({os.cpu_count()} CPUs)")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
