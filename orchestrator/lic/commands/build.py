"""``lic build``: build the controller and plant FMUs."""
from __future__ import annotations

from . import deprecated_option


def register(sub):
    p = sub.add_parser("build", help="build LearningImpedanceController.fmu and ScaraPlant.fmu",
                       description="Build both FMUs with pythonfmu (skipped when their sources "
                                   "have not changed, unless --force).")
    p.add_argument("--build-dir", metavar="DIR", default="build",
                   help="where the FMUs are built, as in the other commands (default: build)")
    deprecated_option(p, "--out", "--build-dir", dest="build_dir", metavar="DIR")
    p.add_argument("--force", action="store_true", help="rebuild even if up to date")
    p.set_defaults(func=run)


def run(args) -> int:
    from lic.build import build_fmus, build_notice, stale_fmus

    stale = None if args.force else set(stale_fmus(args.build_dir))
    if stale is None or stale:
        print(f"lic build: {build_notice(args.build_dir) or f'rebuilding both FMUs in {args.build_dir} ...'}",
              flush=True)
    for role, path in build_fmus(args.build_dir, force=args.force).items():
        state = "up to date" if stale is not None and path.name not in stale else "built"
        print(f"{role:10s} {path}  ({state})")
    return 0
