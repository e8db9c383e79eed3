"""``lic build``: build the controller and plant FMUs."""
from __future__ import annotations


def register(sub):
    p = sub.add_parser("build", help="build LearningImpedanceController.fmu and ScaraPlant.fmu",
                       description="Build both FMUs with pythonfmu (skipped when their sources "
                                   "have not changed, unless --force).")
    p.add_argument("--out", default="build", help="output folder (default: build)")
    p.add_argument("--force", action="store_true", help="rebuild even if up to date")
    p.set_defaults(func=run)


def run(args) -> int:
    from lic.build import build_fmus
    for role, path in build_fmus(args.out, force=args.force).items():
        print(f"{role:10s} {path}")
    return 0
