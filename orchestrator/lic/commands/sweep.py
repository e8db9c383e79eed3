"""``lic sweep``: a parameter sweep of whole learning runs on a Dask cluster."""
from __future__ import annotations

import sys


def register(sub):
    p = sub.add_parser(
        "sweep", help="run learning runs over a grid, list or random samples of parameters",
        description="Run every run of a sweep spec (TOML) as a task on a Dask cluster: a local "
                    "cluster of worker processes by default, or the cluster at --scheduler. "
                    "Writes one row per run to DIR/sweep.parquet (and sweep.csv) as runs finish "
                    "and a summary plot DIR/sweep.png; re-running into the same DIR skips the "
                    "finished runs. Exit status 0 if every run is ok, 1 if any diverged or "
                    "failed, 2 for a bad spec.")
    p.add_argument("spec", metavar="SPEC.toml", help="sweep spec (see the README, 'Parameter sweeps')")
    p.add_argument("--out", metavar="DIR", help="sweep folder (default: results/sweep-<name>)")
    p.add_argument("--workers", type=int, metavar="N",
                   help="worker processes of the local cluster (default: one per CPU)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="address of a running Dask scheduler, e.g. tcp://host:8786")
    p.add_argument("--keep-runs", action="store_true",
                   help="also write each run's `lic run` results folder to DIR/runs/<run_id>")
    p.add_argument("--analyze", action="store_true",
                   help="add the linear-analysis columns (lic.analysis) to each row")
    p.add_argument("--engine", choices=("fmu", "in-process"),
                   help="override the spec's engine (default: fmu)")
    p.add_argument("--build-dir", metavar="DIR",
                   help="build the FMUs here once and copy them to each worker "
                        "(default: each worker builds its own)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args) -> int:
    from lic.sweep import SweepSpecError, load_spec, plan_runs, run_sweep

    if args.workers is not None and args.workers < 1:
        raise SweepSpecError(f"--workers = {args.workers} is invalid; allowed: an integer >= 1")
    spec = load_spec(args.spec)
    out = args.out or f"results/sweep-{spec.name}"
    where = args.scheduler or f"a local cluster of {args.workers or 'one per CPU'} worker(s)"
    print(f"sweep {spec.name}: {len(plan_runs(spec))} runs over {', '.join(spec.parameters)} "
          f"on {where} -> {out}")
    try:
        result = run_sweep(spec, out, workers=args.workers, scheduler=args.scheduler,
                           keep_runs=args.keep_runs, analyze=args.analyze,
                           progress=not args.no_progress, build_dir=args.build_dir,
                           engine=args.engine)
    except KeyboardInterrupt:
        print(f"lic sweep: the finished runs are in {out}/sweep.parquet; run the same command "
              "again to resume", file=sys.stderr)
        raise
    table = result.table
    print(f"{len(result.executed)} run(s) executed, {len(result.skipped)} resumed; "
          f"{result.failed} of {len(table)} not ok")
    for _, row in table[table["status"] != "ok"].iterrows():
        print(f"  {row['run_id']} {row['status']}: {row['error']}")
    print(f"table: {result.out_dir / 'sweep.parquet'}" + (f", plot: {result.plot}" if result.plot else ""))
    return 1 if result.failed else 0

