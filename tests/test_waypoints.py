"""The N-axis waypoint reference: endpoints, continuity, the paper's (33) as waypoints."""
from __future__ import annotations

import math

import numpy as np
import pytest

from lic_controller.controller import LearningImpedanceController
from lic_controller.memory import MemoryStore
from lic_controller.parameters import LearningGains, ParameterError, TargetImpedance, TrialGrid
from lic_controller.reference import ReferenceTrajectory
from lic_controller.waypoints import AxisWaypoints, WaypointTrajectory

H = 1.0 / 244.0

FIG4 = [  # the UR5 task of examples/ur5-plane.toml
    [[0.0, 0.61], [3000 * H, 0.51]],
    [[0.0, 0.11], [3000 * H, 0.26]],
    [[0.0, 0.25], [1500 * H, 0.205], [3000 * H, 0.25]],
    [[0.0, 0.0], [3000 * H, 0.1]],
    [[0.0, 0.0], [3000 * H, -0.1]],
    [[0.0, 0.0], [3000 * H, 0.2]],
]


def test_the_papers_reference_33_is_a_waypoint_path():
    ref = ReferenceTrajectory()
    wp = WaypointTrajectory.from_reference(ref)
    times = np.arange(3600) * H
    for a, b in zip(ref.sample(times), wp.sample(times)):
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-15)
    assert wp.initial_position() == ref.initial_position()


def test_values_at_the_waypoints_and_holds_before_and_after():
    wp = WaypointTrajectory.from_waypoints([[[1.0, 2.0], [3.0, -1.0], [4.0, 5.0]], [[0.0, 7.0]]])
    x, xd, xdd = wp.sample([0.0, 0.5, 1.0, 3.0, 4.0, 10.0])
    np.testing.assert_array_equal(x[:, 0], [2.0, 2.0, 2.0, -1.0, 5.0, 5.0])
    np.testing.assert_array_equal(x[:, 1], 7.0)                 # one waypoint: constant
    np.testing.assert_array_equal(xd, 0.0)                      # rest at every waypoint
    np.testing.assert_array_equal(xdd, 0.0)
    assert wp.initial_position() == [2.0, 7.0]
    assert wp.end_time() == 4.0
    assert wp.n == 2


def test_the_path_is_twice_continuously_differentiable():
    wp = WaypointTrajectory.from_waypoints(FIG4)
    knots = sorted({t for axis in FIG4 for t, _ in axis})
    eps = 1e-9
    for t in knots:
        left = wp.sample([t - eps])
        right = wp.sample([t + eps])
        for a, b, scale in zip(left, right, (1e-8, 1e-7, 1e-6)):
            np.testing.assert_allclose(a, b, rtol=0, atol=scale)
    # the derivatives are those of the position (central differences inside the segments)
    t = np.linspace(0.3, 14.0, 57)
    d = 1e-5
    x_hi, v_hi, _ = wp.sample(t + d)
    x_lo, v_lo, _ = wp.sample(t - d)
    _, v, a = wp.sample(t)
    np.testing.assert_allclose((x_hi - x_lo) / (2 * d), v, rtol=0, atol=1e-8)
    np.testing.assert_allclose((v_hi - v_lo) / (2 * d), a, rtol=0, atol=1e-7)


def test_a_blend_is_the_quintic_of_33():
    wp = WaypointTrajectory.from_waypoints([[[0.0, 1.0], [2.0, 3.0]]])
    s = 0.3
    x, xd, xdd = wp.at(2.0 * s)
    assert x[0] == pytest.approx(1.0 + 2.0 * (6 * s**5 - 15 * s**4 + 10 * s**3), abs=1e-15)
    assert xd[0] == pytest.approx(2.0 * 30 * s**2 * (1 - s) ** 2 / 2.0, abs=1e-14)
    assert xdd[0] == pytest.approx(2.0 * 60 * s * (1 - s) * (1 - 2 * s) / 4.0, abs=1e-14)


@pytest.mark.parametrize("waypoints, name", [
    ([[[0.0, 1.0], [0.0, 2.0]]], "trajectory.waypoints[1].times[2]"),          # not increasing
    ([[[0.0, 1.0], [2.0, 2.0]], [[1.0, 0.0], [0.5, 1.0]]], "trajectory.waypoints[2].times[2]"),
    ([[[-1.0, 1.0]]], "trajectory.waypoints[1].times[1]"),                     # negative time
    ([[[0.0, math.nan]]], "trajectory.waypoints[1].values[1]"),
    ([[[0.0, "1"]]], "trajectory.waypoints[1].values[1]"),
    ([[[0.0, 1.0, 2.0]]], "trajectory.waypoints[1]"),                         # not pairs
    ([[]], "trajectory.waypoints[1]"),
    ([], "trajectory.waypoints"),
])
def test_bad_waypoints_are_refused_naming_the_entry(waypoints, name):
    with pytest.raises(ParameterError) as err:
        WaypointTrajectory.from_waypoints(waypoints)
    assert err.value.name == name


def test_axis_waypoints_need_as_many_times_as_values():
    with pytest.raises(ParameterError, match="as many times as values"):
        AxisWaypoints((0.0, 1.0), (1.0,))


def test_the_controller_core_runs_six_axes_on_a_waypoint_reference():
    wp = WaypointTrajectory.from_waypoints(FIG4)
    grid = TrialGrid(H, 50)
    ctrl = LearningImpedanceController(
        TargetImpedance([50.0] * 6, [200.0] * 6, [800.0] * 6),
        LearningGains([100.0] * 6, [2.5] * 6, [1.0] * 6, [1.0] * 6), grid, reference=wp,
        store=MemoryStore())
    xd, xd_dot, _ = wp.sample(grid.times())
    for j in range(grid.samples):                   # 1 mm behind the reference on every axis
        T, z, m = ctrl.step(xd[j] - 1e-3, xd_dot[j], np.zeros(6))
        assert T.shape == z.shape == m.shape == (6,)
    assert ctrl.completed
    ctrl.next_trial()
    # (14) with lead 1: m_1[j] = β k1 z_0[j + 1] > 0 on every axis
    assert np.all(ctrl.profile.feedforward[:-1] > 0.0)
    assert ctrl.profile.feedforward.shape == (50, 6)
