"""The controller core against the paper: gains (22), identity (18), update (14)."""
from __future__ import annotations

import numpy as np
import pytest

from lic_controller.controller import LearningImpedanceController
from lic_controller.law import (compensator_derivative, compensator_gains, control_law,
                                impedance_error, intermediate_error)
from lic_controller.learning import learning_update
from lic_controller.memory import MemoryStore
from lic_controller.parameters import (LearningGains, ParameterError, TargetImpedance, TrialGrid,
                                       paper_gains, paper_target_impedance)


def random_design(rng, n=3):
    target = TargetImpedance(rng.uniform(0.5, 80, n), rng.uniform(1, 300, n), rng.uniform(1, 2000, n))
    gains = LearningGains(rng.uniform(0.1, 200, n), rng.uniform(0.1, 5, n), rng.uniform(0.1, 10, n),
                          rng.uniform(0.01, 1.99, n), lead=int(rng.integers(0, 4)))
    return target, gains


def test_paper_gains_read_per_joint():
    g = paper_gains()
    # (35) in the order (θ2, θ3, z1): K_p = [10, 10, 250], K_v = K_y = [12, 12, 100], L = [12, 12, 150]
    np.testing.assert_allclose(g.proportional, [250, 10, 10])
    np.testing.assert_allclose(g.derivative, [100, 12, 12])
    np.testing.assert_allclose(g.learning_gain, [150, 12, 12])
    np.testing.assert_allclose(g.alpha, [1, 4, 4])
    np.testing.assert_allclose(g.beta, [1.5, 1, 1])


def test_compensator_gains_are_those_of_22():
    t, g = paper_target_impedance(), paper_gains()
    lp, lv, lr = compensator_gains(t, g)
    # L_p = M_m^-1 K_m - a α I, L_v = M_m^-1 C_m - a I - α I, L_r = M_m^-1
    np.testing.assert_allclose(lp, [800 / 50 - 2.5 * 1, 1000 / 40 - (10 / 12) * 4, 1000 / 40 - (10 / 12) * 4])
    np.testing.assert_allclose(lv, [200 / 50 - 2.5 - 1, 200 / 40 - 10 / 12 - 4, 200 / 40 - 10 / 12 - 4])
    np.testing.assert_allclose(lr, [1 / 50, 1 / 40, 1 / 40])


def test_control_law_13_equals_kp_kv_ky_form():
    rng = np.random.default_rng(1)
    t, g = random_design(rng)
    e, ed, y, m = (rng.normal(size=3) for _ in range(4))
    z = intermediate_error(g.a, e, ed, y)
    T = control_law(g.k1, z, m)
    # (13): K_p e + K_v ė + K_y y + m with K_p = a k1, K_v = K_y = k1 (22)
    np.testing.assert_allclose(T, g.proportional * e + g.derivative * ed + g.k1 * y + m, rtol=1e-13)


@pytest.mark.parametrize("seed", range(20))
def test_identity_18_holds_for_random_gains_and_signals(seed):
    rng = np.random.default_rng(seed)
    target, gains = random_design(rng)
    lp, lv, lr = compensator_gains(target, gains)
    e, ed, edd, force, y = (rng.normal(scale=s, size=3) for s in (0.1, 1.0, 10.0, 50.0, 2.0))
    z = intermediate_error(gains.a, e, ed, y)                                  # (15)
    ydot = compensator_derivative(gains.alpha, lp, lv, lr, y, e, ed, force)    # (16)
    zdot = gains.a * ed + edd + ydot                                           # (17)
    w = impedance_error(target, e, ed, edd, force)                             # (9)
    np.testing.assert_allclose(w, target.inertia * (zdot + gains.alpha * z), rtol=1e-11, atol=1e-9)


@pytest.mark.parametrize("lead", [0, 1, 3])
def test_learning_update_is_14_with_the_lead(lead):
    rng = np.random.default_rng(lead)
    N = 50
    m, z = rng.normal(size=(N, 3)), rng.normal(size=(N, 3))
    gain = np.array([150.0, 12.0, 12.0])
    m_next = learning_update(m, z, gain, lead)
    for j in range(N):
        np.testing.assert_array_equal(m_next[j], m[j] + gain * z[min(j + lead, N - 1)])


def test_controller_commits_the_update_only_after_the_last_sample():
    store = MemoryStore()
    grid = TrialGrid(0.01, 20)
    c = LearningImpedanceController(paper_target_impedance(), paper_gains(), grid,
                                    x_reference(grid), key="k", store=store)
    rng = np.random.default_rng(3)
    zs = []
    for j in range(grid.samples):
        _, z, m = c.step(rng.normal(size=3), rng.normal(size=3), rng.normal(size=3))
        zs.append(z.copy())
        np.testing.assert_array_equal(m, np.zeros(3))
        if j < grid.samples - 1:
            assert store.peek("k") is None
    committed = store.peek("k")
    assert committed.trials == 1 and committed.updates == 1
    np.testing.assert_array_equal(committed.feedforward,
                                  learning_update(np.zeros((20, 3)), np.array(zs),
                                                  paper_gains().learning_gain, 1))


def x_reference(grid):
    from lic_controller.reference import ReferenceTrajectory
    return ReferenceTrajectory()


@pytest.mark.parametrize("make, name, allowed", [
    (lambda: LearningGains(100, 2.5, 1, 2.0), "beta", "(0, 2)"),
    (lambda: LearningGains(100, 2.5, 1, 0.0), "beta", "(0, 2)"),
    (lambda: LearningGains(-1, 2.5, 1, 1.0), "k1", "> 0"),
    (lambda: LearningGains(1, 0.0, 1, 1.0), "a", "> 0"),
    (lambda: LearningGains(1, 1.0, -4, 1.0), "alpha", "> 0"),
    (lambda: LearningGains(1, 1.0, 1, 1.0, lead=-1), "lead", "[0, 1000]"),
    (lambda: TargetImpedance([50, 0, 40], 200, 800), "M_m", "> 0"),
    (lambda: TargetImpedance([50, 40, 40], [200, -1, 1], 800), "C_m", "> 0"),
    (lambda: TargetImpedance(50, 200, float("nan")), "K_m", "finite"),
    (lambda: TrialGrid(0.0, 3600), "step_size", "[1e-06, 1]"),
    (lambda: TrialGrid(0.004, 1), "samples", "[2, 10000000]"),
])
def test_invalid_parameters_name_parameter_and_range(make, name, allowed):
    with pytest.raises(ParameterError) as info:
        make()
    assert info.value.name == name
    assert allowed in str(info.value) and repr(name) in str(info.value)


def test_reference_33_matches_the_paper():
    from lic_controller.reference import ReferenceTrajectory
    r = ReferenceTrajectory()
    fs = 244.0
    x0, v0, _ = r.at(0.0)
    np.testing.assert_allclose(x0, [0.0, 2.017, 1.885])
    x1, v1, _ = r.at(1500 / fs)
    np.testing.assert_allclose(x1[0], -0.045, atol=1e-15)
    x2, _, _ = r.at(3000 / fs)
    np.testing.assert_allclose(x2, [0.0, 2.617, 1.385], atol=1e-12)
    # the quintic of (33) at the middle of the z down stroke
    t = 750 / fs
    s = t * fs / 1500
    assert r.at(t)[0][0] == pytest.approx(-0.045 * (6 * s**5 - 15 * s**4 + 10 * s**3), rel=1e-14)
    # velocity is the derivative of position
    eps = 1e-6
    for t in (1.0, 7.0, 11.0):
        numeric = (np.array(r.at(t + eps)[0]) - np.array(r.at(t - eps)[0])) / (2 * eps)
        np.testing.assert_allclose(r.at(t)[1], numeric, rtol=1e-6, atol=1e-9)
