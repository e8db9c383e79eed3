"""Options of the learning update in the controller core: the Q-filter over the trial
(q_cutoff, q_order) -- off it is the paper's (14) bit for bit -- and what a learned profile
records of the law it was learned with."""
from __future__ import annotations

import json

import numpy as np
import pytest

from lic_controller.controller import LearningImpedanceController
from lic_controller.learning import learning_update
from lic_controller.memory import MemoryStore, read_profile_file
from lic_controller.parameters import (LearningGains, SafetyLimits, TrialGrid, paper_gains,
                                       paper_target_impedance)
from lic_controller.qfilter import QFilter
from lic_controller.reference import ReferenceTrajectory
from scara_plant.parameters import EnvironmentParameters, ScaraParameters
from scara_plant.plant import ScaraPlant

H = 1.0 / 244.0
GRID = TrialGrid(H, 300)
REFERENCE = ReferenceTrajectory(z_down_time=0.4, z_up_time=0.8, theta_move_time=1.0)


def with_q(cutoff, order=2, base=None):
    g = base or paper_gains()
    return LearningGains(g.k1, g.a, g.alpha, g.beta, g.lead, q_cutoff=cutoff, q_order=order)


def run_trials(gains, trials, key="q", store=None, memory_file="", limits=None, noise=1e-4):
    """Trials of the controller core on the real SCARA plant core, with seeded sensor noise."""
    store = store or MemoryStore()
    c = LearningImpedanceController(paper_target_impedance(), gains, GRID, REFERENCE, key=key,
                                    store=store, memory_file=memory_file, limits=limits)
    rng = np.random.default_rng(11)
    rms = []
    for k in range(trials):
        if k:
            c.next_trial()
        plant = ScaraPlant(ScaraParameters(), EnvironmentParameters(contact_height=-0.01),
                           REFERENCE.initial_position())
        zs = np.zeros((GRID.samples, 3))
        for j in range(GRID.samples):
            x, v, f = plant.q, plant.qd, plant.force
            T, z, _ = c.step(np.array(x) + noise * rng.normal(size=3),
                             np.array(v) + 10 * noise * rng.normal(size=3), f)
            zs[j] = z
            plant.step(H, T)
        rms.append(np.sqrt(np.mean(zs ** 2, axis=0)))
    return store.peek(key), c, np.array(rms)


def test_q_off_learns_exactly_the_paper_update():
    base = paper_gains()
    p_base, _, _ = run_trials(base, 3)
    p_off, c, _ = run_trials(with_q(0.0, order=4), 3)
    assert c.q_filter is None
    assert np.array_equal(p_base.feedforward, p_off.feedforward)
    assert p_off.gains == p_base.gains == {"k1": [100.0, 12.0, 12.0], "a": base.a.tolist(),
                                           "alpha": [1.0, 4.0, 4.0], "beta": [1.5, 1.0, 1.0],
                                           "lead": 1}


def test_the_committed_profile_is_q_of_the_paper_update(tmp_path):
    gains = with_q([3.0, 5.0, 5.0], 2)
    path = str(tmp_path / "memory.json")
    profile, c, _ = run_trials(gains, 1, memory_file=path)
    expected = learning_update(np.zeros((GRID.samples, 3)), c.z_record, gains.learning_gain, 1,
                               QFilter([3.0, 5.0, 5.0], 2, H))
    np.testing.assert_array_equal(profile.feedforward, expected)
    # the memory file records the Q it was learned with
    on_disk = read_profile_file(path)
    assert on_disk.gains["q_cutoff"] == [3.0, 5.0, 5.0] and on_disk.gains["q_order"] == 2
    assert json.load(open(path))["gains"]["lead"] == 1
    np.testing.assert_array_equal(on_disk.feedforward, profile.feedforward)
    c.store.release("q")


def test_a_joint_without_q_learns_the_paper_update():
    p_base, _, _ = run_trials(paper_gains(), 2)
    p_q, _, _ = run_trials(with_q([4.0, 0.0, 0.0]), 2)
    # θ is not filtered; it differs only by the plant's integration error (DOP853 with a local
    # error tolerance of 1e-11 per sub-step), whose sub-steps split where z1 crosses the plane
    # and are refined where the error estimate asks (so they change with z1's profile)
    np.testing.assert_allclose(p_q.feedforward[:, 1:], p_base.feedforward[:, 1:], rtol=0, atol=1e-10)
    assert not np.allclose(p_q.feedforward[:, 0], p_base.feedforward[:, 0])


def test_q_takes_the_measurement_noise_out_of_the_learned_profile():
    # the same seeded noise: the Q-filtered profile is smoother (less energy above the cut-off)
    p_off, _, _ = run_trials(paper_gains(), 4, noise=1e-3)
    p_q, _, _ = run_trials(with_q(5.0), 4, noise=1e-3)
    rough = lambda m: np.sqrt(np.mean(np.diff(m, axis=0) ** 2, axis=0))  # noqa: E731
    assert np.all(rough(p_q.feedforward) < 0.3 * rough(p_off.feedforward))


def test_torque_limit_clips_after_the_q_filter():
    limits = SafetyLimits([45.0, 0.5, 0.5], [0.0, 0.0, 0.0])
    profile, c, _ = run_trials(with_q(5.0), 2, limits=limits)
    assert np.all(np.abs(profile.feedforward) <= np.array([45.0, 0.5, 0.5]) + 1e-12)


def test_a_profile_learned_with_another_q_is_refused_unless_accepted():
    from lic_controller.memory import MemoryFileError
    store = MemoryStore()
    run_trials(with_q(5.0), 1, key="k", store=store)
    before = store.peek("k").feedforward.copy()
    with pytest.raises(MemoryFileError, match=r"q_cutoff: the profile records \[5.0, 5.0, 5.0\], "
                                              r"this controller \[8.0, 8.0, 8.0\]"):
        LearningImpedanceController(paper_target_impedance(), with_q(8.0), GRID, REFERENCE,
                                    key="k", store=store)
    # the paper's law (no Q) against a profile learned with Q: named too
    with pytest.raises(MemoryFileError, match=r"q_cutoff: the profile records \[5.0, 5.0, 5.0\], this "
                                              r"controller none \(no Q-filter\)"):
        LearningImpedanceController(paper_target_impedance(), paper_gains(), GRID, REFERENCE,
                                    key="k", store=store)
    c = LearningImpedanceController(paper_target_impedance(), with_q(8.0), GRID, REFERENCE,
                                    key="k", store=store, accept_other_gains=True)
    assert len(c.warnings) == 1 and "q_cutoff: the profile records [5.0, 5.0, 5.0]" in c.warnings[0]
    np.testing.assert_array_equal(c.profile.feedforward, before)   # it goes on from it
    same = LearningImpedanceController(paper_target_impedance(), with_q(5.0), GRID, REFERENCE,
                                       key="k", store=store)
    assert same.warnings == []


def test_a_profile_learned_with_other_gains_names_each_difference():
    from lic_controller.memory import MemoryFileError
    store = MemoryStore()
    run_trials(paper_gains(), 1, key="g", store=store)
    g = paper_gains()
    other = LearningGains([120.0, 12.0, 12.0], g.a, g.alpha, [1.5, 0.5, 1.0], lead=2)
    with pytest.raises(MemoryFileError) as info:
        LearningImpedanceController(paper_target_impedance(), other, GRID, REFERENCE, key="g",
                                    store=store)
    text = str(info.value)
    assert "k1: the profile records [100.0, 12.0, 12.0], this controller [120.0, 12.0, 12.0]" in text
    assert "beta: the profile records [1.5, 1.0, 1.0], this controller [1.5, 0.5, 1.0]" in text
    assert "lead: the profile records 1, this controller 2" in text and "alpha" not in text
    assert "accept_other_gains" in text and "--force" in text


def test_controller_state_round_trip_keeps_learning_with_q():
    store = MemoryStore()
    gains = with_q(5.0)
    c = LearningImpedanceController(paper_target_impedance(), gains, GRID, REFERENCE, key="s",
                                    store=store)
    x0 = np.array(REFERENCE.initial_position())
    for j in range(120):
        c.step(x0, np.zeros(3), np.zeros(3))
    state = json.loads(json.dumps(c.get_state()))
    for j in range(120, GRID.samples):
        c.step(x0, np.zeros(3), np.zeros(3))
    first = store.peek("s").feedforward.copy()
    other = MemoryStore()
    d = LearningImpedanceController(paper_target_impedance(), gains, GRID, REFERENCE, key="s",
                                    store=other)
    d.set_state(state)
    for j in range(120, GRID.samples):
        d.step(x0, np.zeros(3), np.zeros(3))
    np.testing.assert_array_equal(other.peek("s").feedforward, first)


@pytest.mark.parametrize("cutoff", [[200.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
def test_the_controller_refuses_a_cutoff_outside_the_band(cutoff):
    from lic_controller.parameters import ParameterError
    with pytest.raises(ParameterError, match="q_cutoff"):
        LearningImpedanceController(paper_target_impedance(), with_q(cutoff), GRID, REFERENCE,
                                    store=MemoryStore())


def test_impedance_error_over_the_hold_uses_the_velocity_difference():
    from lic_controller.law import impedance_error, impedance_error_over_hold
    t = paper_target_impedance()
    rng = np.random.default_rng(2)
    e, ed, f = rng.normal(size=(50, 3)), rng.normal(size=(50, 3)), rng.normal(size=(50, 3))
    got = impedance_error_over_hold(t, e, ed, f, H)
    np.testing.assert_array_equal(got, impedance_error(t, e[:-1], ed[:-1], np.diff(ed, axis=0) / H, f[:-1]))
    # for a motion with constant acceleration it is (36) exactly
    time = np.arange(50) * H
    acc = np.array([0.3, -1.0, 2.0])
    e = 0.5 * acc * time[:, None] ** 2
    ed = acc * time[:, None]
    np.testing.assert_allclose(impedance_error_over_hold(t, e, ed, np.zeros_like(e), H),
                               impedance_error(t, e[:-1], ed[:-1], np.broadcast_to(acc, (49, 3)),
                                               np.zeros((49, 3))), rtol=1e-9, atol=1e-9)
