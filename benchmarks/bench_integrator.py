"""The plant's integrator: trajectory error against a reference solution, and cost per trial.

Run from the project folder::

    .venv/bin/python benchmarks/bench_integrator.py                   # trials 0 and 29, 5 reps
    .venv/bin/python benchmarks/bench_integrator.py --trials 0-29     # every trial of a run
    .venv/bin/python benchmarks/bench_integrator.py --callgrind       # + instruction counts
    .venv/bin/python benchmarks/bench_integrator.py --stiffness 35000 --trials 0
    .venv/bin/python benchmarks/bench_integrator.py --json out.json --markdown
    .venv/bin/python benchmarks/bench_integrator.py --compare rk4:8 dop853:1:1e-11

What it does:

1. runs the scenario (default: the paper's experiment) in-process and records the torque
   sequence ``T_j`` of the trials asked for (trial 0: feedback only; a late trial: learned);
2. replays each sequence, the torque held over every sample, through a reference solution:
   :func:`scipy.integrate.solve_ivp` (DOP853, ``rtol = 1e-12``, ``atol = 1e-14``) on the
   model of :func:`scara_plant.dynamics.accelerations`, restarted at every sample and at
   the contact crossing ``z1 = X_s`` (an event), so that no step straddles a kink; checked
   against a second reference (Radau at the same tolerance);
3. replays the same sequence through the plant core with every method and number of
   sub-steps of the table, and reports the largest ``|z1 - z1_ref|`` [m],
   ``|θ2 - θ2_ref|``, ``|θ3 - θ3_ref|`` [rad] over the trials and samples;
4. the cost of a replayed trial (``set_torque``, ``acceleration``, ``step`` for each
   sample, as the master calls them): wall time, the candidates interleaved and repeated
   (median) for the compiled and the Python kernels; with ``--callgrind`` also the
   instructions (``valgrind --tool=callgrind``, repeatable under load) of the kernels
   alone and of the whole replay loop (a run replaying nothing subtracted).

``--compare A B`` instead runs the scenario's trials closed-loop in-process with the
integration settings ``A`` and ``B`` and reports how far every recorded signal of ``B`` is
from ``A`` and the RMS impedance error (36) of the first and last trial with each: what a
change of the integrator does to the results (the FMUs reproduce the in-process run).

Nothing here asserts; ``tests/test_plant_integrator.py`` checks the default's bound on a
shorter replay.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
from pathlib import Path
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = Path(__file__).resolve().parents[1]
CANDIDATES = (("rk4", 4, 0.0), ("rk4", 8, 0.0), ("rk4", 16, 0.0), ("rk4", 32, 0.0),
              ("dp5", 2, 0.0), ("dp5", 3, 0.0), ("dp5", 4, 0.0), ("dp5", 8, 0.0),
              ("rk6", 2, 0.0), ("rk6", 3, 0.0), ("rk6", 4, 0.0), ("rk6", 8, 0.0),
              ("dop853", 1, 0.0), ("dop853", 2, 0.0), ("dop853", 3, 0.0), ("dop853", 4, 0.0),
              ("dop853", 1, 1e-9), ("dop853", 1, 1e-10), ("dop853", 1, 1e-11),
              ("dop853", 1, 1e-12), ("dop853", 1, 1e-13))
"""(method, sub-steps per sample (the fewest, with a tolerance), tolerance) compared by
default."""


# -- inputs and the reference solution ----------------------------------------------------------
def recorded_inputs(scenario, trials) -> list[dict]:
    """Torque sequences of an in-process run of ``scenario``: ``[{trial, contact_height, T}]``
    for each trial in ``trials`` (the run goes up to the last of them)."""
    from lic.reference_run import run_in_process
    records = run_in_process(scenario, trials=max(trials) + 1)
    return [{"trial": k, "contact_height": records[k].contact_height, "T": records[k].T.copy()}
            for k in trials]


def reference_solution(robot, env, x0, torques, h, method="DOP853", rtol=1e-12, atol=1e-14):
    """Positions ``X`` at ``t_0 .. t_N`` for the torques held over each sample, shape (N+1, 3).

    :func:`scipy.integrate.solve_ivp` on ``(q, q̇)' = (q̇, q̈)`` with
    :func:`scara_plant.dynamics.accelerations`, from rest at ``x0``; a new solve at every
    sample (the torque jumps there) and at every crossing of ``z1 = X_s`` (a terminal event:
    the contact force (6) has a kink there), so no step straddles a discontinuity of the
    model's derivatives.
    """
    import numpy as np
    from scipy.integrate import solve_ivp
    from scara_plant.dynamics import accelerations

    xs = env.contact_height
    tau = [0.0, 0.0, 0.0]

    def rhs(t, y):
        a, _ = accelerations(robot, env, y[:3], y[3:], tau)
        return [y[3], y[4], y[5], a[0], a[1], a[2]]

    def surface(t, y):
        return y[0] - xs
    surface.terminal = True

    events = surface if env.contact_stiffness != 0.0 else None
    y = np.array([*x0, 0.0, 0.0, 0.0], dtype=float)
    out = [y[:3].copy()]
    for u in torques:
        tau[:] = [float(v) for v in u]
        t = 0.0
        while True:
            sol = solve_ivp(rhs, (t, h), y, method=method, rtol=rtol, atol=atol, events=events)
            if sol.status != 1:  # reached h
                y = sol.y[:, -1].copy()
                break
            # on the surface: go on from the event's state with z1 = X_s; a step of 1e-12 s
            # first so that the event at the start is not found again
            t, y = float(sol.t_events[0][0]), sol.y_events[0][0].copy()
            y[0] = xs
            nudge = min(h, t + 1e-12)
            y = solve_ivp(rhs, (t, nudge), y, method=method, rtol=rtol, atol=atol).y[:, -1].copy()
            t = nudge
            if t >= h:
                break
        out.append(y[:3].copy())
    return np.array(out)


# -- the plant core replaying a torque sequence ------------------------------------------------
def replay(robot, env, x0, torques, h, kernels):
    """Positions (N+1 lists of 3) and the wall time [s] of the plant core stepping ``torques``."""
    from scara_plant.plant import ScaraPlant
    plant = ScaraPlant(robot, env, x0, kernels=kernels)
    positions = [plant.q]
    start = time.perf_counter()
    for u in torques:
        plant.set_torque(u)
        plant.acceleration
        plant.step(h)
        positions.append(plant.q)
    return positions, time.perf_counter() - start


def counted_evaluations(robot, env, x0, torques, h, methods) -> float:
    """``q̈`` evaluations per sample of a replay: the Python kernels run with a ``tanh`` that
    counts its calls (three per evaluation when all joints have Coulomb friction)."""
    import math
    from scara_plant import kernels as source
    from scara_plant.native import Kernels
    if not all(robot.coulomb_friction):
        return float("nan")
    calls = [0]

    def tanh(x):
        calls[0] += 1
        return math.tanh(x)
    namespace = {"cos": math.cos, "sin": math.sin, "tanh": tanh}
    exec(compile(source.python_source(methods), "<counted kernels>", "exec"), namespace)
    counting = Kernels("python", namespace["acc"],
                       {t.name: namespace[f"step_{t.name}"] for t in methods})
    replay(robot, env, x0, torques, h, counting)
    return calls[0] / 3 / len(torques)


def bench_kernels(methods, directory):
    """The compiled kernels with ``methods`` (built into ``directory``), or ``None``."""
    from scara_plant import native
    if native.build_library(directory, methods=methods) is None:
        return None
    return native.load_library(directory, methods=methods)


def _child(args) -> None:
    """``--child FILE METHOD N TOL SAMPLES BACKEND``: a replay for callgrind (imports only the
    plant core)."""
    from scara_plant import native
    from scara_plant.integrators import METHODS
    from scara_plant.parameters import EnvironmentParameters, ScaraParameters
    path, method, n, tol, samples, backend = args
    job = json.loads(Path(path).read_text())
    robot = ScaraParameters(**{k: tuple(v) if isinstance(v, list) else v
                               for k, v in job["robot"].items()},
                            substeps=int(n), integrator=method, tolerance=float(tol))
    env = EnvironmentParameters(**job["environment"])
    methods = [METHODS[m] for m in job["methods"]]
    kernels = native.load_library(job["library"], methods) if backend == "native" \
        else native.python_kernels(methods)
    if kernels is None:
        raise SystemExit(f"no library in {job['library']}")
    replay(robot, env, job["x0"], job["T"][:int(samples)], job["h"], kernels)


def callgrind_counts(job_file: Path, candidate, samples: int, backend: str,
                     kernels_only: bool) -> int:
    """Instructions of one replay under ``valgrind --tool=callgrind`` (whole process, or
    only inside the compiled kernels' calls with ``kernels_only``)."""
    with tempfile.TemporaryDirectory(prefix="bench-callgrind-") as tmp:
        out = Path(tmp) / "callgrind.out"
        cmd = ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}"]
        if kernels_only:
            # callgrind attributes the kernels' own code to libffi's call trampoline (the
            # library has no debug information): count what runs inside ffi_call, i.e. the
            # kernels, the libm functions they call and libffi's few instructions per call
            cmd += ["--toggle-collect=ffi_call"]
        method, n, tol = candidate
        cmd += [sys.executable, str(Path(__file__).resolve()), "--child", str(job_file), method,
                str(n), repr(tol), str(samples), backend]
        subprocess.run(cmd, check=True, capture_output=True, cwd=ROOT)
        totals = re.search(r"^(?:totals|summary):\s*(\d+)", out.read_text(), re.M)
        return int(totals.group(1))


# -- the benchmark -----------------------------------------------------------------------------
def _parse_trials(text: str) -> list[int]:
    trials = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        trials += list(range(int(lo), int(hi) + 1)) if hi else [int(lo)]
    return trials


def _parse_candidate(text: str):
    method, n, *tol = text.split(":")
    return method, int(n), float(tol[0]) if tol else 0.0


def run(args) -> dict:
    import numpy as np
    from lic.scenario import default_scenario, load_scenario
    from scara_plant import native
    from scara_plant.integrators import METHODS

    scenario = load_scenario(args.config) if args.config else default_scenario()
    if args.stiffness is not None:
        scenario = scenario.with_overrides({"environment": {"contact_stiffness": args.stiffness}})
    trials = _parse_trials(args.trials)
    h, x0 = scenario.grid.step_size, scenario.trajectory.initial_position()
    candidates = [_parse_candidate(c) for c in args.candidates.split(",")] \
        if args.candidates else list(CANDIDATES)

    t0 = time.perf_counter()
    inputs = recorded_inputs(scenario, trials)
    print(f"recorded {len(inputs)} trial(s) in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    refs, check = [], []
    for rec in inputs:
        env = scenario.environment_for(rec["contact_height"])
        t0 = time.perf_counter()
        refs.append(reference_solution(scenario.robot, env, x0, rec["T"], h))
        ref_s = time.perf_counter() - t0
        if not args.no_check:
            other = reference_solution(scenario.robot, env, x0, rec["T"], h, method="Radau")
            check.append(np.max(np.abs(other - refs[-1]), axis=0))
        print(f"reference of trial {rec['trial']}: {ref_s:.1f} s", file=sys.stderr)

    workdir = Path(tempfile.mkdtemp(prefix="bench-integrator-"))
    try:
        methods = [METHODS[m] for m in dict.fromkeys(c[0] for c in candidates)]
        compiled = bench_kernels(methods, workdir / "lib")
        python = native.python_kernels(methods)
        rows = {c: {"method": c[0], "substeps": c[1], "tolerance": c[2],
                    "error": [0.0, 0.0, 0.0], "native_s": [], "python_s": []} for c in candidates}
        robots = {c: dataclasses.replace(scenario.robot, integrator=c[0], substeps=c[1],
                                         tolerance=c[2]) for c in candidates}
        for rec, ref in zip(inputs, refs):
            env = scenario.environment_for(rec["contact_height"])
            torques = rec["T"].tolist()
            for c in candidates:
                positions, _ = replay(robots[c], env, x0, torques, h, compiled or python)
                err = np.max(np.abs(np.array(positions) - ref), axis=0)
                rows[c]["error"] = np.maximum(rows[c]["error"], err).tolist()
        # cost: the first trial's sequence, the candidates interleaved, repeated
        env0 = scenario.environment_for(inputs[0]["contact_height"])
        torques0 = inputs[0]["T"].tolist()
        for c in candidates:
            rows[c]["evaluations_per_sample"] = counted_evaluations(robots[c], env0, x0, torques0,
                                                                    h, methods)
        for rep in range(args.reps):
            for c in candidates:
                if compiled is not None:
                    rows[c]["native_s"].append(replay(robots[c], env0, x0, torques0, h, compiled)[1])
                if rep < args.python_reps:
                    rows[c]["python_s"].append(replay(robots[c], env0, x0, torques0, h, python)[1])
        for row in rows.values():
            for key in ("native_s", "python_s"):
                row[key] = statistics.median(row[key]) if row[key] else None
        if args.callgrind and compiled is not None:
            if shutil.which("valgrind") is None:
                raise SystemExit("--callgrind: valgrind is not installed")
            job = workdir / "job.json"
            job.write_text(json.dumps({
                "robot": {k: v for k, v in dataclasses.asdict(scenario.robot).items()
                          if k not in ("substeps", "integrator", "tolerance")},
                "environment": dataclasses.asdict(env0), "x0": list(x0), "h": h,
                "T": torques0, "library": str(workdir / "lib"),
                "methods": [t.name for t in methods]}))
            n_samples = len(torques0)
            idle = callgrind_counts(job, candidates[0], 0, "native", False)
            for c in candidates:
                row = rows[c]
                row["callgrind_kernels"] = callgrind_counts(job, c, n_samples, "native", True)
                row["callgrind_loop"] = callgrind_counts(job, c, n_samples, "native", False) - idle
                print(f"callgrind {c}: {row['callgrind_kernels']:,} / {row['callgrind_loop']:,}",
                      file=sys.stderr)
    finally:
        shutil.rmtree(workdir, ignore_errors=True)

    return {"scenario": scenario.name, "trials": trials,
            "contact_stiffness": scenario.environment.contact_stiffness,
            "samples": scenario.grid.samples, "step_size": h,
            "reference": {"method": "DOP853", "rtol": 1e-12, "atol": 1e-14,
                          "radau_difference": (np.max(check, axis=0).tolist() if check else None)},
            "load_average": list(os.getloadavg()), "python": sys.version.split()[0],
            "compiled": compiled is not None,
            "rows": list(rows.values())}


def compare_closed_loop(scenario, a, b, trials: int) -> dict:
    """Closed-loop in-process runs with integration settings ``a`` and ``b``
    (``(method, substeps, tolerance)``): per signal the largest difference relative to the
    signal's largest magnitude (per joint, then the worst joint and trial), the RMS
    impedance error of the first and the last trial, and the largest relative difference of
    the RMS impedance error over all trials and joints."""
    import numpy as np
    from lic.metrics import trial_metrics
    from lic.reference_run import run_in_process
    from lic.trial import SIGNALS
    runs = []
    for method, n, tol in (a, b):
        robot = dataclasses.replace(scenario.robot, integrator=method, substeps=n, tolerance=tol)
        runs.append(run_in_process(dataclasses.replace(scenario, robot=robot), trials=trials))
    diff = {}
    for ra, rb in zip(*runs):
        for name in SIGNALS:
            x, y = getattr(ra, name), getattr(rb, name)
            scale = np.max(np.abs(x), axis=0)
            scale[scale == 0.0] = 1.0
            rel = float(np.max(np.max(np.abs(y - x), axis=0) / scale))
            diff[name] = max(diff.get(name, 0.0), rel)
    rms = [np.array([trial_metrics(scenario, r)["rms_impedance_error"] for r in run]) for run in runs]
    return {"a": a, "b": b, "trials": trials, "max_relative_difference": diff,
            "rms_impedance_error": {label: {k: r[k].tolist() for k in (0, trials - 1)}
                                    for label, r in zip(("a", "b"), rms)},
            "rms_impedance_error_max_relative_difference":
                float(np.max(np.abs(rms[1] - rms[0]) / rms[0]))}


def markdown(result: dict) -> str:
    """The table of error against cost."""
    cg = any("callgrind_kernels" in r for r in result["rows"])
    head = ["method", "sub-steps", "tolerance", "q̈ evals / sample", "max err z1 [m]",
            "max err θ2 [rad]",
            "max err θ3 [rad]", "compiled [ms/trial]", "Python [ms/trial]"]
    if cg:
        head += ["kernel instr. / trial", "loop instr. / trial"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in result["rows"]:
        ms = lambda v: "–" if v is None else f"{v * 1e3:.1f}"  # noqa: E731
        cells = [r["method"], str(r["substeps"]) + ("+" if r["tolerance"] else ""),
                 f"{r['tolerance']:g}" if r["tolerance"] else "–",
                 f"{r['evaluations_per_sample']:.2f}",
                 *(f"{e:.1e}" for e in r["error"]), ms(r["native_s"]), ms(r["python_s"])]
        if cg:
            cells += [f"{r.get('callgrind_kernels', 0) / 1e6:.1f} M",
                      f"{r.get('callgrind_loop', 0) / 1e6:.1f} M"]
        lines.append("| " + " | ".join(cells) + " |")
    ref = result["reference"]
    lines.append("")
    lines.append(f"Trials {result['trials']} of `{result['scenario']}` (K_s = "
                 f"{result['contact_stiffness']:g} N/m, {result['samples']} samples); reference "
                 f"{ref['method']} rtol {ref['rtol']:g}, atol {ref['atol']:g}"
                 + (", Radau at the same tolerance within "
                    + " / ".join(f"{v:.1e}" for v in ref["radau_difference"])
                    if ref["radau_difference"] else "")
                 + f"; load average {' '.join(f'{v:.2f}' for v in result['load_average'])}.")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", help="scenario TOML (default: the paper's experiment)")
    parser.add_argument("--trials", default="0,29", help="trials to replay, e.g. 0,29 or 0-29")
    parser.add_argument("--stiffness", type=float, help="override environment.contact_stiffness")
    parser.add_argument("--candidates",
                        help="method:substeps[:tolerance],... (default: the table's)")
    parser.add_argument("--reps", type=int, default=5, help="timing repetitions (compiled)")
    parser.add_argument("--python-reps", type=int, default=3, help="timing repetitions (Python)")
    parser.add_argument("--callgrind", action="store_true", help="also count instructions")
    parser.add_argument("--no-check", action="store_true", help="skip the Radau reference")
    parser.add_argument("--json", help="write the results here")
    parser.add_argument("--markdown", action="store_true", help="print the table as markdown")
    parser.add_argument("--compare", nargs=2, metavar=("A", "B"),
                        help="closed-loop runs with settings method:substeps[:tolerance] A and B")
    parser.add_argument("--compare-trials", type=int, default=30, help="trials of --compare")
    parser.add_argument("--child", nargs=6, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        _child(args.child)
        return 0
    if args.compare:
        from lic.scenario import default_scenario, load_scenario
        scenario = load_scenario(args.config) if args.config else default_scenario()
        result = compare_closed_loop(scenario, *(_parse_candidate(c) for c in args.compare),
                                     args.compare_trials)
        if args.json:
            Path(args.json).write_text(json.dumps(result, indent=1))
        print(json.dumps(result, indent=1))
        return 0
    result = run(args)
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1))
    print(markdown(result) if args.markdown else json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
