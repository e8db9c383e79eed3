"""``lic run``: the paper's experiment (or a scenario file) trial after trial.

Every run learns into a memory file (``--memory-file``, default ``OUT/memory.json``), so a
run that was killed goes on with ``lic run --resume OUT``; ``--fresh`` moves an existing
memory file aside (``FILE.<date>-<time>.bak``) and starts from ``m_0 = 0``.
"""
from __future__ import annotations

import os
import sys
import time


def register(sub):
    p = sub.add_parser("run", help="run repeated trials of a scenario (default: the paper's experiment)",
                       description="Run the repeated trials of a scenario through the controller "
                                   "and plant FMUs, print a per-trial table and write a results folder.")
    p.add_argument("--config", metavar="FILE", help="TOML file overriding the default scenario")
    p.add_argument("--trials", type=int, help="number of trials (default: the scenario's, 30)")
    p.add_argument("--out", metavar="DIR",
                   help="results folder (default: results/<scenario>-<date>-<time>)")
    p.add_argument("--engine", choices=("fmu", "in-process"), default="fmu",
                   help="fmu: the FMUs through fmpy (default); in-process: the same cores without FMI")
    p.add_argument("--master", choices=("gauss-seidel", "jacobi"),
                   help="master algorithm (default: the scenario's, gauss-seidel)")
    p.add_argument("--build-dir", default="build", help="where the FMUs are built (default: build)")
    p.add_argument("--memory-file", default="", metavar="FILE",
                   help="controller memory file (keeps the learned profile across runs; "
                        "default: OUT/memory.json)")
    p.add_argument("--fresh", action="store_true",
                   help="start from m_0 = 0: move the memory file aside to FILE.<date>-<time>.bak")
    p.add_argument("--force", action="store_true",
                   help="go on from a memory file learned with other gains or another Q-filter "
                        "(a warning) instead of refusing it")
    p.add_argument("--resume", metavar="DIR",
                   help="go on with the run in DIR (killed or stopped) from its last committed trial")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def format_row(m: dict) -> str:
    w = m["rms_impedance_error"]
    e = m["max_abs_trajectory_error"]
    return (f"{m['trial']:5d}  {w[0]:10.4g} {w[1]:10.4g} {w[2]:10.4g}  "
            f"{e[0] * 1e3:8.3f} {e[1] * 1e3:8.4f} {e[2] * 1e3:8.4f}  "
            f"{m['max_contact_force']:7.2f} {m['contact_height'] * 1e3:8.2f} {m['wall_time_s']:6.2f}")


HEADER = ("trial   rms w_z1   rms w_θ2   rms w_θ3   |e_z1|mm |e_θ2|mrad |e_θ3|mrad  F_max N  X_s mm  time s")


def run(args) -> int:
    from tqdm import tqdm

    from lic.experiment import resume_run, run_scenario
    from lic.scenario import load_scenario

    def on_trial(record, metrics):
        tqdm.write(format_row(metrics))

    if args.resume:
        clash = [flag for flag, given in (("--config", args.config), ("--trials", args.trials),
                                          ("--out", args.out), ("--master", args.master),
                                          ("--memory-file", args.memory_file),
                                          ("--fresh", args.fresh)) if given]
        if clash:
            print(f"lic run: error: --resume goes on with the run as it was; it takes no "
                  f"{', '.join(clash)}", file=sys.stderr)
            return 2
        print(f"resuming the run in {args.resume}")
        print(HEADER)
        result = resume_run(args.resume, build_dir=args.build_dir, progress=not args.no_progress,
                            keep_records=False, on_trial=on_trial)
        print(f"went on at trial {result.extra['resumed_at']}"
              + (f" (replayed trial(s) {result.extra['replayed']} whose results were lost)"
                 if result.extra["replayed"] else ""))
        return report(result)

    overrides = {}
    if args.trials is not None:
        overrides.setdefault("trial", {})["trials"] = args.trials
    if args.master:
        overrides["master"] = {"algorithm": args.master}
    scenario = load_scenario(args.config, overrides)
    out = args.out or f"results/{scenario.name}-{time.strftime('%Y%m%d-%H%M%S')}"
    memory_file = args.memory_file or os.path.join(out, "memory.json")
    print(f"scenario {scenario.name}: {scenario.trials} trials of {scenario.grid.samples} samples "
          f"at {1.0 / scenario.grid.step_size:g} Hz, engine {args.engine}, master {scenario.master}")
    print(f"memory file: {memory_file}" + (" (fresh start)" if args.fresh else ""))
    print(HEADER)
    result = run_scenario(scenario, engine=args.engine, build_dir=args.build_dir, out_dir=out,
                          progress=not args.no_progress, keep_records=False,
                          memory_file=memory_file, on_trial=on_trial, fresh=args.fresh,
                          overwrite=False, force=args.force)
    return report(result, memory_file)


def impedance_errors_line(m: dict) -> str:
    """The three impedance errors of a trial (lic.metrics): the true one (36) that the table
    shows, the one over the hold and the one from the measured signals."""
    def joints(key):
        return "/".join(f"{v:.4g}" for v in m[key]) if key in m else "-"
    return (f"trial {m['trial']}, RMS impedance error z1/θ2/θ3 [N, N m]: true (36) "
            f"{joints('rms_impedance_error')} (the table's rms w); over the hold "
            f"{joints('rms_impedance_error_over_hold')}; as the controller measured it "
            f"{joints('rms_impedance_error_measured')}")


def report(result, memory_file: str = "") -> int:
    """Print the end of a run; 0 if every trial ran, 1 if a trial was stopped."""
    for warning in result.extra.get("warnings", ()):
        print(f"lic run: warning: {warning}", file=sys.stderr)
    w = result.rms_impedance_error()
    if len(w) >= 2:
        ratio = w[-1] / w[0]
        print(f"RMS impedance error, last / first trial: z1 {ratio[0]:.3g}, θ2 {ratio[1]:.3g}, "
              f"θ3 {ratio[2]:.3g}; {result.wall_time_s:.1f} s")
    if result.metrics:
        print(impedance_errors_line(result.metrics[-1]))
    print(f"results: {result.out_dir}")
    if result.failure is not None:
        f = result.failure
        reason = " | ".join(line.strip() for line in f["reason"].splitlines() if line.strip())
        print(f"lic run: trial {f['trial']} was stopped ({f['kind']}) and not committed: {reason}; "
              f"the memory keeps the last good profile ({result.extra['committed_trials']} "
              f"committed trials); fix the cause, then lic run --resume {result.out_dir}",
              file=sys.stderr)
        return 1
    return 0
