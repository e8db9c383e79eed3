"""``lic build``: build the controller and plant FMUs (the paper's pair, or for N task axes)."""
from __future__ import annotations

from . import deprecated_option


def register(sub):
    p = sub.add_parser("build", help="build the controller and plant FMUs",
                       description="Build the FMUs with pythonfmu (skipped when their sources "
                                   "have not changed, unless --force): by default "
                                   "LearningImpedanceController.fmu (3 axes) and ScaraPlant.fmu; "
                                   "with --axes N the controller for N task axes "
                                   "(LearningImpedanceController_<N>axes.fmu) and, for a robot's "
                                   "task space of 6 axes, RobotPlant.fmu (example-robot-data's "
                                   "UR5; needs pip install pin example-robot-data); with "
                                   "--config the two FMUs a scenario runs on.")
    p.add_argument("--build-dir", metavar="DIR", default="build",
                   help="where the FMUs are built, as in the other commands (default: build)")
    deprecated_option(p, "--out", "--build-dir", dest="build_dir", metavar="DIR")
    p.add_argument("--axes", metavar="N", type=int,
                   help="task axes of the controller (default 3: the SCARA's z1, θ2, θ3)")
    p.add_argument("--units", metavar="U,U,...",
                   help="per axis m (a length) or rad (an angle), e.g. m,m,m,rad,rad,rad "
                        "(default: m,rad,rad for 3 axes; m,m,m then rad for more)")
    p.add_argument("--config", metavar="FILE",
                   help="build the controller and plant of this scenario file instead")
    p.add_argument("--force", action="store_true", help="rebuild even if up to date")
    p.set_defaults(func=run)


def sources(args) -> dict:
    """The FMUs the options ask for, ``{role: FmuSource}``."""
    from lic_controller.parameters import ParameterError

    from lic.build import CONTROLLER, PLANT, controller_source, robot_plant_source, sources_for

    if args.config:
        if args.axes is not None or args.units:
            raise ParameterError("--config", args.config, "alone: the scenario gives the axes "
                                                          "(no --axes, --units)")
        from lic.scenario import load_scenario
        return sources_for(load_scenario(args.config))
    if args.axes is None and not args.units:
        return {"controller": CONTROLLER, "plant": PLANT}
    units = [u.strip() for u in args.units.split(",")] if args.units else None
    n = args.axes if args.axes is not None else len(units)
    if not isinstance(n, int) or not 1 <= n <= 1000:
        raise ParameterError("--axes", n, "an integer in [1, 1000]")
    if units is None:
        units = ["m", "rad", "rad"] if n == 3 else ["m"] * min(3, n) + ["rad"] * max(0, n - 3)
    if len(units) != n or any(u not in ("m", "rad") for u in units):
        raise ParameterError("--units", args.units, f"{n} comma-separated units, each m or rad")
    out = {"controller": controller_source(units)}
    if tuple(units) == ("m", "rad", "rad"):
        out["plant"] = PLANT
    elif tuple(units) == ("m",) * 3 + ("rad",) * 3:
        out["plant"] = robot_plant_source()
    return out


def run(args) -> int:
    from lic.build import build_fmu, build_notice, stale_fmus

    chosen = sources(args)
    stale = None if args.force else set(stale_fmus(args.build_dir, chosen))
    if stale is None or stale:
        print(f"lic build: {build_notice(args.build_dir, chosen) or f'rebuilding the FMUs in {args.build_dir} ...'}",
              flush=True)
    for role, source in chosen.items():
        path = build_fmu(source, args.build_dir, force=args.force)
        state = "up to date" if stale is not None and path.name not in stale else "built"
        print(f"{role:10s} {path}  ({state})")
    if "plant" not in chosen:
        print("plant      none for these axes (the SCARA's: m,rad,rad; a 6-joint robot's: "
              "m,m,m,rad,rad,rad; another robot: lic build --config FILE)")
    return 0
