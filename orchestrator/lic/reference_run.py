"""The in-process reference run: the same cores as the FMUs, stepped without FMI.

It follows the master's orderings (:data:`lic.master.ORDERINGS`; Gauss-Seidel: plant outputs
-> sensors -> controller -> plant; Jacobi: both step on the previous exchange) and measures
the plant with the same sensor models as the plant FMU (:class:`sensor_models.SensorModel`
of the scenario's ``[sensors]`` and ``[noise]``, seeded per trial), so the FMU path
reproduces it bit for bit (``tests/test_master_paths.py``). The plant core is the SCARA's
(:class:`scara_plant.plant.ScaraPlant`) or, for ``plant.kind = "robot"``, the URDF robot's
(:func:`lic.robots.make_plant`, which has no sensor models: a robot scenario measures exactly).
"""
from __future__ import annotations

import time

import numpy as np

from lic_controller.controller import LearningImpedanceController
from lic_controller.memory import MemoryStore
from scara_plant.plant import ScaraPlant
from sensor_models import SensorModel

from .scenario import Scenario
from .trial import TrialRecord


def make_controller(scenario: Scenario, store: MemoryStore | None = None,
                    key: str = "controller", memory_file: str = "",
                    learning: bool | None = None,
                    accept_other_gains: bool = False) -> LearningImpedanceController:
    """A core controller with the scenario's impedance, gains, grid and built-in reference."""
    return LearningImpedanceController(
        scenario.target, scenario.gains, scenario.grid, reference=scenario.trajectory,
        learning=scenario.learning if learning is None else learning, key=key,
        store=MemoryStore() if store is None else store, memory_file=memory_file,
        limits=scenario.limits, accept_other_gains=accept_other_gains)


def run_trial_in_process(scenario: Scenario, controller: LearningImpedanceController,
                         trial: int, contact_height: float) -> TrialRecord:
    """Step one trial of the cores; the controller must be at the start of a trial."""
    grid = scenario.grid
    h, samples = grid.step_size, grid.samples
    if scenario.plant == "scara":
        plant = ScaraPlant(scenario.robot, scenario.environment_for(contact_height),
                           scenario.trajectory.initial_position())
        position, velocity = "q", "qd"        # joint space = task space (J = I)
    else:
        from .robots import make_plant
        plant = make_plant(scenario, contact_height)
        position, velocity = "X", "Xdot"
    rec = TrialRecord.empty(trial, samples, h, contact_height, scenario.n)
    sensors = SensorModel(scenario.sensors, h, scenario.seed, trial, samples)
    if sensors.active:
        rec.set_measured(*(np.zeros((samples, scenario.n)) for _ in range(3)))
    jacobi, scara = scenario.master == "jacobi", scenario.plant == "scara"
    torque = [0.0] * scenario.n
    start = time.perf_counter()
    for j in range(samples):
        x, x_dot, force = getattr(plant, position), getattr(plant, velocity), plant.force
        rec.X[j], rec.Xdot[j], rec.F[j] = x, x_dot, force
        mx, mxd, mf = sensors.measure(j, x, x_dot, force)
        if sensors.active:
            rec.X_meas[j], rec.Xdot_meas[j], rec.F_meas[j] = mx, mxd, mf
        T, z, m = controller.step_lists(mx, mxd, mf)
        rec.T[j], rec.z[j], rec.m[j] = T, z, m
        # Gauss-Seidel: the torque of sample j acts over [t_j, t_j+1); Jacobi: both step on
        # the previous exchange, so the plant still holds T_{j-1}
        plant.set_torque(torque if jacobi else T)
        if scara:
            plant.step(h)                              # its first stage is Xddot at t_j
            rec.Xddot[j] = plant.acceleration_at_start
        else:
            rec.Xddot[j] = plant.acceleration          # a robot's: Xddot at t_j, then the step
            plant.step(h)
        torque = T
    rec.wall_time_s = time.perf_counter() - start
    rec.completed = controller.completed
    return rec


def run_in_process(scenario: Scenario, trials: int | None = None,
                   store: MemoryStore | None = None, learning_schedule=None):
    """Run the scenario's trials on the cores; returns the list of :class:`TrialRecord`.

    Parameters
    ----------
    scenario : Scenario
    trials : int, optional
        Number of trials (default: the scenario's).
    store : MemoryStore, optional
        Where the learned profile lives (default: a fresh private store).
    learning_schedule : sequence of bool, optional
        Learning on/off per trial (default: the scenario's setting for every trial).
    """
    trials = scenario.trials if trials is None else trials
    heights = scenario.with_overrides({"trial": {"trials": trials}}).contact_heights()
    controller = None
    records = []
    for k in range(trials):
        learning = scenario.learning if learning_schedule is None else bool(learning_schedule[k])
        if controller is None:
            controller = make_controller(scenario, store=store, learning=learning)
        else:
            controller.learning = learning
            controller.next_trial()
        records.append(run_trial_in_process(scenario, controller, k, heights[k]))
    return records


def final_profile(store: MemoryStore, key: str = "controller") -> np.ndarray:
    return store.peek(key).feedforward.copy()
