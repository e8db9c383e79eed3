"""Benchmark: a long learning run costs the same per trial at its end as at its start, and
its results folder stays bounded.

Run from the project folder::

    .venv/bin/python benchmarks/bench_long_run.py                         # 20,000 trials
    .venv/bin/python benchmarks/bench_long_run.py --trials 2000 --window 200 --json FILE

It runs the default scenario in-process (:func:`lic.experiment.run_scenario`, engine
``in-process``) with ``samples = 244`` (one second per trial) for ``--trials`` trials into a
results folder with its memory file, exactly as ``lic run --engine in-process`` does (every
trial committed to the memory file, its line appended to ``trials.jsonl``, the time series
of the kept trials, ``summary.json`` at its bounded rate, the plots at the end). The
per-trial time is the wall time from one trial's record to the next (the trial, its commit
and its record: all a trial costs); the figures are the mean and median of the first and
of the last ``--window`` trials and their ratio, which should be at most ``1.2``
(``--limit``), and the size of each file in the folder. The exit status is 1 if the ratio
is above the limit (the numbers are still printed). The CPU time of the process is shown
beside the wall time: on a shared machine, waiting for a core inflates wall time alike at
both ends.
"""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import platform
import shutil
import statistics
import sys
import tempfile
import time


def folder_sizes(out: Path) -> dict:
    """Bytes of every file in the results folder (and in its subfolders), and the total."""
    sizes = {}
    for path in sorted(out.rglob("*")):
        if path.is_file():
            sizes[str(path.relative_to(out))] = path.stat().st_size
    sizes["total"] = sum(sizes.values())
    return sizes


def run(trials: int, samples: int, out: Path) -> dict:
    from lic.experiment import run_scenario
    from lic.scenario import default_scenario

    scenario = default_scenario().with_overrides({"trial": {"samples": samples, "trials": trials}})
    stamps, cpu, compute, load = [], [], [], []

    def on_trial(record, metrics):
        stamps.append(time.perf_counter())
        cpu.append(time.process_time())
        compute.append(metrics["wall_time_s"])
        if len(stamps) % 1000 == 0:
            load.append(os.getloadavg()[0])

    start, cpu_start = time.perf_counter(), time.process_time()
    result = run_scenario(scenario, engine="in-process", out_dir=out,
                          memory_file=str(out / "memory.json"), keep_records=False,
                          on_trial=on_trial)
    total = time.perf_counter() - start
    wall = [b - a for a, b in zip([start] + stamps[:-1], stamps)]
    process = [b - a for a, b in zip([cpu_start] + cpu[:-1], cpu)]
    return {"wall": wall, "cpu": process, "compute": compute,
            "overhead": [w - c for w, c in zip(wall, compute)], "load": load, "total_s": total,
            "result": result}


def window(values: list, n: int) -> dict:
    return {"mean_ms": 1e3 * statistics.fmean(values[:n]), "median_ms": 1e3 * statistics.median(values[:n]),
            "last_mean_ms": 1e3 * statistics.fmean(values[-n:]),
            "last_median_ms": 1e3 * statistics.median(values[-n:])}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trials", type=int, default=20_000)
    parser.add_argument("--samples", type=int, default=244)
    parser.add_argument("--window", type=int, default=1000,
                        help="trials compared at the start and at the end (default 1000)")
    parser.add_argument("--limit", type=float, default=1.2,
                        help="largest ratio last / first window (default 1.2)")
    parser.add_argument("--out", type=Path, help="results folder (default: a temporary one, removed)")
    parser.add_argument("--json", type=Path, help="write the figures here")
    args = parser.parse_args(argv)
    if args.trials < 2 * args.window:
        parser.error("--trials must be at least twice --window")
    keep = args.out is not None
    out = args.out or Path(tempfile.mkdtemp(prefix="lic-long-run-")) / "run"
    if out.exists():
        parser.error(f"--out {out} exists; give a new folder")
    try:
        measured = run(args.trials, args.samples, out)
        sizes = folder_sizes(out)
        control_dir = Path(tempfile.mkdtemp(prefix="lic-long-run-control-")) / "run"
        try:     # a fresh run right after: the machine as it is at the long run's end
            control = run(args.window, args.samples, control_dir)
        finally:
            shutil.rmtree(control_dir.parent, ignore_errors=True)
    finally:
        if not keep:
            shutil.rmtree(out.parent, ignore_errors=True)
    wall, cpu = window(measured["wall"], args.window), window(measured["cpu"], args.window)
    compute = window(measured["compute"], args.window)
    overhead = window(measured["overhead"], args.window)
    blocks = [1e3 * statistics.fmean(measured["wall"][i:i + 1000])
              for i in range(0, len(measured["wall"]), 1000)]
    ratio = wall["last_mean_ms"] / wall["mean_ms"]
    cpu_ratio = cpu["last_mean_ms"] / cpu["mean_ms"]
    fresh = {"wall_mean_ms": 1e3 * statistics.fmean(control["wall"]),
             "cpu_mean_ms": 1e3 * statistics.fmean(control["cpu"])}
    report = {
        "trials": args.trials, "samples": args.samples, "window": args.window,
        "wall_per_trial": wall, "cpu_per_trial": cpu, "stepping_per_trial": compute,
        "record_per_trial": overhead, "wall_ms_per_1000_trials": blocks,
        "load_average_per_1000_trials": measured["load"], "ratio_last_first_wall": ratio,
        "ratio_last_first_cpu": cpu_ratio, "total_wall_s": measured["total_s"],
        "fresh_run_after": fresh,
        "ratio_last_fresh_wall": wall["last_mean_ms"] / fresh["wall_mean_ms"],
        "ratio_last_fresh_cpu": cpu["last_mean_ms"] / fresh["cpu_mean_ms"],
        "folder_bytes": sizes, "limit": args.limit,
        "machine": {"python": platform.python_version(), "cpus": os.cpu_count(),
                    "load_average": list(os.getloadavg())},
    }
    n = args.window
    print(f"{args.trials} trials of {args.samples} samples in-process, {measured['total_s']:.0f} s")
    print(f"per trial, first {n}: wall {wall['mean_ms']:.2f} ms mean, {wall['median_ms']:.2f} ms "
          f"median; cpu {cpu['mean_ms']:.2f} ms mean")
    print(f"per trial, last {n}:  wall {wall['last_mean_ms']:.2f} ms mean, "
          f"{wall['last_median_ms']:.2f} ms median; cpu {cpu['last_mean_ms']:.2f} ms mean")
    print(f"  of which the trial's stepping: first {compute['mean_ms']:.2f} ms, last "
          f"{compute['last_mean_ms']:.2f} ms; the rest (commit, record, bookkeeping): first "
          f"{overhead['mean_ms']:.2f} ms, last {overhead['last_mean_ms']:.2f} ms")
    print(f"last / first: wall {ratio:.3f}, cpu {cpu_ratio:.3f} (limit {args.limit})")
    print(f"a fresh run of {n} trials right after: wall {fresh['wall_mean_ms']:.2f} ms, cpu "
          f"{fresh['cpu_mean_ms']:.2f} ms per trial; last {n} of the long run / fresh: wall "
          f"{report['ratio_last_fresh_wall']:.3f}, cpu {report['ratio_last_fresh_cpu']:.3f}")
    print("wall per trial [ms], mean of each 1000 trials: "
          + " ".join(f"{b:.1f}" for b in blocks))
    print("load average (1 min) after each 1000 trials: "
          + " ".join(f"{x:.1f}" for x in measured["load"]))
    print(f"results folder: {sizes['total'] / 1e6:.2f} MB")
    for name, size in sizes.items():
        if name != "total":
            print(f"  {name:32s} {size / 1e3:10.1f} kB")
    if args.json:
        args.json.write_text(json.dumps(report, indent=2) + "\n")
    return 0 if ratio <= args.limit else 1


if __name__ == "__main__":
    sys.exit(main())
