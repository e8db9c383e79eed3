"""``lic export-ssp``: the controller + plant system as an SSP 1.0 file."""
from __future__ import annotations

import sys

from . import fmi_version


def register(sub):
    p = sub.add_parser("export-ssp", help="write the controller + plant system as an SSP 1.0 file",
                       description="Write an .ssp (System Structure and Parameterization 1.0) of the "
                                   "controller and plant FMUs, their connections and the scenario's "
                                   "parameter set; it loads in ecos (ecospy), fmpy.ssp and libcosim.")
    p.add_argument("--config", metavar="FILE", help="TOML file overriding the default scenario")
    p.add_argument("--out", metavar="FILE.ssp", default="build/LearningImpedanceControl.ssp",
                   help="the .ssp to write (default: build/LearningImpedanceControl.ssp)")
    p.add_argument("--build-dir", default="build", help="where the FMUs are built (default: build)")
    p.add_argument("--memory-file", default="", metavar="FILE",
                   help="controller memory_file parameter in the parameter set (default: none)")
    p.add_argument("--fmi", type=fmi_version, default=2, metavar="2|3",
                   help="the FMUs' FMI version: 2 (default); 3 says which engines import the FMI 3.0 "
                        "FMUs (none that reads SSP here: docs/fmi3.md)")
    p.set_defaults(func=run)


def run(args) -> int:
    from lic.scenario import load_scenario
    from lic.ssp import SspNotAvailable, export_ssp

    scenario = load_scenario(args.config)
    try:
        out = export_ssp(scenario, args.out, build_dir=args.build_dir,
                         memory_file=args.memory_file, fmi_version=args.fmi)
    except SspNotAvailable as exc:
        print(f"lic export-ssp: error: --fmi 3: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {out} (scenario {scenario.name}: {scenario.grid.samples} samples of "
          f"{scenario.grid.step_size:.6g} s, {scenario.trials} trials)")
    return 0
