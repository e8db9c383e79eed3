"""Building the controller and plant FMUs with pythonfmu (``lic build``).

Each FMU bundles its slave script, its numpy-only core package and the shared FMI
plumbing (:mod:`fmu_common`); nothing of the orchestrator goes in.
"""
from __future__ import annotations

from dataclasses import dataclass
import hashlib
import importlib
import os
from pathlib import Path
import shutil
import sys
import tempfile

from pythonfmu.builder import FmuBuilder

ROOT = Path(__file__).resolve().parents[2]
"""The project's top folder (holding fmu_src/, plant/, fmu_common/)."""


@dataclass(frozen=True)
class FmuSource:
    """What goes into one FMU."""

    name: str
    script: Path
    packages: tuple
    documentation: Path | None = None
    native: str | None = None
    """Module whose ``build_library()`` compiles the FMU's native kernels into its package
    before the package is copied in, and whose ``library_name()`` names them (or None)."""


CONTROLLER = FmuSource("LearningImpedanceController", ROOT / "fmu_src" / "LearningImpedanceController.py",
                       (ROOT / "fmu_src" / "lic_controller", ROOT / "fmu_common"),
                       ROOT / "fmu_src" / "documentation", native="lic_controller.native")
PLANT = FmuSource("ScaraPlant", ROOT / "plant" / "ScaraPlant.py",
                  (ROOT / "plant" / "scara_plant", ROOT / "plant" / "sensor_models",
                   ROOT / "fmu_common"),
                  ROOT / "plant" / "documentation", native="scara_plant.native")
SOURCES = (CONTROLLER, PLANT)
BUILD_OPTIONS = {"canGetAndSetFMUstate": True, "canSerializeFMUstate": True,
                 "canHandleVariableCommunicationStepSize": False}
"""pythonfmu model options of both FMUs: their slaves implement the FMU state; a
communication step must be a whole number of samples of the FMU's grid (docs/hosts.md),
so a master must not shorten the last step to an arbitrary stop time."""


def _source_digest(source: FmuSource) -> str:
    digest = hashlib.sha256()
    files = [source.script]
    for package in source.packages:
        files += sorted(p for p in package.rglob("*.py"))
    if source.documentation and source.documentation.exists():
        files += sorted(p for p in source.documentation.rglob("*") if p.is_file())
    for f in files:
        digest.update(str(f.relative_to(ROOT)).encode())
        digest.update(f.read_bytes())
    import fmu_loader  # the FMU's platform binary (loader) is part of what is built
    digest.update(fmu_loader.source_digest().encode())
    digest.update(b"loader" if fmu_loader.find_compiler() else b"no compiler")
    digest.update(repr(sorted(BUILD_OPTIONS.items())).encode())
    if source.native:  # the compiled kernels, or their absence (the Python kernels run)
        native = importlib.import_module(source.native)
        digest.update(native.library_name().encode() if native.find_compiler() else b"python")
    return digest.hexdigest()


def _build_native(source: FmuSource) -> Path | None:
    """Compile the FMU's native kernels (same results as their Python form, faster) and
    return the library; without a C compiler the Python form runs, which ``lic build`` says."""
    if not source.native:
        return None
    native = importlib.import_module(source.native)
    library = native.build_library()
    if library is None:
        print(f"lic build: no C compiler found: {source.name}.fmu runs its kernels as Python "
              "(same results, several times slower)", file=sys.stderr)
    return None if library is None else Path(library)


def _embed_loader(fmu: Path) -> None:
    """Replace pythonfmu's binary by the native FMI layer (:mod:`fmu_loader`), which C/C++
    FMI hosts can load and which avoids pythonfmu's binary's defects in every host; without
    a C compiler keep pythonfmu's binary (it needs a Python host) and say so."""
    import fmu_loader
    if fmu_loader.find_compiler() is None:
        print(f"lic build: no C compiler found: {fmu.name} keeps pythonfmu's binary and needs a "
              "Python FMI host (fmpy, ...), with pythonfmu's known defects; install gcc and "
              "rebuild (lic build --force) for the native layer (docs/hosts.md)", file=sys.stderr)
        return
    fmu_loader.embed_loader(fmu)


def build_fmu(source: FmuSource, out_dir: str | os.PathLike = "build", force: bool = False) -> Path:
    """Build one FMU into ``out_dir`` (skipped when its sources have not changed).

    Returns the path of the ``.fmu`` file.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    fmu = out_dir / f"{source.name}.fmu"
    stamp = out_dir / f".{source.name}.sha256"
    digest = _source_digest(source)
    if not force and _is_current(out_dir, source, digest):
        return fmu
    library = _build_native(source)
    with tempfile.TemporaryDirectory(prefix="lic-build-") as tmp:
        project_files = []
        for package in source.packages:
            dest = Path(tmp) / package.name
            # compiled kernels: only the library just built (none without a compiler), not
            # whatever an earlier build left in the package's _native folder
            shutil.copytree(package, dest, ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "_native"))
            if library is not None and library.parent.parent.resolve() == package.resolve():
                (dest / library.parent.name).mkdir()
                shutil.copy2(library, dest / library.parent.name / library.name)
            project_files.append(dest)
        doc = source.documentation if source.documentation and source.documentation.exists() else None
        built = FmuBuilder.build_FMU(source.script, dest=tmp, project_files=project_files,
                                     documentation_folder=doc, **BUILD_OPTIONS)
        _embed_loader(Path(built))
        partial = out_dir / f".{source.name}.fmu.partial"
        shutil.copyfile(built, partial)
        os.replace(partial, fmu)
    stamp.write_text(digest)
    return fmu


def _is_current(out_dir: Path, source: FmuSource, digest: str) -> bool:
    """The FMU in ``out_dir`` was built from the sources as they are now."""
    fmu, stamp = out_dir / f"{source.name}.fmu", out_dir / f".{source.name}.sha256"
    return fmu.exists() and stamp.exists() and stamp.read_text() == digest


def stale_fmus(out_dir: str | os.PathLike = "build") -> list[str]:
    """The file names of the FMUs :func:`build_fmus` would build into ``out_dir`` (missing,
    or built from other sources); empty when both are up to date."""
    out_dir = Path(out_dir)
    return [f"{s.name}.fmu" for s in SOURCES if not _is_current(out_dir, s, _source_digest(s))]


def build_notice(out_dir: str | os.PathLike = "build") -> str | None:
    """What a command says before it builds the FMUs (a build takes seconds and prints
    nothing itself), or ``None`` when they are up to date."""
    stale = stale_fmus(out_dir)
    if not stale:
        return None
    return (f"building {' and '.join(stale)} into {out_dir} (first use, or their sources "
            "changed; a few seconds) ...")


def build_fmus(out_dir: str | os.PathLike = "build", force: bool = False) -> dict[str, Path]:
    """Build both FMUs; returns ``{"controller": path, "plant": path}``."""
    return {"controller": build_fmu(CONTROLLER, out_dir, force),
            "plant": build_fmu(PLANT, out_dir, force)}
