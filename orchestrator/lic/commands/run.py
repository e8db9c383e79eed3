"""``lic run``: the paper's experiment (or a scenario file) trial after trial."""
from __future__ import annotations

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
                   help="controller memory file (keeps the learned profile across runs)")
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

    from lic.experiment import run_scenario
    from lic.scenario import load_scenario

    overrides = {}
    if args.trials is not None:
        overrides.setdefault("trial", {})["trials"] = args.trials
    if args.master:
        overrides["master"] = {"algorithm": args.master}
    scenario = load_scenario(args.config, overrides)
    out = args.out or f"results/{scenario.name}-{time.strftime('%Y%m%d-%H%M%S')}"
    print(f"scenario {scenario.name}: {scenario.trials} trials of {scenario.grid.samples} samples "
          f"at {1.0 / scenario.grid.step_size:g} Hz, engine {args.engine}, master {scenario.master}")
    print(HEADER)

    def on_trial(record, metrics):
        tqdm.write(format_row(metrics))

    result = run_scenario(scenario, engine=args.engine, build_dir=args.build_dir, out_dir=out,
                          progress=not args.no_progress, keep_records=False,
                          memory_file=args.memory_file, on_trial=on_trial)
    ratio = result.rms_impedance_error()[-1] / result.rms_impedance_error()[0]
    print(f"RMS impedance error, last / first trial: z1 {ratio[0]:.3g}, θ2 {ratio[1]:.3g}, "
          f"θ3 {ratio[2]:.3g}; {result.wall_time_s:.1f} s")
    print(f"results: {result.out_dir}")
    return 0
