"""The scenario of a learning run, as data.

The built-in default is the paper's experiment (Section IV). A TOML file overrides any part
of it; unknown sections or keys are errors. Sections and keys::

    [trial]        step_size, samples, trials, seed
    [controller]   inertia, damping, stiffness (M_m, C_m, K_m of (32)),
                   k1, a, alpha, beta, lead (gains (22)/(35)), learning,
                   torque_limit, divergence_bound (SafetyLimits; 0 = off),
                   q_cutoff [Hz], q_order (the Q-filter of the update; 0 = off)
    [trajectory]   the reference (33), see lic_controller.reference.ReferenceTrajectory
    [robot]        m1, m2, m3, a2, a3, gravity, viscous_friction, coulomb_friction,
                   coulomb_velocity, substeps, integrator, tolerance
    [environment]  contact_stiffness, contact_height, contact_height_variation, contact_damping
    [noise]        position_std, velocity_std, force_std (added to the measurements), seeded
    [sensors]      encoders, velocity estimator, force sensor (lic.sensors; all off)
    [master]       algorithm ("gauss-seidel" or "jacobi")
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
from scara_plant.parameters import EnvironmentParameters, ScaraParameters
from scara_plant.parameters import ParameterError as PlantParameterError
from sensor_models import SensorParameters

from .sensors import DEFAULT_SENSORS, FMU_SEED_MAX, sensor_parameters

PARAMETER_ERRORS = (ParameterError, PlantParameterError)

MASTER_ALGORITHMS = ("gauss-seidel", "jacobi")

DEFAULT_SCENARIO: dict = {
    "name": "paper-experiment",
    "trial": {"step_size": 1.0 / 244.0, "samples": 3600, "trials": 30, "seed": 0},
    "controller": {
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


@dataclass(frozen=True)
class Scenario:
    """A validated scenario. Build it with :func:`scenario_from_dict` or :func:`load_scenario`."""

    data: dict
    target: TargetImpedance
    gains: LearningGains
    grid: TrialGrid
    trajectory: ReferenceTrajectory
    robot: ScaraParameters
    environment: EnvironmentParameters
    trials: int
    seed: int
    learning: bool
    contact_height_variation: float
    noise: dict
    master: str
    limits: SafetyLimits = None
    sensors: SensorParameters = None
    """What the controller measures of the plant (the ``[sensors]`` and ``[noise]`` sections)."""

    @property
    def name(self) -> str:
        return self.data["name"]

    def contact_heights(self) -> np.ndarray:
        """``X_s`` of every trial: nominal plus a seeded uniform offset in ``±variation``."""
        rng = np.random.default_rng(self.seed)
        offsets = rng.uniform(-1.0, 1.0, self.trials) * self.contact_height_variation
        return self.environment.contact_height + offsets

    def environment_for(self, contact_height: float) -> EnvironmentParameters:
        return EnvironmentParameters(self.environment.contact_stiffness, float(contact_height),
                                     self.environment.contact_damping)

    def with_overrides(self, override: dict) -> "Scenario":
        return scenario_from_dict(merge(self.data, override))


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
    """Validate a full scenario dictionary (the default merged with overrides)."""
    if not isinstance(data, dict):
        raise ScenarioError(f"a scenario is a table of sections, got {type(data).__name__}")
    _check_integers(data)
    data = merge(DEFAULT_SCENARIO, data)
    c, t, r, e = data["controller"], data["trial"], data["robot"], data["environment"]
    check_name(data["name"])
    try:
        target = TargetImpedance(*(_joint_vector(f"controller.{k}", c[k])
                                   for k in ("inertia", "damping", "stiffness")))
        gains = LearningGains(*(_joint_vector(f"controller.{k}", c[k])
                                for k in ("k1", "a", "alpha", "beta")), c["lead"],
                              q_cutoff=_joint_vector("controller.q_cutoff", c["q_cutoff"]),
                              q_order=c["q_order"])
        grid = TrialGrid(t["step_size"], t["samples"])
        limits = SafetyLimits(_joint_vector("controller.torque_limit", c["torque_limit"]),
                              _joint_vector("controller.divergence_bound", c["divergence_bound"]))
        check_configuration(target, gains, grid, limits, joints=3)
        check_derived_gains(target, gains, grid)
    except ParameterError as exc:
        raise _in_section(exc, "controller", ("trial", ("step_size", "samples"))) from None
    if not isinstance(c["learning"], bool):
        raise ParameterError("controller.learning", c["learning"], "true or false")
    trajectory = ReferenceTrajectory(**data["trajectory"])
    robot = ScaraParameters(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in r.items()})
    env = EnvironmentParameters(e["contact_stiffness"], e["contact_height"], e["contact_damping"])
    variation = _number("environment.contact_height_variation", e["contact_height_variation"], 0.0, 1.0)
    noise = {k: _number(f"noise.{k}", v, 0.0, 1e3) for k, v in data["noise"].items()}
    sensors = sensor_parameters(data["sensors"], noise, grid.step_size)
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
                    noise=noise, master=algorithm, limits=limits, sensors=sensors)


def _joint_vector(name, value):
    """A scenario value per joint: a number (all three joints) or a list of 3."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return [value] * 3
    if not isinstance(value, list) or len(value) != 3:
        raise ParameterError(name, value, "a number or a list of 3 numbers (z1, θ2, θ3)")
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
    merged = merge(DEFAULT_SCENARIO, data)
    if overrides:
        merged = merge(merged, overrides)
    return scenario_from_dict(merged)


def default_scenario() -> Scenario:
    """The paper's experiment."""
    return scenario_from_dict({})
