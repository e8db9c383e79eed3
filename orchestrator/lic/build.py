"""Building the controller and plant FMUs (``lic build``): FMI 2.0 with pythonfmu, FMI 3.0
with pythonfmu3.

Each FMU bundles its slave script, its numpy-only core package and the shared FMI
plumbing (:mod:`fmu_common`); nothing of the orchestrator goes in. The FMI 2.0 FMUs go into
the build folder, the FMI 3.0 ones (same names, same cores and mapping code) into its
``fmi3/`` subfolder.

* :func:`build_fmus` -- the paper's pair: the 3-axis controller and the SCARA plant;
* :func:`controller_source` -- the controller for ``N`` task axes of given kinds (length or
  angle, :mod:`fmu_common.axes`), written into the FMU as ``resources/axes.json``;
* :func:`robot_plant_source` -- the URDF robot plant (:mod:`robot_plant`, pinocchio) with
  its URDF bundled;
* :func:`sources_for` / :func:`build_for` -- the two FMUs a scenario runs on.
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
    config: str | None = None
    """Text of ``resources/axes.json`` (:mod:`fmu_common.axes`: the FMU's axes and build
    settings), or None (the SCARA's three axes)."""
    files: tuple = ()
    """Further files copied into ``resources/`` (a robot plant's URDF)."""
    checked: tuple = ()
    """Modules the FMU imports but checks itself when it is initialised (pinocchio for the
    robot plant: a missing one is reported by the plant's ``exitInitializationMode``, naming
    the package), so the native layer does not require them before instantiating; they
    are listed in ``resources/requirements.txt``."""
    fmi_version: int = 2
    """2: built with pythonfmu; 3: with pythonfmu3 (into the ``fmi3/`` subfolder)."""

    @property
    def excluded(self) -> tuple[str, ...]:
        """Files of the packages the FMU leaves out: the other FMI version's side of
        :mod:`fmu_common` (it imports that version's framework, which the FMU has not)."""
        return _OTHER_VERSION[self.fmi_version]


_OTHER_VERSION = {2: ("fmi3.py",), 3: ("fmi2.py", "hot_path.py")}


CONTROLLER = FmuSource("LearningImpedanceController", ROOT / "fmu_src" / "LearningImpedanceController.py",
                       (ROOT / "fmu_src" / "lic_controller", ROOT / "fmu_common",
                        ROOT / "fmu_src" / "controller_mapping.py"),
                       ROOT / "fmu_src" / "documentation", native="lic_controller.native")
PLANT = FmuSource("ScaraPlant", ROOT / "plant" / "ScaraPlant.py",
                  (ROOT / "plant" / "scara_plant", ROOT / "plant" / "sensor_models",
                   ROOT / "fmu_common", ROOT / "plant" / "scara_plant_mapping.py"),
                  ROOT / "plant" / "documentation", native="scara_plant.native")
SOURCES = (CONTROLLER, PLANT)
CONTROLLER_FMI3 = FmuSource("LearningImpedanceController",
                            ROOT / "fmu_src" / "LearningImpedanceController_fmi3.py",
                            (ROOT / "fmu_src" / "lic_controller", ROOT / "fmu_common",
                             ROOT / "fmu_src" / "controller_mapping.py"),
                            ROOT / "fmu_src" / "documentation_fmi3", native="lic_controller.native",
                            fmi_version=3)
PLANT_FMI3 = FmuSource("ScaraPlant", ROOT / "plant" / "ScaraPlant_fmi3.py",
                       (ROOT / "plant" / "scara_plant", ROOT / "plant" / "sensor_models",
                        ROOT / "fmu_common", ROOT / "plant" / "scara_plant_mapping.py"),
                       ROOT / "plant" / "documentation_fmi3", native="scara_plant.native",
                       fmi_version=3)
SOURCES_BY_VERSION = {2: SOURCES, 3: (CONTROLLER_FMI3, PLANT_FMI3)}
FMI_VERSIONS = tuple(SOURCES_BY_VERSION)
BUILD_OPTIONS = {"canGetAndSetFMUstate": True, "canSerializeFMUstate": True,
                 "canHandleVariableCommunicationStepSize": False}
"""pythonfmu model options of both FMUs: their slaves implement the FMU state; a
communication step must be a whole number of samples of the FMU's grid (docs/hosts.md),
so a master must not shorten the last step to an arbitrary stop time."""
BUILD_OPTIONS_FMI3 = {"canGetAndSetFMUState": True, "canSerializeFMUState": True,
                      "canHandleVariableCommunicationStepSize": False}
"""The same for pythonfmu3 (FMI 3 spells the state options with a capital S)."""


def version_dir(out_dir: str | os.PathLike, fmi_version: int = 2) -> Path:
    """Where the FMUs of ``fmi_version`` are built: ``out_dir`` (FMI 2) or ``out_dir/fmi3``."""
    if fmi_version not in SOURCES_BY_VERSION:
        raise ValueError(f"fmi_version must be one of {FMI_VERSIONS}, got {fmi_version!r}")
    return Path(out_dir) / "fmi3" if fmi_version == 3 else Path(out_dir)


def _source_digest(source: FmuSource) -> str:
    digest = hashlib.sha256()
    digest.update(source.name.encode())
    if source.config is not None:
        digest.update(source.config.encode())
    for extra in source.files:
        digest.update(Path(extra).name.encode())
        digest.update(Path(extra).read_bytes())
    files = [source.script]
    for package in source.packages:
        files += sorted(p for p in package.rglob("*.py") if p.name not in source.excluded) \
            if package.is_dir() else [package]
    if source.documentation and source.documentation.exists():
        files += sorted(p for p in source.documentation.rglob("*") if p.is_file())
    for f in files:
        digest.update(str(f.relative_to(ROOT)).encode())
        digest.update(f.read_bytes())
    import fmu_loader  # the FMU's platform binary (loader) is part of what is built
    digest.update(fmu_loader.source_digest().encode())
    digest.update(b"loader" if fmu_loader.find_compiler() else b"no compiler")
    options = BUILD_OPTIONS_FMI3 if source.fmi_version == 3 else BUILD_OPTIONS
    digest.update(repr(sorted(options.items())).encode())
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


def _embed_loader(fmu: Path, checked: tuple = ()) -> None:
    """Replace pythonfmu's binary by the native FMI layer (:mod:`fmu_loader`), which C/C++
    FMI hosts can load and which avoids pythonfmu's binary's defects in every host; without
    a C compiler keep pythonfmu's binary (it needs a Python host) and say so."""
    import fmu_loader
    if fmu_loader.find_compiler() is None:
        print(f"lic build: no C compiler found: {fmu.name} keeps pythonfmu's binary and needs a "
              "Python FMI host (fmpy, ...), with pythonfmu's known defects; install gcc and "
              "rebuild (lic build --force) for the native layer (docs/hosts.md)", file=sys.stderr)
        return
    if not checked:
        fmu_loader.embed_loader(fmu)
        return
    import zipfile
    with zipfile.ZipFile(fmu) as z:
        sources = {n: z.read(n) for n in z.namelist() if n.startswith("resources/") and n.endswith(".py")}
    required = [m for m in fmu_loader.third_party_imports(sources) if m not in checked]
    fmu_loader.embed_loader(fmu, requires=tuple(required))
    names = required + [_DISTRIBUTIONS.get(m, m) for m in checked]
    fmu_loader._rewrite(fmu, {"resources/requirements.txt":
                              fmu_loader.requirements_text(names).encode()})


_DISTRIBUTIONS = {"pinocchio": "pin"}
"""PyPI names of modules whose distribution importlib cannot find (cmeel wheels)."""


def build_fmu(source: FmuSource, out_dir: str | os.PathLike = "build", force: bool = False) -> Path:
    """Build one FMU into ``out_dir`` (skipped when its sources have not changed).

    Returns the path of the ``.fmu`` file.
    """
    out_dir = version_dir(out_dir, source.fmi_version)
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
            if package.is_dir():
                # compiled kernels: only the library just built (none without a compiler), not
                # whatever an earlier build left in the package's _native folder
                shutil.copytree(package, dest, ignore=shutil.ignore_patterns(
                    "__pycache__", "*.pyc", "_native", *source.excluded))
                if library is not None and library.parent.parent.resolve() == package.resolve():
                    (dest / library.parent.name).mkdir()
                    shutil.copy2(library, dest / library.parent.name / library.name)
            else:
                shutil.copyfile(package, dest)
            project_files.append(dest)
        if source.config is not None:
            from fmu_common.axes import CONFIG_FILE
            (Path(tmp) / CONFIG_FILE).write_text(source.config, encoding="utf-8")
            project_files.append(Path(tmp) / CONFIG_FILE)
        for extra in source.files:
            dest = Path(tmp) / Path(extra).name
            shutil.copyfile(extra, dest)
            project_files.append(dest)
        doc = source.documentation if source.documentation and source.documentation.exists() else None
        if source.fmi_version == 3:
            from pythonfmu3.builder import FmuBuilder as Fmu3Builder
            built = Fmu3Builder.build_FMU(source.script, dest=Path(tmp) / "out",
                                          project_files=project_files, documentation_folder=doc,
                                          **BUILD_OPTIONS_FMI3)
        else:
            built = FmuBuilder.build_FMU(source.script, dest=Path(tmp) / "out",
                                         project_files=project_files, documentation_folder=doc,
                                         **BUILD_OPTIONS)
        _embed_loader(Path(built), source.checked)
        partial = out_dir / f".{source.name}.fmu.partial"
        shutil.copyfile(built, partial)
        os.replace(partial, fmu)
    stamp.write_text(digest)
    return fmu


def _is_current(out_dir: Path, source: FmuSource, digest: str) -> bool:
    """The FMU in ``out_dir`` was built from the sources as they are now."""
    fmu, stamp = out_dir / f"{source.name}.fmu", out_dir / f".{source.name}.sha256"
    return fmu.exists() and stamp.exists() and stamp.read_text() == digest


def _chosen(sources: dict | None, fmi_version: int) -> tuple:
    return SOURCES_BY_VERSION[fmi_version] if sources is None else tuple(sources.values())


def stale_fmus(out_dir: str | os.PathLike = "build", sources: dict | None = None,
               fmi_version: int = 2) -> list[str]:
    """The file names of the FMUs of ``sources`` (role -> :class:`FmuSource`; default the
    paper's pair of ``fmi_version``, :data:`SOURCES_BY_VERSION`) missing in their folder of
    ``out_dir`` (:func:`version_dir`) or built from other sources; empty when all are up to
    date."""
    version_dir(out_dir, fmi_version)  # an unknown version: ValueError
    return [f"{s.name}.fmu" for s in _chosen(sources, fmi_version)
            if not _is_current(version_dir(out_dir, s.fmi_version), s, _source_digest(s))]


def build_notice(out_dir: str | os.PathLike = "build", sources: dict | None = None,
                 fmi_version: int = 2) -> str | None:
    """What a command says before it builds the FMUs (a build takes seconds and prints
    nothing itself), or ``None`` when they are up to date."""
    stale = stale_fmus(out_dir, sources, fmi_version)
    if not stale:
        return None
    version = max(s.fmi_version for s in _chosen(sources, fmi_version))
    kind = " (FMI 3.0)" if version == 3 else ""
    return (f"building {' and '.join(stale)}{kind} into {version_dir(out_dir, version)} "
            "(first use, or their sources changed; a few seconds) ...")


def build_fmus(out_dir: str | os.PathLike = "build", force: bool = False,
               fmi_version: int = 2) -> dict[str, Path]:
    """Build both FMUs of ``fmi_version`` (2: into ``out_dir``, 3: into ``out_dir/fmi3``);
    returns ``{"controller": path, "plant": path}``."""
    version_dir(out_dir, fmi_version)  # an unknown version: ValueError
    controller, plant = SOURCES_BY_VERSION[fmi_version]
    return {"controller": build_fmu(controller, out_dir, force),
            "plant": build_fmu(plant, out_dir, force)}


# -- the controller for N axes, the URDF robot plant ------------------------------------------
def controller_source(units, names=None, fmi_version: int = 2) -> FmuSource:
    """The controller FMU for the task axes of ``units`` (per axis ``"m"``: a length, or
    ``"rad"``: an angle; :mod:`fmu_common.axes`).

    The SCARA's three axes are :data:`CONTROLLER` itself (no ``axes.json``); any other
    layout is the FMU ``LearningImpedanceController_<N>axes``.

    Parameters
    ----------
    units : sequence of str
    names : sequence of str, optional
        The axes' names in the variables' descriptions (default
        :func:`fmu_common.axes.default_names`).
    fmi_version : {2, 3}
        The FMU's FMI version (the same mapping: vectors of N entries or arrays of N).
    """
    from fmu_common.axes import SCARA, AxisLayout, default_names

    units = tuple(units)
    layout = AxisLayout(units, tuple(names) if names is not None else default_names(units))
    base = SOURCES_BY_VERSION[fmi_version][0]
    if layout == SCARA:
        return base
    from dataclasses import replace
    return replace(base, name=f"{base.name}_{layout.n}axes", config=layout.to_json())


ROBOT_DOCUMENTATION = ROOT / "plant" / "robot_documentation"


def robot_plant_source(robot=None) -> FmuSource:
    """The ``RobotPlant`` FMU of a URDF robot (:mod:`robot_plant`), its URDF bundled.

    The robot's URDF, end-effector frame and task joints fix the FMU (its axes, the names
    and units of its joint parameters); the other fields of ``robot`` are the defaults of
    its parameters, and ``X0``'s default is the task-space position at
    ``robot.initial_configuration``. Building needs pinocchio (and, for the default robot,
    example-robot-data).

    Parameters
    ----------
    robot : robot_plant.RobotParameters, optional
        Default: example-robot-data's UR5 (:class:`robot_plant.RobotParameters`'s defaults).

    Raises
    ------
    robot_plant.RobotDependencyError
        pinocchio or example-robot-data is missing (the message names the package).
    """
    from fmu_common.axes import AxisLayout
    from robot_plant import PlaneParameters, RobotParameters, RobotPlant
    from robot_plant.model import describe_joints
    from robot_plant.task_space import task_axes

    robot = RobotParameters() if robot is None else robot
    plant = RobotPlant(robot, PlaneParameters(stiffness=0.0))
    names, units = task_axes(plant.robot_model, robot)
    joints = describe_joints(plant.robot_model)
    urdf = Path(plant.robot_model.urdf)
    rm = plant.robot_model
    defaults = {"end_effector": robot.end_effector, "task_joints": list(robot.task_joints),
                "gravity": robot.gravity, "coulomb_velocity": robot.coulomb_velocity,
                "viscous_friction": rm.viscous.tolist(), "coulomb_friction": rm.coulomb.tolist(),
                "armature": [float(v) for v in rm.model.armature],
                "initial_configuration": rm.q0.tolist(),
                "orientation_reference": None if robot.orientation_reference is None
                else list(robot.orientation_reference),
                "substeps": robot.substeps, "condition_bound": robot.condition_bound,
                "rotation_bound": robot.rotation_bound, "X0": list(plant.X)}
    config = AxisLayout(units, names).to_json(urdf=urdf.name, joints=joints, defaults=defaults)
    return FmuSource("RobotPlant", ROOT / "plant" / "RobotPlant.py",
                     (ROOT / "plant" / "robot_plant", ROOT / "fmu_common"),
                     ROBOT_DOCUMENTATION, config=config, files=(urdf,), checked=("pinocchio",))


def structural_robot(robot):
    """What of a scenario's robot the ``RobotPlant`` FMU is built for.

    For example-robot-data's UR5 (``robot.urdf == ""``, no task joints) its end-effector
    frame, with the other parameters at :class:`robot_plant.RobotParameters`' defaults: the
    master sets them all per trial, so changing them rebuilds nothing. Another robot keeps
    all its values as the FMU's defaults (the UR5's would not fit it)."""
    from robot_plant import RobotParameters

    if robot.urdf or robot.task_joints:
        return robot
    return RobotParameters(end_effector=robot.end_effector)


def sources_for(scenario, fmi_version: int = 2) -> dict[str, FmuSource]:
    """``{"controller": ..., "plant": ...}``: the FMUs ``scenario`` runs on (the paper's pair
    for the SCARA; the controller of its axes and the ``RobotPlant`` of its robot).

    Raises
    ------
    ValueError
        ``fmi_version = 3`` for a robot scenario: the ``RobotPlant`` FMU is FMI 2.0 only.
    """
    version_dir("build", fmi_version)  # an unknown version: ValueError
    if scenario.plant == "scara":
        return dict(zip(("controller", "plant"), SOURCES_BY_VERSION[fmi_version]))
    if fmi_version != 2:
        raise ValueError(f"FMI {fmi_version}.0: the RobotPlant FMU of a robot scenario "
                         f"(plant = {scenario.plant!r}) is built as FMI 2.0 only; run it with "
                         "FMI 2.0 (the default)")
    return {"controller": controller_source(scenario.units, scenario.axis_names),
            "plant": robot_plant_source(structural_robot(scenario.robot))}


def build_for(scenario, out_dir: str | os.PathLike = "build", force: bool = False,
              fmi_version: int = 2) -> dict[str, Path]:
    """Build the two FMUs of ``scenario`` (:func:`sources_for`) into ``out_dir`` (FMI 3.0:
    ``out_dir/fmi3``); returns ``{"controller": path, "plant": path}``."""
    return {role: build_fmu(source, out_dir, force)
            for role, source in sources_for(scenario, fmi_version).items()}
