"""Per-trial measures: impedance error (36), reference trajectory error, contact force.

The impedance error is reported three ways (``summary.json``, per joint):

* ``rms_impedance_error`` -- (36) of the true plant signals, with the plant's acceleration
  ``Ẍ(t_j)`` under the torque of sample ``j`` (the paper's measure; learning is judged by it);
* ``rms_impedance_error_over_hold`` -- (36) of the true signals with the acceleration over
  each hold, ``(Ẋ(t_{j+1}) - Ẋ(t_j))/h`` (:func:`lic_controller.law.impedance_error_over_hold`):
  what sampled measurements of the true velocity can show, without the held torque's O(h)
  jump of ``Ẍ`` at the samples;
* ``rms_impedance_error_measured`` -- the same from the signals as the sensors measured them
  (what the controller got): the error as the controller sees it. With the sensor models
  off it equals the over-hold one.
"""
from __future__ import annotations

import numpy as np

from lic_controller.law import impedance_error, impedance_error_over_hold, rms

from .scenario import Scenario
from .trial import TrialRecord


def reference_on_grid(scenario: Scenario):
    """``X_d, Ẋ_d, Ẍ_d`` on the scenario's sample grid, each ``(N, n)``."""
    return scenario.trajectory.sample(scenario.grid.times())


def trial_impedance_error(scenario: Scenario, record: TrialRecord, reference=None) -> np.ndarray:
    """``w_k(t_j)`` of (36), shape ``(N, n)`` [N, N m]."""
    xd, xd_dot, xd_ddot = reference if reference is not None else reference_on_grid(scenario)
    return impedance_error(scenario.target, xd - record.X, xd_dot - record.Xdot,
                           xd_ddot - record.Xddot, record.F)


def contact_force(scenario: Scenario, force: np.ndarray) -> np.ndarray:
    """The plane's push per sample [N]: the SCARA's ``f1`` (34), a robot's ``|F_{x,y,z}|``
    (``F = [f n, 0, 0, 0]``, so ``f``); ``force`` of shape ``(N, n)``."""
    axes = scenario.contact_axes
    if len(axes) == 1:
        return force[:, axes[0]]
    return np.sqrt(np.sum(force[:, list(axes)] ** 2, axis=1))


def contact_coordinate(scenario: Scenario, position: np.ndarray) -> np.ndarray:
    """Where the tool is along the plane's normal [m], to compare with ``X_s``: the SCARA's
    ``z1``, a robot's ``n · p``; ``position`` of shape ``(N, n)``."""
    if scenario.plant == "scara":
        return position[:, 0]
    return position[:, :3] @ np.asarray(scenario.environment.normal)
def trial_impedance_error_over_hold(scenario: Scenario, record: TrialRecord, reference=None,
                                    measured: bool = False) -> np.ndarray:
    """``w_s(t_j)`` of (36) with the acceleration over each hold, shape ``(N - 1, n)``, of the
    true signals or (``measured``) of the signals as the sensors measured them."""
    xd, xd_dot, _ = reference if reference is not None else reference_on_grid(scenario)
    x, x_dot, force = ((record.X_meas, record.Xdot_meas, record.F_meas) if measured
                       else (record.X, record.Xdot, record.F))
    return impedance_error_over_hold(scenario.target, xd - x, xd_dot - x_dot, force,
                                     scenario.grid.step_size)


def trial_metrics(scenario: Scenario, record: TrialRecord, reference=None) -> dict:
    """The numbers of one trial that ``summary.json`` keeps (see the module docstring)."""
    reference = reference if reference is not None else reference_on_grid(scenario)
    w = trial_impedance_error(scenario, record, reference)
    held = trial_impedance_error_over_hold(scenario, record, reference)
    sensed = trial_impedance_error_over_hold(scenario, record, reference, measured=True) \
        if record.sensed else held
    e = reference[0] - record.X
    f = contact_force(scenario, record.F)
    return {
        "trial": int(record.trial),
        "rms_impedance_error": rms(w).tolist(),
        "rms_impedance_error_over_hold": rms(held).tolist(),
        "rms_impedance_error_measured": rms(sensed).tolist(),
        "max_abs_impedance_error": np.max(np.abs(w), axis=0).tolist(),
        "rms_trajectory_error": rms(e).tolist(),
        "max_abs_trajectory_error": np.max(np.abs(e), axis=0).tolist(),
        "rms_z": rms(record.z).tolist(),
        "max_contact_force": float(np.max(f)),
        "contact_samples": int(np.count_nonzero(f > 0.0)),
        "contact_height": float(record.contact_height),
        "wall_time_s": float(record.wall_time_s),
    }
