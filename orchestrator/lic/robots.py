"""A scenario's URDF robot (``plant.kind = "robot"``) as the plant core and the plant FMU see it.

:mod:`lic.scenario` reads and checks the sections; this module maps a robot scenario onto
:mod:`robot_plant` for the in-process run (:func:`make_plant`) and onto the parameters of the
``RobotPlant`` FMU for the master and the SSP export (:func:`plant_parameters`), the same
values both ways, so the two engines give the same numbers.
"""
from __future__ import annotations

from robot_plant.parameters import per_joint
from robot_plant.plant import PlantInputError
from robot_plant.task_space import SingularityError

from .scenario import Scenario

PLANT_ERRORS = (SingularityError, PlantInputError)
"""What a robot plant core raises when a step cannot be taken (a near-singular Jacobian, a
non-finite torque): the trial is stopped there, as the FMU's fmi2Discard stops it."""

PER_JOINT = ("viscous_friction", "coulomb_friction", "armature", "initial_configuration")
"""The robot parameters with one value per joint (a scenario may give one number for all)."""


def make_plant(scenario: Scenario, contact_height: float):
    """The plant core of one trial: the robot at rest at ``X_d(0)``, the plane at ``contact_height``."""
    from robot_plant.plant import RobotPlant

    return RobotPlant(scenario.robot, scenario.environment_for(contact_height),
                      scenario.trajectory.initial_position())


def check_plant(scenario: Scenario) -> None:
    """Build the scenario's plant core once, so that what only the model can check (the
    URDF, the frame, one value per joint, a start pose ``X_d(0)`` the robot reaches away from
    singularities) is refused before any trial, on either engine, with the key named.

    Raises
    ------
    robot_plant.ParameterError, robot_plant.RobotDependencyError
    """
    from robot_plant.parameters import ParameterError

    start = [round(v, 6) for v in scenario.trajectory.initial_position()]
    try:
        make_plant(scenario, scenario.contact_height)
    except SingularityError as exc:
        raise ParameterError("trajectory.waypoints", f"X_d(0) = {start}",
                             f"a start pose of the reference away from singularities ({exc})") from None
    except ParameterError as exc:
        if exc.name != "initial_position":
            raise
        raise ParameterError("trajectory.waypoints", f"X_d(0) = {start}",
                             f"{exc.allowed}; or change robot.initial_configuration, "
                             f"robot.condition_bound") from None


def plant_parameters(scenario: Scenario, contact_height: float) -> dict:
    """The ``RobotPlant`` FMU's parameters for one trial of a robot scenario.

    ``urdf`` is left empty: the FMU uses the URDF it was built with
    (:func:`lic.build.sources_for` bundles the scenario's).
    """
    r, env, n = scenario.robot, scenario.environment_for(contact_height), scenario.n
    p = {"urdf": "", "end_effector": r.end_effector, "task_joints": ",".join(r.task_joints),
         "gravity": r.gravity, "coulomb_velocity": r.coulomb_velocity,
         "condition_bound": r.condition_bound, "rotation_bound": r.rotation_bound,
         "substeps": r.substeps, "step_size": scenario.grid.step_size}
    for name in PER_JOINT:
        for i, value in enumerate(per_joint(f"robot.{name}", getattr(r, name), n)):
            p[f"{name}[{i + 1}]"] = float(value)
    p["orientation_at_start"] = r.orientation_reference is None
    for i, value in enumerate(r.orientation_reference or (0.0, 0.0, 0.0)):
        p[f"orientation_reference[{i + 1}]"] = float(value)
    # the normal as the scenario gives it: the FMU normalises it as the core does here
    for i, value in enumerate(scenario.data["environment"]["contact_normal"]):
        p[f"environment.contact_normal[{i + 1}]"] = float(value)
    p["environment.contact_height"] = env.height
    p["environment.contact_stiffness"] = env.stiffness
    p["environment.contact_damping"] = env.damping
    for i, value in enumerate(scenario.trajectory.initial_position()):
        p[f"X0[{i + 1}]"] = float(value)
    return p
