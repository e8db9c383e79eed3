"""The scenario of a learning run, as data.

The built-in default is the paper's experiment (Section IV). A TOML file overrides any part
of it; unknown sections or keys are errors. Sections and keys::

    [plant]        kind ("scara", the default, or "robot": a URDF robot, robot_plant)
    [trial]        step_size, samples, trials, seed
    [controller]   axes (N), units (per axis "m" or "rad"; [] = the plant's),
                   inertia, damping, stiffness (M_m, C_m, K_m of (32)),
                   k1, a, alpha, beta, lead (gains (22)/(35)), learning,
                   torque_limit, divergence_bound (SafetyLimits; 0 = off),
                   q_cutoff [Hz], q_order (the Q-filter of the update; 0 = off)
    [trajectory]   kind ("paper": the reference (33), its keys those of
                   lic_controller.reference.ReferenceTrajectory; "waypoints": waypoints =
                   [[[t, x], ...], ...] per axis, lic_controller.waypoints)
    [robot]        SCARA: m1, m2, m3, a2, a3, gravity, viscous_friction, coulomb_friction,
                   coulomb_velocity, substeps, integrator, tolerance;
                   robot: the fields of robot_plant.RobotParameters (urdf, end_effector, ...)
    [environment]  contact_stiffness, contact_height, contact_height_variation, contact_damping;
                   robot: also contact_normal (the plane {n . x = contact_height})
    [noise]        position_std, velocity_std, force_std (added to the measurements), seeded
    [sensors]      encoders, velocity estimator, force sensor (lic.sensors; all off)
    [master]       algorithm ("gauss-seidel" or "jacobi")

The sections ``[robot]`` and ``[environment]`` hold the keys of the plant's kind, and
``[trajectory]`` those of its kind: a file that sets ``plant.kind = "robot"`` starts from
:data:`DEFAULT_ROBOT_SCENARIO` (the paper's task on example-robot-data's UR5), one that sets
``trajectory.kind`` from that kind's default reference.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass
import math
from pathlib import Path
import tomllib

import numpy as np

from lic_controller.parameters import (LearningGains, ParameterError, SafetyLimits, TargetImpedance,
                                       TrialGrid, check_configuration, require_int)
from lic_controller.controller import check_derived_gains
from lic_controller.reference import ReferenceTrajectory
from lic_controller.waypoints import WaypointTrajectory
from robot_plant.parameters import ParameterError as RobotParameterError
from robot_plant.parameters import PlaneParameters, RobotParameters
from scara_plant.parameters import EnvironmentParameters, ScaraParameters
from scara_plant.parameters import ParameterError as PlantParameterError
from sensor_models import SensorParameters

from .sensors import DEFAULT_SENSORS, FMU_SEED_MAX, sensor_parameters

ROBOT_SENSORS = {**DEFAULT_SENSORS, "force_measured": [True] * 3 + [False] * 3}
"""A robot scenario's ``[sensors]``: every model off (the force sensor's channels are the
tool's position axes)."""

PARAMETER_ERRORS = (ParameterError, PlantParameterError, RobotParameterError)

PLANT_KINDS = ("scara", "robot")
TRAJECTORY_KINDS = ("paper", "waypoints")
AXIS_UNITS = ("m", "rad")

MASTER_ALGORITHMS = ("gauss-seidel", "jacobi")

DEFAULT_SCENARIO: dict = {
    "name": "paper-experiment",
    "plant": {"kind": "scara"},
    "trial": {"step_size": 1.0 / 244.0, "samples": 3600, "trials": 30, "seed": 0},
    "controller": {
        "axes": 3,
        "units": [],
        "inertia": [50.0, 40.0, 40.0],
        "damping": [200.0, 200.0, 200.0],
        "stiffness": [800.0, 1000.0, 1000.0],
        "k1": [100.0, 12.0, 12.0],
        "a": [2.5, 10.0 / 12.0, 10.0 / 12.0],
        "alpha": [1.0, 4.0, 4.0],
        "beta": [1.5, 1.0, 1.0],
        "lead": 1,
        "learning": True,
        "torque_limit": [0.0, 0.0, 0.0],
        "divergence_bound": [0.0, 0.0, 0.0],
        "q_cutoff": 0.0,
        "q_order": 2,
    },
    "trajectory": {
        "kind": "paper",
        "z_start": 0.0, "z_depth": 0.045, "z_down_time": 1500.0 / 244.0,
        "z_up_time": 3000.0 / 244.0, "theta2_start": 2.017, "theta2_end": 2.617,
        "theta3_start": 1.885, "theta3_end": 1.385, "theta_move_time": 3000.0 / 244.0,
    },
    "robot": {
        "m1": 1.5, "m2": 1.5, "m3": 1.0, "a2": 0.35, "a3": 0.30, "gravity": 9.81,
        "viscous_friction": [10.0, 0.5, 0.2], "coulomb_friction": [4.0, 0.4, 0.2],
        "coulomb_velocity": 0.02, "substeps": 1, "integrator": "dop853",
        "tolerance": 1e-11,
    },
    "environment": {
        "contact_stiffness": 5000.0, "contact_height": -0.02,
        "contact_height_variation": 0.002, "contact_damping": 0.0,
    },
    "noise": {"position_std": 0.0, "velocity_std": 0.0, "force_std": 0.0},
    "sensors": DEFAULT_SENSORS,
    "master": {"algorithm": "gauss-seidel"},
}

_T_DOWN, _T_END = 1500.0 / 244.0, 3000.0 / 244.0
DEFAULT_ROBOT_SCENARIO: dict = {
    "name": "ur5-plane",
    "plant": {"kind": "robot"},
    "trial": {"step_size": 1.0 / 244.0, "samples": 3600, "trials": 30, "seed": 0},
    "controller": {
        "axes": 6,
        "units": [],
        "inertia": [50.0, 50.0, 50.0, 40.0, 40.0, 40.0],
        "damping": [200.0] * 6,
        "stiffness": [800.0, 800.0, 800.0, 1000.0, 1000.0, 1000.0],
        "k1": [882.0, 342.0, 390.0, 32.4, 23.4, 7.0],
        "a": [2.5, 2.5, 2.5, 10.0 / 12.0, 10.0 / 12.0, 10.0 / 12.0],
        "alpha": [1.0, 1.0, 1.0, 4.0, 4.0, 4.0],
        "beta": [1.0] * 6,
        "lead": 1,
        "learning": True,
        "torque_limit": [0.0] * 6,
        "divergence_bound": [0.0] * 6,
        "q_cutoff": 0.0,
        "q_order": 2,
    },
    "trajectory": {
        "kind": "waypoints",
        "waypoints": [[[0.0, 0.61], [_T_END, 0.51]], [[0.0, 0.11], [_T_END, 0.26]],
                      [[0.0, 0.25], [_T_DOWN, 0.205], [_T_END, 0.25]],
                      [[0.0, 0.0], [_T_END, 0.1]], [[0.0, 0.0], [_T_END, -0.1]],
                      [[0.0, 0.0], [_T_END, 0.2]]],
    },
    "robot": {
        "urdf": "", "end_effector": "tool0", "task_joints": [], "gravity": 9.81,
        "viscous_friction": [2.0, 2.0, 1.5, 0.5, 0.5, 0.5],
        "coulomb_friction": [3.0, 3.0, 2.0, 0.8, 0.8, 0.8], "coulomb_velocity": 0.05,
        "armature": [0.4, 0.4, 0.4, 0.1, 0.1, 0.1],
        "initial_configuration": [0.0, -1.2, 1.6, -1.97, -1.57, 0.0],
        "orientation_reference": [], "substeps": 1, "condition_bound": 200.0,
        "rotation_bound": 0.5 * math.pi,
    },
    "environment": {
        "contact_normal": [0.0, 0.0, 1.0], "contact_stiffness": 5000.0, "contact_height": 0.230,
        "contact_height_variation": 0.002, "contact_damping": 0.0,
    },
    "noise": {"position_std": 0.0, "velocity_std": 0.0, "force_std": 0.0},
    "sensors": ROBOT_SENSORS,
    "master": {"algorithm": "gauss-seidel"},
}
"""The paper's task (Fig. 4) on example-robot-data's UR5 in its 6-D task space
``X = [x, y, z, φx, φy, φz]`` (docs/robots.md): the default of ``plant.kind = "robot"``."""


class ScenarioError(ValueError):
    """A scenario file or override is malformed (unknown key, wrong type, bad value)."""


def merge(base: dict, override: dict, path: str = "") -> dict:
    """``base`` with ``override`` applied; keys unknown to ``base`` are errors."""
    out = copy.deepcopy(base)
    for key, value in override.items():
        where = f"{path}{key}"
        if key not in base:
            allowed = ", ".join(sorted(base))
            raise ScenarioError(f"unknown key {where!r} in scenario; allowed here: {allowed}")
        if isinstance(base[key], dict):
            if not isinstance(value, dict):
                raise ScenarioError(f"{where!r} must be a table (section), got {value!r}")
            out[key] = merge(base[key], value, where + ".")
        else:
            if isinstance(value, dict):
                raise ScenarioError(f"{where!r} must be a value, not a table")
            out[key] = value
    return out


def default_data(plant: str = "scara") -> dict:
    """A copy of the default scenario of a plant kind (:data:`PLANT_KINDS`)."""
    if plant not in PLANT_KINDS:
        raise ScenarioError(f"'plant.kind' = {plant!r} is unknown; allowed: "
                            + ", ".join(repr(k) for k in PLANT_KINDS))
    return copy.deepcopy(DEFAULT_SCENARIO if plant == "scara" else DEFAULT_ROBOT_SCENARIO)


def _trajectory_default(plant: str, kind: str) -> dict:
    if kind not in TRAJECTORY_KINDS:
        raise ScenarioError(f"'trajectory.kind' = {kind!r} is unknown; allowed: "
                            + ", ".join(repr(k) for k in TRAJECTORY_KINDS))
    if kind == "paper":
        return copy.deepcopy(DEFAULT_SCENARIO["trajectory"])
    if plant == "robot":
        return copy.deepcopy(DEFAULT_ROBOT_SCENARIO["trajectory"])
    paper = WaypointTrajectory.from_reference(ReferenceTrajectory())
    return {"kind": "waypoints", "waypoints": paper.waypoints()}


_ABSENT = object()


def _tag(override: dict, section: str):
    """``override[section]["kind"]``, or :data:`_ABSENT` when it does not say."""
    part = override.get(section) if isinstance(override, dict) else None
    return part.get("kind", _ABSENT) if isinstance(part, dict) else _ABSENT


def merge_scenario(base: dict, override: dict) -> dict:
    """``base`` with ``override`` applied (:func:`merge`), where ``override`` may change the
    kinds: a new ``plant.kind`` starts from that kind's default scenario, a new
    ``trajectory.kind`` from that kind's default reference."""
    if not isinstance(override, dict):
        raise ScenarioError(f"a scenario is a table of sections, got {type(override).__name__}")
    plant = _tag(override, "plant")
    if plant is not _ABSENT and plant != base.get("plant", {}).get("kind", "scara"):
        if not isinstance(plant, str) or plant not in PLANT_KINDS:
            raise ScenarioError(f"'plant.kind' = {plant!r} is unknown; allowed: "
                                + ", ".join(repr(k) for k in PLANT_KINDS))
        base = default_data(plant)
    trajectory = _tag(override, "trajectory")
    if trajectory is not _ABSENT and trajectory != base["trajectory"].get("kind", "paper"):
        if not isinstance(trajectory, str) or trajectory not in TRAJECTORY_KINDS:
            raise ScenarioError(f"'trajectory.kind' = {trajectory!r} is unknown; allowed: "
                                + ", ".join(repr(k) for k in TRAJECTORY_KINDS))
        base = dict(base, trajectory=_trajectory_default(base["plant"]["kind"], trajectory))
    return merge(base, override)


@dataclass(frozen=True)
class Scenario:
    """A validated scenario. Build it with :func:`scenario_from_dict` or :func:`load_scenario`."""

    data: dict
    target: TargetImpedance
    gains: LearningGains
    grid: TrialGrid
    trajectory: ReferenceTrajectory | WaypointTrajectory
    robot: ScaraParameters | RobotParameters
    environment: EnvironmentParameters | PlaneParameters
    trials: int
    seed: int
    learning: bool
    contact_height_variation: float
    noise: dict
    master: str
    limits: SafetyLimits = None
    plant: str = "scara"
    """The plant's kind (:data:`PLANT_KINDS`)."""
    units: tuple = ("m", "rad", "rad")
    """Per task axis ``"m"`` (a length) or ``"rad"`` (an angle)."""
    sensors: SensorParameters = None
    """What the controller measures of the plant (the ``[sensors]`` and ``[noise]`` sections)."""

    @property
    def name(self) -> str:
        return self.data["name"]

    @property
    def n(self) -> int:
        """Number of task axes (the controller's and the plant's)."""
        return len(self.units)

    @property
    def axis_names(self) -> tuple:
        """The task axes' names: ``z1, theta2, theta3`` (31) for the SCARA; ``x, y, z, phi_x,
        phi_y, phi_z`` and the task joints' for a robot (:mod:`robot_plant.task_space`)."""
        if self.plant == "scara":
            return ("z1", "theta2", "theta3")
        return ("x", "y", "z", "phi_x", "phi_y", "phi_z") + tuple(self.robot.task_joints)

    @property
    def axis_labels(self) -> tuple:
        """The axes' names as the console and the plots show them (``θ2``, ``φx``)."""
        return tuple(a.replace("theta", "θ").replace("phi_", "φ") for a in self.axis_names)

    @property
    def contact_axes(self) -> tuple:
        """The axes the plane's force acts on: z1 for the SCARA (34), the position axes for a
        robot (``F = [f n, 0, 0, 0]``)."""
        return (0,) if self.plant == "scara" else (0, 1, 2)

    @property
    def contact_height(self) -> float:
        """The plane's nominal height ``X_s`` [m] (along its normal for a robot)."""
        env = self.environment
        return env.contact_height if self.plant == "scara" else env.height

    def contact_heights(self) -> np.ndarray:
        """``X_s`` of every trial: nominal plus a seeded uniform offset in ``±variation``."""
        rng = np.random.default_rng(self.seed)
        offsets = rng.uniform(-1.0, 1.0, self.trials) * self.contact_height_variation
        return self.contact_height + offsets

    def environment_for(self, contact_height: float):
        """The plant core's environment of a trial whose plane is at ``contact_height``."""
        env = self.environment
        if self.plant == "scara":
            return EnvironmentParameters(env.contact_stiffness, float(contact_height),
                                         env.contact_damping)
        return PlaneParameters(env.normal, float(contact_height), env.stiffness, env.damping)

    def with_overrides(self, override: dict) -> "Scenario":
        return scenario_from_dict(merge_scenario(self.data, override))


def _number(name, value, low=None, high=None):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ParameterError(name, value, "a finite number")
    if (low is not None and value < low) or (high is not None and value > high):
        raise ParameterError(name, value, f"a number in [{low}, {high}]")
    return float(value)


INT64 = (-2**63, 2**63 - 1)
"""TOML's integers: 64 bits (a longer one is refused, as the TOML specification says)."""

NAME_MAX = 100
"""The longest scenario ``name`` (it names the results folder)."""


def _check_integers(data, path: str = "") -> None:
    """Every integer in ``data`` fits in 64 bits; else :class:`ScenarioError` naming the key."""
    items = data.items() if isinstance(data, dict) else enumerate(data)
    for key, value in items:
        where = f"{path}{key}" if isinstance(data, dict) else f"{path[:-1]}[{key}]"
        if isinstance(value, (dict, list)):
            _check_integers(value, where + ".")
        elif isinstance(value, int) and not isinstance(value, bool) \
                and not INT64[0] <= value <= INT64[1]:
            digits = len(str(abs(value)))
            raise ScenarioError(f"parameter {where!r} is an integer of {digits} digits; allowed: "
                                f"an integer in [-2**63, 2**63 - 1] (TOML's 64 bits)")


def check_name(name) -> str:
    """The scenario's ``name``: it names the results folder, so it is a short, printable file
    name (no ``/``, ``\\``, control characters, not ``.`` or ``..``)."""
    if not isinstance(name, str) or not name.strip() or "/" in name or "\\" in name \
            or name in (".", "..") or len(name) > NAME_MAX \
            or any(ord(ch) < 32 or ord(ch) == 127 for ch in name):
        raise ScenarioError(f"'name' must be a file name of 1 to {NAME_MAX} printable characters "
                            f"without '/' or '\\' (it names the results folder), got {name!r}")
    return name


def scenario_from_dict(data: dict) -> Scenario:
    """Validate a full scenario dictionary (the default of its plant kind merged with overrides)."""
    if not isinstance(data, dict):
        raise ScenarioError(f"a scenario is a table of sections, got {type(data).__name__}")
    _check_integers(data)
    data = merge_scenario(default_data(), data)
    plant = data["plant"]["kind"]
    c, t, r, e = data["controller"], data["trial"], data["robot"], data["environment"]
    check_name(data["name"])
    n = require_int("controller.axes", c["axes"], 1, 1000)
    if plant == "scara" and n != 3:
        raise ParameterError("controller.axes", n, "3 for the SCARA (X = [z1, θ2, θ3]); a robot "
                                                   "plant (plant.kind = \"robot\") for other counts")
    robot = _robot_parameters(r, n) if plant == "robot" else None   # its axes, before the gains'
    units = _axis_units(c["units"], n, plant)
    try:
        target = TargetImpedance(*(_joint_vector(f"controller.{k}", c[k], n)
                                   for k in ("inertia", "damping", "stiffness")))
        gains = LearningGains(*(_joint_vector(f"controller.{k}", c[k], n)
                                for k in ("k1", "a", "alpha", "beta")), c["lead"],
                              q_cutoff=_joint_vector("controller.q_cutoff", c["q_cutoff"], n),
                              q_order=c["q_order"])
        grid = TrialGrid(t["step_size"], t["samples"])
        limits = SafetyLimits(_joint_vector("controller.torque_limit", c["torque_limit"], n),
                              _joint_vector("controller.divergence_bound", c["divergence_bound"], n))
        check_configuration(target, gains, grid, limits, joints=n)
        check_derived_gains(target, gains, grid)
    except ParameterError as exc:
        raise _in_section(exc, "controller", ("trial", ("step_size", "samples"))) from None
    if not isinstance(c["learning"], bool):
        raise ParameterError("controller.learning", c["learning"], "true or false")
    trajectory = _trajectory(data["trajectory"], n)
    variation = _number("environment.contact_height_variation", e["contact_height_variation"], 0.0, 1.0)
    if plant == "scara":
        robot = ScaraParameters(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in r.items()})
        env = EnvironmentParameters(e["contact_stiffness"], e["contact_height"], e["contact_damping"])
    else:
        env = PlaneParameters(e["contact_normal"], e["contact_height"], e["contact_stiffness"],
                              e["contact_damping"])
    noise = {k: _number(f"noise.{k}", v, 0.0, 1e3) for k, v in data["noise"].items()}
    if plant == "robot":         # the RobotPlant FMU measures exactly: no sensor models yet
        on = [f"noise.{k}" for k, v in noise.items() if v > 0.0] + \
             [f"sensors.{k}" for k, v in data["sensors"].items()
              if k != "force_measured" and v != ROBOT_SENSORS[k]]
        if on:
            raise ParameterError(on[0], (noise | data["sensors"])[on[0].split(".")[1]],
                                 f"its default (off) with plant.kind = \"robot\": the RobotPlant "
                                 f"FMU has no sensor models ([sensors] and [noise] are the "
                                 f"SCARA plant's)")
        data["sensors"] = {**data["sensors"], "force_measured": [True] * 3 + [False] * (n - 3)}
    sensors = sensor_parameters(data["sensors"], noise, grid.step_size, n)
    seed = require_int("trial.seed", t["seed"], 0, 2**63 - 1)
    if sensors.active and seed > FMU_SEED_MAX:
        raise ParameterError("trial.seed", seed, f"an integer in [0, {FMU_SEED_MAX}] when a sensor "
                                                 f"model or [noise] is on (the plant FMU's "
                                                 f"sensor_seed is a 32-bit FMI Integer)")
    algorithm = data["master"]["algorithm"]
    if algorithm not in MASTER_ALGORITHMS:
        raise ParameterError("master.algorithm", algorithm, " or ".join(MASTER_ALGORITHMS))
    return Scenario(data=data, target=target, gains=gains, grid=grid, trajectory=trajectory,
                    robot=robot, environment=env,
                    trials=require_int("trial.trials", t["trials"], 1, 1_000_000),
                    seed=seed, learning=c["learning"], contact_height_variation=variation,
                    noise=noise, master=algorithm, limits=limits, sensors=sensors,
                    plant=plant, units=units)


def _axis_units(value, n: int, plant: str) -> tuple:
    """``controller.units``: per axis "m" or "rad"; ``[]`` = the plant's (the SCARA's
    ``m, rad, rad``; a robot's ``m, m, m, rad, rad, rad`` and ``rad`` for its task joints)."""
    own = ("m", "rad", "rad") if plant == "scara" else ("m",) * 3 + ("rad",) * (n - 3)
    if value == []:
        return own
    allowed = f'a list of {n} units, each "m" (a length) or "rad" (an angle); [] = the plant\'s'
    if not isinstance(value, list) or len(value) != n or any(u not in AXIS_UNITS for u in value):
        raise ParameterError("controller.units", value, allowed)
    fixed = 3 if plant == "scara" else 6          # a robot's task joints may be prismatic ("m")
    if tuple(value[:fixed]) != own[:fixed]:
        raise ParameterError("controller.units", value, f"the plant's task space: {list(own)}"
                             + ("" if plant == "scara" else ", a task joint \"m\" if prismatic"))
    return tuple(value)


def _trajectory(section: dict, n: int):
    """The reference of ``[trajectory]`` for ``n`` axes."""
    kind = section["kind"]
    if kind == "paper":
        if n != 3:
            raise ParameterError("trajectory.kind", kind, f'"waypoints" for {n} axes (the paper\'s '
                                                          f'(33) has the SCARA\'s 3)')
        return ReferenceTrajectory(**{k: v for k, v in section.items() if k != "kind"})
    reference = WaypointTrajectory.from_waypoints(section["waypoints"])
    if reference.n != n:
        raise ParameterError("trajectory.waypoints", f"{reference.n} axes",
                             f"one list of [time, value] pairs per axis: {n} lists "
                             f"(controller.axes = {n})")
    return reference


def _robot_parameters(section: dict, n: int) -> RobotParameters:
    """``[robot]`` of a robot plant as :class:`robot_plant.RobotParameters` (no pinocchio
    needed; the model's own checks come when the plant is built)."""
    keys = {k: (tuple(v) if isinstance(v, list) else v) for k, v in section.items()}
    if keys["orientation_reference"] == ():
        keys["orientation_reference"] = None            # TOML has no null: [] = at the start
    robot = RobotParameters(**keys)
    if 6 + len(robot.task_joints) != n:
        raise ParameterError("controller.axes", n, f"{6 + len(robot.task_joints)}: the robot's "
                             f"task space is the tool's position and rotation (6) and its "
                             f"task joints ({len(robot.task_joints)}, robot.task_joints)")
    return robot


def _joint_vector(name, value, n: int = 3):
    """A scenario value per axis: a number (every axis) or a list of ``n``."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return [value] * n
    if not isinstance(value, list) or len(value) != n:
        names = " (z1, θ2, θ3)" if n == 3 else ""
        raise ParameterError(name, value, f"a number or a list of {n} numbers{names}")
    return value


_CORE_NAMES = {"M_m": "inertia", "C_m": "damping", "K_m": "stiffness"}


def _in_section(exc: ParameterError, section: str, other) -> ParameterError:
    """The core's error, with the parameter named as in the scenario file (``controller.beta``)."""
    name = exc.name
    if "." in name:
        return exc
    other_section, keys = other
    full = f"{other_section}.{name}" if name in keys else f"{section}.{_CORE_NAMES.get(name, name)}"
    return ParameterError(full, exc.value, exc.allowed)


TOML_MAX_BYTES = 16 << 20
"""The largest TOML file read [bytes]."""


def read_toml(path, what: str, error=None) -> dict:
    """Read the TOML file ``path``; an unreadable or invalid file raises ``error``
    (default :class:`ScenarioError`) whose message names ``what`` and the file."""
    error = ScenarioError if error is None else error
    try:
        with open(path, "rb") as fh:
            raw = fh.read(TOML_MAX_BYTES + 1)
    except OSError as exc:
        raise error(f"cannot read {what} {str(path)!r}: {exc.strerror}") from None
    if len(raw) > TOML_MAX_BYTES:
        raise error(f"{what} {str(path)!r} is larger than {TOML_MAX_BYTES} bytes: not a "
                    f"{what}")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{what} {str(path)!r} is not UTF-8 text (byte {exc.start}); TOML files "
                    f"are UTF-8") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{what} {str(path)!r} is not valid TOML: {exc}") from None
    except RecursionError:
        raise error(f"{what} {str(path)!r} nests arrays or tables too deeply") from None


def load_scenario(path: str | None = None, overrides: dict | None = None) -> Scenario:
    """The default scenario, overridden by the TOML file at ``path`` and then ``overrides``.

    A file that sets no ``name`` gives the scenario the file's name without its suffix
    (``stiff.toml`` -> ``stiff``), which names its results folder.
    """
    data = read_toml(path, "scenario file", ScenarioError) if path else {}
    if path and "name" not in data:
        stem = "".join("_" if ord(ch) < 32 or ord(ch) == 127 or ch == "\\" else ch
                       for ch in Path(path).stem)[:NAME_MAX]
        data = {**data, "name": stem if stem.strip() and stem not in (".", "..")
                else DEFAULT_SCENARIO["name"]}
    merged = merge_scenario(default_data(), data)
    if overrides:
        merged = merge_scenario(merged, overrides)
    return scenario_from_dict(merged)


def default_scenario() -> Scenario:
    """The paper's experiment."""
    return scenario_from_dict({})
