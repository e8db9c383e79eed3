"""The paper's task on the UR5 in-process: linearisation of the plant core, and 30 trials of
the controller core learning (a shortened task: 1200 samples instead of 3600).

Needs the optional ``robots`` extra (pinocchio, example-robot-data); skipped without it.
"""
from __future__ import annotations


import numpy as np
import pytest

from robot_packages import require_robot_packages

require_robot_packages()

from lic_controller.controller import LearningImpedanceController  # noqa: E402
from lic_controller.law import impedance_error, rms  # noqa: E402
from lic_controller.memory import MemoryStore  # noqa: E402
from lic_controller.parameters import LearningGains, TargetImpedance, TrialGrid  # noqa: E402
from lic_controller.waypoints import WaypointTrajectory  # noqa: E402
from robot_plant import PlaneParameters, RobotParameters, RobotPlant  # noqa: E402
from robot_plant.linearize import sampled_model  # noqa: E402

H = 1.0 / 244.0
# examples/ur5-plane.toml's impedance and gains
TARGET = TargetImpedance([50.0, 50.0, 50.0, 40.0, 40.0, 40.0], [200.0] * 6,
                         [800.0, 800.0, 800.0, 1000.0, 1000.0, 1000.0])
GAINS = LearningGains([882.0, 342.0, 390.0, 32.4, 23.4, 7.0], [2.5, 2.5, 2.5] + [10 / 12] * 3,
                      [1.0, 1.0, 1.0, 4.0, 4.0, 4.0], [1.0] * 6)


def short_task(t_down=500, t_end=1000):
    """The Fig. 4 path of examples/ur5-plane.toml, three times faster (samples 0-500-1000)."""
    a, b = t_down * H, t_end * H
    return WaypointTrajectory.from_waypoints([
        [[0.0, 0.61], [b, 0.51]], [[0.0, 0.11], [b, 0.26]],
        [[0.0, 0.25], [a, 0.205], [b, 0.25]],
        [[0.0, 0.0], [b, 0.1]], [[0.0, 0.0], [b, -0.1]], [[0.0, 0.0], [b, 0.2]]])


def run_trials(reference, samples, trials, height=0.230, variation=0.002, stiffness=5000.0):
    """The trials as the in-process run steps them (Gauss-Seidel), RMS of (36) per trial."""
    grid = TrialGrid(H, samples)
    ctrl = LearningImpedanceController(TARGET, GAINS, grid, reference=reference, store=MemoryStore())
    xd, xd_dot, xd_ddot = reference.sample(grid.times())
    heights = height + np.random.default_rng(0).uniform(-1, 1, trials) * variation
    out, zs = [], []
    for k in range(trials):
        if k:
            ctrl.next_trial()
        plant = RobotPlant(RobotParameters(), PlaneParameters(height=heights[k], stiffness=stiffness),
                           reference.initial_position())
        X, Xd, Xdd, F = (np.zeros((samples, 6)) for _ in range(4))
        for j in range(samples):
            X[j], Xd[j], F[j] = plant.X, plant.Xdot, plant.force
            T, _, _ = ctrl.step(plant.X, plant.Xdot, plant.force)
            plant.set_torque(T)
            Xdd[j] = plant.acceleration
            plant.step(H)
        out.append(rms(impedance_error(TARGET, xd - X, xd_dot - Xd, xd_ddot - Xdd, F)))
        zs.append(ctrl.z_record.copy())
    return np.array(out), zs


def test_the_sampled_linear_model_is_the_plant_core_over_one_sample():
    """``s[j+1] - s_nom[j+1] = A_j δs_j + B_j δT_j`` for small deviations, in and out of contact."""
    reference = short_task()
    for stiffness, j in ((0.0, 300), (5000.0, 500)):       # sample 500: the bottom, in the plane
        plane = PlaneParameters(height=0.230, stiffness=stiffness)
        plant = RobotPlant(RobotParameters(), plane, reference.initial_position())
        lin = sampled_model(plant, reference, np.array([j * H]), H)
        A, B = lin["A"][0], lin["B"][0]
        q, qd, T = lin["q"][0], lin["qd"][0], lin["torque"][0]
        x1, v1, _ = reference.sample([(j + 1) * H])

        def step_from(dq, dv, dT):
            plant.set_state({"q": (q + dq).tolist(), "qd": (qd + dv).tolist(), "T": [0.0] * 6,
                             "tau": [0.0] * 6})
            plant.step(H, T + dT)
            return np.concatenate([plant.X, plant.Xdot])

        nominal = step_from(0.0, 0.0, 0.0)
        rng = np.random.default_rng(1)
        dq, dv, dT = rng.normal(0, 1e-5, 6), rng.normal(0, 1e-4, 6), rng.normal(0, 1e-2, 6)
        jac = plant.task.jacobian(q, check=False)
        plant.set_state({"q": (q + dq).tolist(), "qd": (qd + dv).tolist(), "T": [0.0] * 6,
                         "tau": [0.0] * 6})
        ds = np.concatenate([np.array(plant.X), np.array(plant.Xdot)]) - \
            np.concatenate([plant.task.position(q), jac @ qd])
        predicted = A @ ds + B @ dT
        actual = step_from(dq, dv, dT) - nominal
        assert np.linalg.norm(predicted - actual) < 5e-4 * np.linalg.norm(actual)
        # the reference's own torque keeps the nominal step on the reference to O(h²)
        assert np.max(np.abs(nominal[:6] - x1[0])) < 1e-6


def test_thirty_trials_bring_every_axis_below_ten_percent_of_trial_zero():
    """The issue's acceptance, on the shortened task (contact in the middle, plane height
    changing per trial): every axis's RMS impedance error (36) <= 10 % of trial 0's."""
    w, _ = run_trials(short_task(), 1200, 30)
    ratio = w[-1] / w[0]
    assert np.all(ratio <= 0.10), ratio
    assert np.all(w[1:] < w[0])                  # and never above trial 0 on the way


def test_a_stopped_robot_run_resumes_to_the_uninterrupted_result(tmp_path):
    """``lic run --resume`` of a UR5 run (six axes per trial in its summary), in-process: a run
    stopped after trial 1 goes on to the same learned profile as the uninterrupted run."""
    from lic.experiment import StopRun, resume_run, run_scenario
    from lic.results import read_summary
    from lic.scenario import default_scenario

    s = default_scenario().with_overrides({"plant": {"kind": "robot"},
                                           "trial": {"samples": 300, "trials": 3}})
    whole = run_scenario(s, engine="in-process", out_dir=tmp_path / "whole",
                         memory_file=str(tmp_path / "whole.json"), plots=False)
    def stop_after_trial_1(record, metrics):
        if metrics["trial"] == 1:
            raise StopRun("stopped for the test")
    cut = run_scenario(s, engine="in-process", out_dir=tmp_path / "cut",
                       memory_file=str(tmp_path / "cut.json"), plots=False,
                       on_trial=stop_after_trial_1)
    assert cut.failure is not None and read_summary(tmp_path / "cut")["status"] == "aborted"
    resumed = resume_run(tmp_path / "cut", plots=False)
    assert resumed.failure is None and len(read_summary(tmp_path / "cut")["trials"]) == 3
    np.testing.assert_array_equal(resumed.final_profile, whole.final_profile)
