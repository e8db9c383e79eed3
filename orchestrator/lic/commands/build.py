"""``lic build``: build the controller and plant FMUs (the paper's pair, or for N task axes;
FMI 2.0, FMI 3.0 or both)."""
from __future__ import annotations

from . import deprecated_option, fmi_versions


def register(sub):
    p = sub.add_parser("build", help="build the controller and plant FMUs",
                       description="Build the FMUs with pythonfmu (FMI 2.0, into the build "
                                   "folder) and/or pythonfmu3 (FMI 3.0, into its fmi3/ subfolder); "
                                   "skipped when their sources have not changed, unless --force: "
                                   "by default LearningImpedanceController.fmu (3 axes) and "
                                   "ScaraPlant.fmu; with --axes N the controller for N task axes "
                                   "(LearningImpedanceController_<N>axes.fmu) and, for a robot's "
                                   "task space of 6 axes, RobotPlant.fmu (FMI 2.0 only; "
                                   "example-robot-data's UR5; needs pip install pin "
                                   "example-robot-data); with --config the two FMUs a scenario "
                                   "runs on.")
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
    p.add_argument("--fmi", type=fmi_versions, default=(2,), metavar="2|3|2,3",
                   help="FMI version(s) to build: 2 (FMI 2.0, default), 3 (FMI 3.0, into "
                        "BUILD_DIR/fmi3), or 2,3")
    p.set_defaults(func=run)


def sources(args, fmi_version: int = 2) -> dict:
    """The FMUs the options ask for, ``{role: FmuSource}``, of ``fmi_version``."""
    from lic_controller.parameters import ParameterError

    from lic.build import (SOURCES_BY_VERSION, controller_source, robot_plant_source,
                           sources_for)

    if args.config:
        if args.axes is not None or args.units:
            raise ParameterError("--config", args.config, "alone: the scenario gives the axes "
                                                          "(no --axes, --units)")
        from lic.scenario import load_scenario
        scenario = load_scenario(args.config)
        if fmi_version != 2 and scenario.plant != "scara":
            raise ParameterError("--fmi", fmi_version, "2 for a robot scenario (the RobotPlant "
                                                       "FMU is FMI 2.0 only)")
        return sources_for(scenario, fmi_version)
    controller, plant = SOURCES_BY_VERSION[fmi_version]
    if args.axes is None and not args.units:
        return {"controller": controller, "plant": plant}
    units = [u.strip() for u in args.units.split(",")] if args.units else None
    n = args.axes if args.axes is not None else len(units)
    if not isinstance(n, int) or not 1 <= n <= 1000:
        raise ParameterError("--axes", n, "an integer in [1, 1000]")
    if units is None:
        units = ["m", "rad", "rad"] if n == 3 else ["m"] * min(3, n) + ["rad"] * max(0, n - 3)
    if len(units) != n or any(u not in ("m", "rad") for u in units):
        raise ParameterError("--units", args.units, f"{n} comma-separated units, each m or rad")
    out = {"controller": controller_source(units, fmi_version=fmi_version)}
    if tuple(units) == ("m", "rad", "rad"):
        out["plant"] = plant
    elif tuple(units) == ("m",) * 3 + ("rad",) * 3 and fmi_version == 2:
        out["plant"] = robot_plant_source()
    return out


def run(args) -> int:
    from lic.build import build_fmu, build_notice, stale_fmus, version_dir

    for version in args.fmi:
        chosen = sources(args, version)
        stale = None if args.force else set(stale_fmus(args.build_dir, chosen))
        if stale is None or stale:
            print(f"lic build: {build_notice(args.build_dir, chosen) or f'rebuilding the FMUs in {version_dir(args.build_dir, version)} ...'}",
                  flush=True)
        for role, source in chosen.items():
            path = build_fmu(source, args.build_dir, force=args.force)
            state = "up to date" if stale is not None and path.name not in stale else "built"
            label = f"{role} (FMI {version}.0)" if len(args.fmi) > 1 or version == 3 else role
            print(f"{label:10s} {path}  ({state})")
        if "plant" not in chosen:
            print("plant      none for these axes (the SCARA's: m,rad,rad; a 6-joint robot's: "
                  "m,m,m,rad,rad,rad, FMI 2.0; another robot: lic build --config FILE)")
    return 0
