"""Benchmark: the master's per-step cost, this tree's loop against another revision's.

Run from the project folder::

    .venv/bin/python benchmarks/bench_master_loop.py               # against git's main
    .venv/bin/python benchmarks/bench_master_loop.py --baseline REV --reps 15 --json FILE

The baseline is ``orchestrator/lic/master.py`` as it is at ``REV`` (``git show``), loaded as
a module of this tree's ``lic`` package beside :mod:`lic.master`. Both masters get their own
:class:`~lic.master.CoSimulation` on the same two FMUs (built into ``build/`` if needed) and
run the same trial of the default scenario (learning off, so every trial does the same work)
for each case (Gauss-Seidel; Jacobi; Gauss-Seidel with measurement noise), alternating
baseline and tree in ABBA order so that a loaded machine slows them alike. The figure is the
stepping loop's wall time per sample (``TrialRecord.wall_time_s / N``: the FMI calls and the
master's Python, not the reset and initialisation); the median over the repetitions of each,
and their ratio (tree / baseline). Every pair of records is checked to be bit-identical.
Nothing here asserts a time.
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import os
import statistics
import subprocess
import sys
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
        per_step = {"baseline": [], "tree": []}
        try:
            for label, cosim in masters.items():      # warm-up, not counted
                cosim.run_trial(scenario, 0, height, learning=False)
            for rep in range(args.reps):
                order = ("baseline", "tree") if rep % 2 == 0 else ("tree", "baseline")
                records = {}
                for label in order:
                    rec = masters[label].run_trial(scenario, 0, height, learning=False)
                    per_step[label].append(rec.wall_time_s / n)
                    records[label] = rec
                for signal, data in records["tree"].signals().items():
                    if not np.array_equal(data, getattr(records["baseline"], signal)):
                        raise SystemExit(f"{case}: the two masters' {signal} differ")
        finally:
            for label, cosim in masters.items():
                cosim.close()
                default_store.forget(f"bench-loop-{label}-{case}")
        medians = {label: statistics.median(v) for label, v in per_step.items()}
        out["cases"][case] = {
            "baseline_us_per_step": medians["baseline"] * 1e6,
            "tree_us_per_step": medians["tree"] * 1e6,
            "ratio_tree_over_baseline": medians["tree"] / medians["baseline"],
            "ratio_per_pair_median": statistics.median(
                t / b for t, b in zip(per_step["tree"], per_step["baseline"])),
            "baseline_us_all": [v * 1e6 for v in per_step["baseline"]],
            "tree_us_all": [v * 1e6 for v in per_step["tree"]],
        }
        c = out["cases"][case]
        print(f"{case:20s} baseline {c['baseline_us_per_step']:7.2f} us/step, tree "
              f"{c['tree_us_per_step']:7.2f} us/step, ratio {c['ratio_tree_over_baseline']:.4f} "
              f"(median of pair ratios {c['ratio_per_pair_median']:.4f}), {args.reps} reps")
    out["load_average_after"] = os.getloadavg()
    print(f"load average before {' '.join(f'{v:.2f}' for v in out['load_average_before'])}, "
          f"after {' '.join(f'{v:.2f}' for v in out['load_average_after'])} "
          f"({os.cpu_count()} CPUs)")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
