"""Parameters of the URDF robot plant and of its contact plane, with their validation.

Nothing here needs pinocchio: a scenario can be checked on a host without it. The checks
that need the model (one entry per joint, the end-effector frame exists) are made when the
model is loaded (:mod:`robot_plant.model`).

The defaults are example-robot-data's UR5 with documented choices for what its URDF leaves
out (the URDF's ``<dynamics damping="0" friction="0"/>``):

* joint friction, viscous ``b = [2, 2, 1.5, 0.5, 0.5, 0.5] N m s/rad`` and Coulomb
  ``F_c = [3, 3, 2, 0.8, 0.8, 0.8] N m`` smoothed as ``F_c tanh(q̇ / 0.05 rad/s)``: what a
  feedback-only first trial suffers and learning removes (as the SCARA's);
* the reflected rotor inertia of the joint drives (``armature``, added to the diagonal of
  the joint-space inertia ``M̄(q)`` of (1)): ``[0.4, 0.4, 0.4, 0.1, 0.1, 0.1] kg m²``, a
  rotor of some 4e-5 (1e-5) kg m² behind a 100:1 gear. The URDF has none; without it the
  last wrist joint has 0.017 kg m² and the task's orientation axes become the fastest modes
  of the robot (see docs/robots.md);
* the start configuration ``q0 = [0, -1.2, 1.6, -1.97, -1.57, 0] rad``: the tool flange
  ``tool0`` points straight down 0.61 m in front of the base, the elbow is bent (1.6 rad) and
  the wrist is far from its singularity (``q5 = -π/2``);
* the contact plane (6) is horizontal (``normal = [0, 0, 1]``), ``K_s = 5000 N/m``, its
  surface 20 mm below the start of the tool (``height = 0.230 m``).
"""
from __future__ import annotations

from dataclasses import dataclass
import math


class ParameterError(ValueError):
    """A robot or plane parameter is out of its allowed range."""

    def __init__(self, name: str, value, allowed: str):
        self.name, self.value, self.allowed = name, value, allowed
        super().__init__(f"parameter {name!r} = {value!r} is invalid; allowed: {allowed}")


def _number(name, value, low=None, high=None, low_open=False):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ParameterError(name, value, "a finite number" + _range(low, high, low_open))
    value = float(value)
    if (low is not None and (value < low or (low_open and value == low))) or \
            (high is not None and value > high):
        raise ParameterError(name, value, "a number" + _range(low, high, low_open))
    return value


def _range(low, high, low_open):
    if low is None and high is None:
        return ""
    lo = "(" if low_open else "["
    return f" in {lo}{low:g}, {'inf' if high is None else format(high, 'g')}" + \
        ("]" if high is not None else ")")


def _numbers(name, value, low=None, high=None, size=None, scalar_ok=True):
    """A tuple of finite numbers (a scalar stays a scalar when ``scalar_ok``)."""
    if scalar_ok and isinstance(value, (int, float)) and not isinstance(value, bool):
        return _number(name, value, low, high)
    allowed = "a number or a list of numbers" if scalar_ok else "a list of numbers"
    if size is not None:
        allowed = f"a list of {size} numbers" + (" (or one number)" if scalar_ok else "")
    if isinstance(value, (str, bytes)) or not hasattr(value, "__len__"):
        raise ParameterError(name, value, allowed)
    if size is not None and len(value) != size:
        raise ParameterError(name, value, allowed)
    return tuple(_number(f"{name}[{i + 1}]", v, low, high) for i, v in enumerate(value))


def per_joint(name: str, value, joints: int) -> tuple:
    """``value`` (a number or one per joint) as a tuple of ``joints`` floats."""
    if isinstance(value, float):
        return (value,) * joints
    if len(value) != joints:
        raise ParameterError(name, list(value), f"a number or a list of {joints} numbers "
                                                f"(one per joint of the model)")
    return tuple(value)


UR5_START = (0.0, -1.2, 1.6, -1.97, -1.57, 0.0)
"""The UR5's default start configuration [rad] (see the module docstring)."""


@dataclass(frozen=True)
class RobotParameters:
    """The robot: its URDF, end-effector frame, friction, drives and task space.

    Parameters
    ----------
    urdf : str
        Path of the URDF file; ``""`` is example-robot-data's UR5
        (:func:`robot_plant.model.default_urdf`).
    end_effector : str
        Name of the frame whose origin is the tool point (the contact point) and whose
        orientation is the task's; the UR5's flange ``tool0`` by default.
    task_joints : tuple of str
        Joints whose angles are appended to ``X`` after the 6 pose coordinates, for a robot
        with more than 6 joints (the task space must have one coordinate per joint: ``J``
        of (3) is square). Empty for the UR5.
    gravity : float
        Gravitational acceleration along the world's ``-z`` [m/s²], in [0, 100]; not
        compensated by the plant (the learning learns it).
    viscous_friction, coulomb_friction : float or tuple of float
        Per joint ``b`` [N m s/rad] and ``F_c`` [N m], >= 0: joint friction
        ``b q̇ + F_c tanh(q̇ / v_c)``.
    coulomb_velocity : float
        ``v_c`` [rad/s], > 0.
    armature : float or tuple of float
        Reflected rotor inertia per joint [kg m²], >= 0, added to the diagonal of ``M̄(q)``.
    initial_configuration : tuple of float
        Joint angles ``q`` [rad] the robot starts from (and the seed of the inverse
        kinematics when an initial task-space position is given).
    orientation_reference : tuple of 3 float or None
        ``R_0`` as a rotation vector in the world frame [rad]; ``None``: the orientation of
        the end-effector frame at ``initial_configuration``. The orientation coordinates of
        ``X`` are the rotation vector of ``R_0ᵀ R(q)``.
    substeps : int
        Fixed RK4 sub-steps per sample, in [1, 10000].
    condition_bound : float
        Largest condition number of the task Jacobian ``J_X`` accepted at a communication
        point, > 1; beyond it the plant refuses the step (:class:`~robot_plant.task_space.SingularityError`).
    rotation_bound : float
        Largest rotation angle ``|log(R_0ᵀ R)|`` accepted [rad], in (0, 3.1]: the rotation
        vector is one-to-one only below π.
    """

    urdf: str = ""
    end_effector: str = "tool0"
    task_joints: tuple = ()
    gravity: float = 9.81
    viscous_friction: tuple = (2.0, 2.0, 1.5, 0.5, 0.5, 0.5)
    coulomb_friction: tuple = (3.0, 3.0, 2.0, 0.8, 0.8, 0.8)
    coulomb_velocity: float = 0.05
    armature: tuple = (0.4, 0.4, 0.4, 0.1, 0.1, 0.1)
    initial_configuration: tuple = UR5_START
    orientation_reference: tuple | None = None
    substeps: int = 1
    condition_bound: float = 200.0
    rotation_bound: float = 0.5 * math.pi

    def __post_init__(self):
        if not isinstance(self.urdf, str):
            raise ParameterError("robot.urdf", self.urdf, "a path (text); '' for the UR5")
        if not isinstance(self.end_effector, str) or not self.end_effector:
            raise ParameterError("robot.end_effector", self.end_effector, "a frame name of the URDF")
        joints = self.task_joints
        if isinstance(joints, str) or not isinstance(joints, (tuple, list)) or \
                not all(isinstance(j, str) and j for j in joints):
            raise ParameterError("robot.task_joints", joints, "a list of joint names")
        object.__setattr__(self, "task_joints", tuple(joints))
        object.__setattr__(self, "gravity", _number("robot.gravity", self.gravity, 0.0, 100.0))
        for name in ("viscous_friction", "coulomb_friction", "armature"):
            object.__setattr__(self, name, _numbers(f"robot.{name}", getattr(self, name), 0.0, 1e6))
        object.__setattr__(self, "coulomb_velocity",
                           _number("robot.coulomb_velocity", self.coulomb_velocity, 0.0, 1e3, True))
        object.__setattr__(self, "initial_configuration",
                           _numbers("robot.initial_configuration", self.initial_configuration,
                                    -100.0, 100.0, scalar_ok=False))
        if self.orientation_reference is not None:
            object.__setattr__(self, "orientation_reference",
                               _numbers("robot.orientation_reference", self.orientation_reference,
                                        -10.0, 10.0, size=3, scalar_ok=False))
        s = self.substeps
        if isinstance(s, bool) or not isinstance(s, int) or not (1 <= s <= 10000):
            raise ParameterError("robot.substeps", s, "an integer in [1, 10000]")
        object.__setattr__(self, "condition_bound",
                           _number("robot.condition_bound", self.condition_bound, 1.0, 1e12, True))
        object.__setattr__(self, "rotation_bound",
                           _number("robot.rotation_bound", self.rotation_bound, 0.0, 3.1, True))


@dataclass(frozen=True)
class PlaneParameters:
    """The environment (6): a one-sided compliant plane.

    The plane is ``{x : n·x = height}`` in the world frame. While the tool point ``p`` is on
    its far side (depth ``δ = height - n·p > 0``) it pushes along ``n`` with
    ``f = max(0, K_s δ - D_s n·ṗ)``; it never pulls. The controller does not know it.

    Parameters
    ----------
    normal : tuple of 3 float
        ``n`` in the world frame (normalised here), not zero.
    height : float
        Offset of the undeformed surface along ``n`` [m] (the ``X_s`` of (6); it changes per
        trial in the experiment).
    stiffness : float
        ``K_s`` [N/m], in [0, 1e9] (0 removes the plane).
    damping : float
        ``D_s`` while in contact [N s/m], in [0, 1e7] (the paper: 0).
    """

    normal: tuple = (0.0, 0.0, 1.0)
    height: float = 0.230
    stiffness: float = 5000.0
    damping: float = 0.0

    def __post_init__(self):
        n = _numbers("environment.contact_normal", self.normal, -1e6, 1e6, size=3, scalar_ok=False)
        norm = math.sqrt(sum(v * v for v in n))
        if not norm > 1e-12:
            raise ParameterError("environment.contact_normal", list(n), "a non-zero vector of 3 numbers")
        object.__setattr__(self, "normal", tuple(v / norm for v in n))
        object.__setattr__(self, "height", _number("environment.contact_height", self.height, -100.0, 100.0))
        object.__setattr__(self, "stiffness",
                           _number("environment.contact_stiffness", self.stiffness, 0.0, 1e9))
        object.__setattr__(self, "damping", _number("environment.contact_damping", self.damping, 0.0, 1e7))
