"""``lic sweep``: a parameter sweep of whole learning runs on a Dask cluster."""
from __future__ import annotations

import os
import sys

TABLE_ROWS = 40
"""At most this many rows of the results table are printed (all are in sweep.csv)."""


def register(sub):
    p = sub.add_parser(
        "sweep", help="run learning runs over a grid, list or random samples of parameters",
        description="Run every run of a sweep spec (TOML) as a task on a Dask cluster: a local "
                    "cluster of worker processes by default, or the cluster at --scheduler. "
                    "Writes one row per run to DIR/sweep.parquet (and sweep.csv) as runs finish "
                    "and a summary plot DIR/sweep.png, and prints the table; re-running into "
                    "the same DIR skips the finished runs (a finished run that lacks what "
                    "--keep-runs or --analyze asks for is run again). Exit status 0 if every "
                    "run is ok, 1 if any diverged or failed, 2 for a bad spec.")
    p.add_argument("spec", metavar="SPEC.toml", help="sweep spec (see docs/sweeps.md)")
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


def where(args) -> str:
    """The cluster the runs go to, as the first line says it."""
    if args.scheduler:
        return f"the Dask scheduler at {args.scheduler}"
    if args.workers is None:
        return f"a local cluster of one worker per CPU ({os.cpu_count() or 1})"
    return f"a local cluster of {args.workers} worker{'s' if args.workers != 1 else ''}"


def format_table(table, parameters, limit: int = TABLE_ROWS) -> str:
    """The results table as the console shows it: per run its id, varied values, status,
    trials run and the last trial's RMS impedance error (36) per joint; at most ``limit``
    rows (the rest: ``sweep.csv``)."""
    from lic.sweep.outcome import JOINT_NAMES
    from lic.sweep.plot import SHOWN_JOINTS

    units = ("N", "N m", "N m")
    columns = {"run_id": "run_id", **{p: p for p in parameters if p in table.columns},
               "status": "status", "trials_run": "trials"}
    columns.update({f"rms_last_{j}": f"rms w {s} [{u}]"
                    for j, s, u in zip(JOINT_NAMES, SHOWN_JOINTS, units)})
    shown = table[[c for c in columns if c in table.columns]].rename(columns=columns)
    if "trials" in shown:
        shown["trials"] = shown["trials"].astype("Int64")
    text = shown.head(limit).to_string(index=False, na_rep="-",
                                       float_format=lambda v: f"{v:.4g}")
    if len(shown) > limit:
        text += f"\n... {len(shown) - limit} more row(s) in sweep.csv"
    return text


def run(args) -> int:
    from lic.sweep import SweepSpecError, load_spec, plan_runs, run_sweep

    if args.workers is not None and args.workers < 1:
        raise SweepSpecError(f"--workers = {args.workers} is invalid; allowed: an integer >= 1")
    spec = load_spec(args.spec)
    out = args.out or f"results/sweep-{spec.name}"
    print(f"sweep {spec.name}: {len(plan_runs(spec))} runs over {', '.join(spec.parameters)} "
          f"on {where(args)} -> {out}", flush=True)
    if args.build_dir and (args.engine or spec.engine) == "fmu":
        from lic.build import build_notice
        notice = build_notice(args.build_dir)
        if notice:
            print(f"lic sweep: {notice}", file=sys.stderr, flush=True)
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
    if len(table):
        print(format_table(table, spec.parameters))
    asked = " and ".join(f for f, on in (("--keep-runs", args.keep_runs),
                                         ("--analyze", args.analyze)) if on)
    again = (f" ({len(result.again)} of them finished before, run again for {asked})"
             if result.again else "")
    print(f"{len(result.executed)} run(s) executed{again}, {len(result.skipped)} resumed; "
          f"{result.failed} of {len(table)} not ok")
    for _, row in table[table["status"] != "ok"].iterrows():
        print(f"  {row['run_id']} {row['status']}: {row['error']}")
    print(f"table: {result.out_dir / 'sweep.parquet'}" + (f", plot: {result.plot}" if result.plot else ""))
    return 1 if result.failed else 0
