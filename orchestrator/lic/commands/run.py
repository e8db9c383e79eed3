"""``lic run``: the paper's experiment (or a scenario file) trial after trial.

Every run learns into a memory file (``--memory-file``, default ``OUT/memory.json``), so a
run that was killed goes on with ``lic run --resume OUT``; ``--fresh`` moves an existing
memory file aside (``FILE.<date>-<time>.bak``) and starts from ``m_0 = 0``. Nothing is
printed before the run is prepared (folder and memory file checked and locked), so an error
is the only output of a refused run. SIGINT and SIGTERM stop the run at a safe point: exit
status 130 / 143, the running trial not committed.
"""
from __future__ import annotations

import os
import signal
import sys
import time

from . import fmi_version


def register(sub):
    p = sub.add_parser("run", help="run repeated trials of a scenario (default: the paper's experiment)",
                       description="Run the repeated trials of a scenario through the controller "
                                   "and plant FMUs, print a per-trial table and write a results folder.")
    p.add_argument("--config", metavar="FILE", help="TOML file overriding the default scenario")
    p.add_argument("--trials", type=int, help="number of trials (default: the scenario's, 30)")
    p.add_argument("--out", metavar="DIR",
                   help="results folder (default: results/<scenario>-<date>-<time>; the "
                        "scenario is the file's name without .toml when it sets none)")
    p.add_argument("--engine", choices=("fmu", "in-process"),
                   help="fmu: the FMUs through fmpy (default); in-process: the same cores without FMI")
    p.add_argument("--master", choices=("gauss-seidel", "jacobi"),
                   help="master algorithm (default: the scenario's, gauss-seidel); jacobi "
                        "uses lead 2 unless the scenario sets one")
    p.add_argument("--build-dir", default="build", help="where the FMUs are built (default: build)")
    p.add_argument("--fmi", type=fmi_version, default=2, metavar="2|3",
                   help="the FMUs' FMI version with --engine fmu: 2 (FMI 2.0, default) or 3 (FMI 3.0, "
                        "BUILD_DIR/fmi3; the same results bit for bit)")
    p.add_argument("--memory-file", default="", metavar="FILE",
                   help="controller memory file (keeps the learned profile across runs; "
                        "default: OUT/memory.json)")
    p.add_argument("--fresh", action="store_true",
                   help="start from m_0 = 0: move the memory file aside to FILE.<date>-<time>.bak")
    p.add_argument("--resume", metavar="DIR",
                   help="go on with the run in DIR (killed, stopped or interrupted) from its "
                        "last committed trial")
    p.add_argument("--force", action="store_true",
                   help="go on from a memory file learned with other gains or another Q-filter, "
                        "or (with --resume) one that does not match the run; the warning is kept "
                        "in summary.json")
    p.add_argument("--series-every", type=int, metavar="K",
                   help="keep the full time series of every K-th trial in trials.h5 (and the "
                        "first, last and 1, 2, 5, 10, 20, ... trials); default: every trial "
                        "up to 100 trials, else about 100")
    p.add_argument("--no-plots", action="store_true", help="do not draw the plots at the end")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


COLUMNS = (("trial", 5), ("rms w_z1 [N]", 12), ("rms w_θ2 [N m]", 14), ("rms w_θ3 [N m]", 14),
           ("|e_z1| [mm]", 11), ("|e_θ2| [mrad]", 13), ("|e_θ3| [mrad]", 13),
           ("F_max [N]", 9), ("X_s [mm]", 8), ("time [s]", 8))
"""The table's columns and widths: the RMS impedance error (36) per joint, the largest
trajectory error ``|X_d - X|``, the largest contact force, the plane height ``X_s`` and the
trial's wall time."""

HEADER = "  ".join(f"{name:>{width}}" for name, width in COLUMNS)


def format_row(m: dict) -> str:
    w = m["rms_impedance_error"]
    e = m["max_abs_trajectory_error"]
    if len(w) != 3:                         # N axes (a robot): the columns of header(scenario)
        tail = (f"{m['max_contact_force']:7.2f} {m['contact_height'] * 1e3:8.2f} "
                f"{m['wall_time_s']:6.2f}")
        return (f"{m['trial']:5d}  " + " ".join(f"{v:8.3g}" for v in w) + "  "
                + " ".join(f"{v * 1e3:8.3f}" for v in e) + "  " + tail)
    values = (f"{m['trial']:d}", f"{w[0]:.4g}", f"{w[1]:.4g}", f"{w[2]:.4g}",
              f"{e[0] * 1e3:.3f}", f"{e[1] * 1e3:.4f}", f"{e[2] * 1e3:.4f}",
              f"{m['max_contact_force']:.2f}", f"{m['contact_height'] * 1e3:.2f}",
              f"{m['wall_time_s']:.2f}")
    return "  ".join(f"{v:>{width}}" for v, (_, width) in zip(values, COLUMNS))


def plural(n: int, word: str) -> str:
    """``1 trial``, ``2 trials``."""
    return f"{n} {word}" + ("" if n == 1 else "s")


def loop_delay(algorithm: str) -> int:
    """Samples from the feedforward ``m[j]`` to the first ``z`` it moves under a master
    algorithm: 1, plus 1 when the plant gets the previous sample's torque (Jacobi); the lead
    of (14) must be at least this for the update to reach those samples."""
    from lic.master import ORDERINGS

    return 1 + any(call.sample == -1 for call in ORDERINGS[algorithm])


def _raise_on_sigterm(signum, frame):
    from lic.engines import RunInterrupted
    raise RunInterrupted(signum)


def header(scenario) -> str:
    """The per-trial table's header for ``scenario``'s axes (:data:`HEADER` for the SCARA)."""
    if scenario.n == 3:
        return HEADER
    names = scenario.axis_labels
    w = " ".join(f"{'w_' + a:>8}" for a in names)
    e = " ".join(f"{'|e_' + a + '|' + ('mm' if u == 'm' else 'mrad'):>8}"
                 for a, u in zip(names, scenario.units))
    return f"trial  {w}  {e}  F_max N  X_s mm  time s   (w: RMS of (36) [N, N m])"


def run(args) -> int:
    from lic.engines import RunInterrupted

    previous = signal.signal(signal.SIGTERM, _raise_on_sigterm) if threading_main() else None
    try:  # SIGTERM stops the command as Ctrl-C does (the run's own handlers take over in it)
        return _resume(args) if args.resume else _new_run(args)
    except RunInterrupted as exc:
        trial = f" during trial {exc.trial}, which was not committed" if exc.trial is not None else ""
        where = getattr(exc, "out_dir", None)
        print(f"lic {args.command}: interrupted by {exc.signal_name}{trial}"
              + (f"; the trials before it are recorded; go on with: lic run --resume {where}"
                 if where else ""), file=sys.stderr)
        return exc.exit_status
    except KeyboardInterrupt:
        print(f"lic {args.command}: interrupted", file=sys.stderr)
        return 130
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def threading_main() -> bool:
    import threading
    return threading.current_thread() is threading.main_thread()


def _on_trial(record, metrics):
    from tqdm import tqdm
    tqdm.write(format_row(metrics))


def _resume(args) -> int:
    from lic.engines import RunInterrupted, hold_signals_to_exit
    from lic.experiment import resume_run

    clash = [flag for flag, given in (("--config", args.config), ("--trials", args.trials),
                                      ("--out", args.out), ("--master", args.master),
                                      ("--engine", args.engine),
                                      ("--memory-file", args.memory_file),
                                      ("--fresh", args.fresh), ("--fmi", args.fmi != 2),
                                      ("--series-every", args.series_every is not None)) if given]
    if clash:
        print(f"lic run: error: --resume goes on with the run as it was; it takes no "
              f"{', '.join(clash)}", file=sys.stderr)
        return 2

    def on_start(run):
        print(f"resuming the run in {args.resume} at trial {run.options.first_trial} of "
              f"{run.trials} ({run.options.engine} engine)")
        for warning in run.warnings:
            print(f"lic run: warning: {warning}", file=sys.stderr)
        print(header(run.scenario))

    try:
        result = resume_run(args.resume, build_dir=args.build_dir, progress=not args.no_progress,
                            keep_records=False, on_trial=_on_trial, on_start=on_start,
                            force=args.force, plots=not args.no_plots)
    except RunInterrupted as exc:
        exc.out_dir = args.resume
        raise
    hold_signals_to_exit()
    if result.extra.get("finished"):
        n = len(result.metrics)
        print(f"the run in {args.resume} is finished ({n} of "
              f"{plural(n, 'trial')} recorded); nothing to do")
        return 0
    if result.extra["replayed"]:
        print(f"replayed {plural(len(result.extra['replayed']), 'trial')} "
              f"{result.extra['replayed']} whose records were lost (learning was committed)")
    if result.extra["lost"]:
        print(f"lic run: warning: the record of trial(s) {result.extra['lost']} was lost and "
              f"cannot be replayed (listed in summary.json's lost_trials)", file=sys.stderr)
    return report(result)


def _new_run(args) -> int:
    from lic.engines import RunInterrupted, hold_signals_to_exit
    from lic.experiment import run_scenario
    from lic.scenario import load_scenario, read_toml

    if args.series_every is not None and args.series_every < 1:
        print(f"lic run: error: --series-every must be an integer >= 1, got {args.series_every}",
              file=sys.stderr)
        return 2
    overrides = {}
    if args.trials is not None:
        overrides.setdefault("trial", {})["trials"] = args.trials
    if args.master:
        overrides["master"] = {"algorithm": args.master}
    scenario = load_scenario(args.config, overrides)
    notes, warnings = [], []
    delay = loop_delay(scenario.master)
    if scenario.gains.lead < delay:
        data = read_toml(args.config, "scenario file") if args.config else {}
        controller = data.get("controller") if isinstance(data.get("controller"), dict) else {}
        if "lead" in controller:
            warnings.append(f"lead {scenario.gains.lead} is less than the {scenario.master} "
                            f"master's loop delay of {delay} samples: the update cannot reach "
                            f"the samples it should and lic analyze says the learning does not "
                            f"converge; set [controller] lead = {delay}")
        else:
            overrides.setdefault("controller", {})["lead"] = delay
            scenario = load_scenario(args.config, overrides)
            notes.append(f"lead {delay} (the {scenario.master} master's loop delay; "
                         f"[controller] lead chooses another)")
    engine = args.engine or "fmu"
    out = args.out or f"results/{scenario.name}-{time.strftime('%Y%m%d-%H%M%S')}"
    memory_file = args.memory_file or os.path.join(out, "memory.json")
    if args.fmi != 2 and engine != "fmu":
        print(f"lic run: error: --fmi {args.fmi} chooses the FMUs of --engine fmu; the engine "
              f"{engine} runs the cores without FMI", file=sys.stderr)
        return 2
    if args.fmi != 2 and scenario.plant != "scara":
        print(f"lic run: error: --fmi {args.fmi}: the RobotPlant FMU of a robot scenario (plant = "
              f"{scenario.plant!r}) is built as FMI 2.0 only; run it without --fmi",
              file=sys.stderr)
        return 2
    shown = f"{engine} (FMI 3.0)" if args.fmi == 3 else engine

    def on_start(run):
        print(f"scenario {scenario.name}: {plural(scenario.trials, 'trial')} of "
              f"{scenario.grid.samples} samples at {1.0 / scenario.grid.step_size:g} Hz, engine "
              f"{shown}, master {scenario.master}" + "".join(f", {n}" for n in notes))
        print(f"memory file: {memory_file}" + (" (fresh start)" if args.fresh else ""))
        for warning in warnings + run.warnings:
            print(f"lic run: warning: {warning}", file=sys.stderr)
        print(header(scenario))

    try:
        result = run_scenario(scenario, engine=engine, build_dir=args.build_dir, out_dir=out,
                              progress=not args.no_progress, keep_records=False,
                              memory_file=memory_file, on_trial=_on_trial, on_start=on_start,
                              fresh=args.fresh, overwrite=False, force=args.force,
                              series_every=args.series_every, plots=not args.no_plots,
                              warnings=warnings, fmi_version=args.fmi)
    except RunInterrupted as exc:
        exc.out_dir = out
        raise
    hold_signals_to_exit()
    return report(result, memory_file)


def impedance_errors_line(m: dict, names=("z1", "θ2", "θ3")) -> str:
    """The three impedance errors of a trial (lic.metrics): the true one (36) that the table
    shows, the one over the hold and the one from the measured signals; ``names``: the axes."""
    def joints(key):
        return "/".join(f"{v:.4g}" for v in m[key]) if key in m else "-"
    return (f"trial {m['trial']}, RMS impedance error {'/'.join(names)} [N, N m]: true (36) "
            f"{joints('rms_impedance_error')} (the table's rms w); over the hold "
            f"{joints('rms_impedance_error_over_hold')}; as the controller measured it "
            f"{joints('rms_impedance_error_measured')}")


def report(result, memory_file: str = "") -> int:
    """Print the end of a run; 0 if every trial ran, 1 if a trial was stopped."""
    w = result.rms_impedance_error()
    if len(w) >= 2:
        ratio = w[-1] / w[0]
        names = result.scenario.axis_labels
        print("RMS impedance error, last / first trial: "
              + ", ".join(f"{a} {r:.3g}" for a, r in zip(names, ratio))
              + f"; {result.wall_time_s:.1f} s")
    if result.metrics:
        print(impedance_errors_line(result.metrics[-1], result.scenario.axis_labels))
    print(f"results: {result.out_dir}")
    plots = result.extra.get("plots")
    if plots:
        print(f"plots: {', '.join(os.path.basename(str(p)) for p in plots)}")
    for warning in result.warnings:
        if warning.startswith("the plots"):
            print(f"lic run: warning: {warning}", file=sys.stderr)
    if result.failure is not None:
        f = result.failure
        reason = " | ".join(line.strip() for line in f["reason"].splitlines() if line.strip())
        committed = result.extra["committed_trials"]
        print(f"lic run: trial {f['trial']} was stopped ({f['kind']}) and not committed: {reason}; "
              f"the memory keeps the last good profile ({plural(committed, 'committed trial')}); "
              f"fix the cause, then lic run --resume {result.out_dir}", file=sys.stderr)
        return 1
    return 0
