"""The rigid-body model of the robot: a URDF loaded by pinocchio, checked against the parameters.

pinocchio (PyPI ``pin``) and example-robot-data are optional dependencies of the project
(the ``robots`` extra). Without them this module still imports; :func:`load_model` raises
:class:`RobotDependencyError`, which names the package to install.
"""
from __future__ import annotations

from dataclasses import dataclass
import importlib.metadata
import os

import numpy as np

from .parameters import ParameterError, RobotParameters, per_joint

_NOT_IMPORTED = object()
pin = _NOT_IMPORTED
"""The ``pinocchio`` module once :func:`require_pinocchio` imported it (``None``: this Python
has none). Not imported with the package: ``import pinocchio`` takes about 0.1 s, which a
run of the SCARA plant (whose scenario module reads the robot's parameters) need not pay."""

UR5_URDF = "robots/ur_description/urdf/ur5_robot.urdf"
"""example-robot-data's UR5, relative to its share folder."""


class RobotDependencyError(ImportError):
    """pinocchio or example-robot-data is not installed."""


INSTALL_HINT = ("pip install pin example-robot-data (the project's extra: "
                "pip install -e '.[robots]')")
"""How to install what the robot plant needs, as its messages say."""


def require_pinocchio():
    """The ``pinocchio`` module, or :class:`RobotDependencyError` naming the package."""
    global pin
    if pin is _NOT_IMPORTED:
        try:
            import pinocchio
        except ImportError:   # exercised on hosts without the extra
            pinocchio = None
        pin = pinocchio
    if pin is None:
        raise RobotDependencyError(
            f"the robot plant needs pinocchio (PyPI package 'pin') in the Python that runs "
            f"it: {INSTALL_HINT}")
    return pin


def default_urdf() -> str:
    """Path of example-robot-data's UR5 URDF.

    Found through the installed distribution's file list (example-robot-data 4 to 6 ship
    the robots under ``cmeel.prefix/share/example-robot-data/``; newer ones may carry a Python
    loader, older ones none), so no loader module is needed.
    """
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        raise RobotDependencyError(
            "the default robot (UR5) comes from example-robot-data (PyPI package "
            f"'example-robot-data'): {INSTALL_HINT}; or give robot.urdf") from None
    for f in dist.files or ():
        if str(f).replace("\\", "/").endswith(UR5_URDF):
            path = str(dist.locate_file(f))
            if os.path.isfile(path):
                return path
    raise RobotDependencyError(f"example-robot-data {dist.version} is installed but has no "
                               f"{UR5_URDF}; give robot.urdf")


@dataclass
class RobotModel:
    """A loaded, checked model and the per-joint parameters expanded to one entry per joint.

    Attributes
    ----------
    model : pinocchio.Model
        With ``gravity`` and ``armature`` of the parameters applied.
    frame : int
        Index of the end-effector frame.
    task_joint_indices : tuple of int
        Velocity indices of ``RobotParameters.task_joints``.
    viscous, coulomb : ndarray, shape (nv,)
        Friction per joint.
    q0 : ndarray, shape (nv,)
        Initial configuration.
    urdf : str
        The file loaded.
    """

    model: object
    frame: int
    task_joint_indices: tuple
    viscous: np.ndarray
    coulomb: np.ndarray
    q0: np.ndarray
    urdf: str

    @property
    def nv(self) -> int:
        return self.model.nv


def describe_joints(robot_model: RobotModel) -> list[dict]:
    """Per velocity index (the order of ``q``): ``{"name": joint name, "unit": "rad" or "m"}``
    (a revolute or a prismatic joint)."""
    model = robot_model.model
    out = [None] * model.nv
    for name, joint in zip(list(model.names)[1:], list(model.joints)[1:]):
        short = joint.shortname()
        prismatic = "Prismatic" in short or short.startswith("JointModelP")
        out[joint.idx_v] = {"name": str(name), "unit": "m" if prismatic else "rad"}
    return out


def load_model(robot: RobotParameters) -> RobotModel:
    """Load and check the URDF of ``robot``.

    Raises
    ------
    RobotDependencyError
        pinocchio (or, for the default robot, example-robot-data) is missing.
    ParameterError
        The file cannot be read, the frame or a task joint does not exist, the model is not
        a chain of revolute/prismatic joints (``nq = nv``), its joint count does not match the
        task space (``nv = 6 + len(task_joints)``) or a per-joint parameter has the wrong length.
    """
    pin = require_pinocchio()
    path = robot.urdf or default_urdf()
    if not os.path.isfile(path):
        raise ParameterError("robot.urdf", path, "an existing URDF file")
    try:
        model = pin.buildModelFromUrdf(path)
    except Exception as exc:  # noqa: BLE001 - pinocchio raises ValueError/RuntimeError
        raise ParameterError("robot.urdf", path, f"a URDF pinocchio can read ({exc})") from None
    if model.nq != model.nv:
        raise ParameterError("robot.urdf", path, "a model of revolute and prismatic joints only "
                                                 f"(nq = nv; this one has nq = {model.nq}, "
                                                 f"nv = {model.nv})")
    nv = model.nv
    if not model.existFrame(robot.end_effector):
        names = ", ".join(f.name for f in model.frames)
        raise ParameterError("robot.end_effector", robot.end_effector, f"a frame of the URDF: {names}")
    indices = []
    for name in robot.task_joints:
        if not model.existJointName(name):
            raise ParameterError("robot.task_joints", name, "joint names of the URDF: "
                                 + ", ".join(list(model.names)[1:]))
        indices.append(model.joints[model.getJointId(name)].idx_v)
    if nv != 6 + len(indices):
        raise ParameterError("robot.task_joints", list(robot.task_joints),
                             f"{nv - 6} joint name(s): the task space X = [position, rotation, "
                             f"task joints] needs one coordinate per joint ({nv} joints)"
                             if nv > 6 else f"a robot with at least 6 joints (this one has {nv})")
    viscous = np.array(per_joint("robot.viscous_friction", robot.viscous_friction, nv))
    coulomb = np.array(per_joint("robot.coulomb_friction", robot.coulomb_friction, nv))
    model.armature = np.array(per_joint("robot.armature", robot.armature, nv))
    q0 = robot.initial_configuration
    if len(q0) != nv:
        raise ParameterError("robot.initial_configuration", list(q0), f"a list of {nv} joint angles")
    q0 = np.array(q0)
    if np.any(q0 < model.lowerPositionLimit) or np.any(q0 > model.upperPositionLimit):
        raise ParameterError("robot.initial_configuration", q0.tolist(),
                             f"angles within the URDF's limits {model.lowerPositionLimit.tolist()} "
                             f"to {model.upperPositionLimit.tolist()}")
    model.gravity = pin.Motion(np.array([0.0, 0.0, -robot.gravity]), np.zeros(3))
    return RobotModel(model, model.getFrameId(robot.end_effector), tuple(indices), viscous,
                      coulomb, q0, path)
