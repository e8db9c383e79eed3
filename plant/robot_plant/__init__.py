"""A URDF robot (pinocchio) in the paper's task space, with a compliant contact plane.

* :mod:`robot_plant.parameters` -- robot (URDF, frame, friction, drives), plane (6), validation
* :mod:`robot_plant.model`      -- the URDF loaded by pinocchio (the default: example-robot-data's UR5)
* :mod:`robot_plant.task_space` -- ``X = h(q)`` (2), ``Ẋ = J_X q̇``, ``Ẍ`` (3), inverse kinematics
* :mod:`robot_plant.dynamics`   -- joint-space dynamics (1) with friction and contact, RK4
* :mod:`robot_plant.plant`      -- the plant stepped over a sample with the torque held
* :mod:`robot_plant.linearize`  -- the sampled plant linearised along a reference (for the analysis)

pinocchio and example-robot-data are optional (the ``robots`` extra): without them the
package imports, and building a plant raises :class:`~robot_plant.model.RobotDependencyError`
naming the package to install.
"""
from .parameters import ParameterError, PlaneParameters, RobotParameters
from .model import RobotDependencyError, default_urdf, load_model
from .task_space import SingularityError, TaskSpace
from .plant import PlantInputError, RobotPlant

__all__ = ["ParameterError", "PlaneParameters", "RobotParameters", "RobotDependencyError",
           "default_urdf", "load_model", "SingularityError", "TaskSpace", "PlantInputError",
           "RobotPlant"]
