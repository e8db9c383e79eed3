"""The Q-filter core (numpy only) against scipy's Butterworth design and sosfiltfilt, and
the learning update m_{k+1} = Q(m_k + βk1 z_k[lead]) (the controller: test_learning_options)."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.signal as sig

from lic_controller.learning import learning_update
from lic_controller.parameters import (LearningGains, ParameterError, check_configuration,
                                       paper_grid, paper_target_impedance)
from lic_controller.qfilter import (QFilter, butterworth_sos, default_padlen, forward_backward,
                                    sos_steady_state, zero_phase_response)

H = 1.0 / 244.0
ORDERS = (1, 2, 3, 4)
CUTOFFS = (1.0, 2.0, 5.0, 10.0, 30.0, 60.0, 121.0)


def random_walk(n, seed=0):
    rng = np.random.default_rng(seed)
    return np.cumsum(rng.normal(size=n)) + 5.0 * rng.normal(size=n) + 40.0


@pytest.mark.parametrize("order", ORDERS)
@pytest.mark.parametrize("cutoff", CUTOFFS)
def test_design_has_scipys_frequency_response(order, cutoff):
    ours = butterworth_sos(order, cutoff, H)
    ref = sig.butter(order, cutoff, fs=1.0 / H, output="sos")
    assert ours.shape == ref.shape
    omega = np.linspace(0.0, np.pi / H, 400)
    _, h_ref = sig.sosfreqz(ref, omega * H)
    np.testing.assert_allclose(zero_phase_response(ours, omega, H), np.abs(h_ref) ** 2,
                               rtol=0, atol=1e-12)
    # the -3 dB point of one pass at the cut-off, unit gain at DC
    q = zero_phase_response(ours, np.array([0.0, 2 * np.pi * cutoff]), H)
    np.testing.assert_allclose(q, [1.0, 0.5], atol=1e-12)


@pytest.mark.parametrize("order", ORDERS)
@pytest.mark.parametrize("cutoff", CUTOFFS)
def test_forward_backward_equals_sosfiltfilt(order, cutoff):
    x = random_walk(3600, order)
    ours = forward_backward(butterworth_sos(order, cutoff, H), x)
    ref = sig.sosfiltfilt(sig.butter(order, cutoff, fs=1.0 / H, output="sos"), x)
    assert np.max(np.abs(ours - ref)) <= 1e-12 * np.max(np.abs(x))


@pytest.mark.parametrize("order", ORDERS)
def test_short_signals_use_the_longest_extension_scipy_accepts(order):
    sos = butterworth_sos(order, 8.0, H)
    ref_sos = sig.butter(order, 8.0, fs=1.0 / H, output="sos")
    assert default_padlen(sos) == 3 * (2 * len(ref_sos) + 1 - min(
        (ref_sos[:, 2] == 0).sum(), (ref_sos[:, 5] == 0).sum()))
    for n in range(2, default_padlen(sos) + 3):
        x = random_walk(n, n)
        ref = sig.sosfiltfilt(ref_sos, x, padlen=min(default_padlen(sos), n - 1))
        np.testing.assert_allclose(forward_backward(sos, x), ref, rtol=0, atol=1e-12 * np.max(np.abs(x)))
    assert forward_backward(sos, [3.5]).tolist() == [3.5]      # nothing to filter


def test_steady_state_is_scipys_sosfilt_zi():
    for order in ORDERS:
        sos = butterworth_sos(order, 3.0, H)
        ref = sig.sosfilt_zi(sos)
        np.testing.assert_allclose(sos_steady_state(sos), ref, rtol=1e-10, atol=1e-13)


def test_constants_pass_unchanged():
    # unit gain at DC and each pass started in the steady state of its first sample
    q = QFilter([2.0, 5.0, 20.0], 2, H)
    m = np.ones((500, 3)) * np.array([3.0, -250.0, 1e-3])
    np.testing.assert_allclose(q.apply(m), m, rtol=1e-12)


def test_unfiltered_joints_are_returned_bit_for_bit():
    m = random_walk(300)[:, None] * np.array([1.0, -2.0, 0.5])
    q = QFilter([0.0, 5.0, 0.0], 3, H)
    out = q.apply(m)
    assert np.array_equal(out[:, 0], m[:, 0]) and np.array_equal(out[:, 2], m[:, 2])
    assert not np.allclose(out[:, 1], m[:, 1])


def test_q_filter_removes_noise_above_the_cutoff():
    rng = np.random.default_rng(3)
    noise = rng.normal(size=(20000, 1))
    out = QFilter([10.0], 2, H).apply(noise)
    # white noise through |H|² of a 4th-order-equivalent low pass at 10 Hz out of 122 Hz:
    # the variance is ∫ Q² over the band, about (10 / 122) of it
    omega = np.linspace(0.0, np.pi / H, 20001)
    expected = np.mean(zero_phase_response(butterworth_sos(2, 10.0, H), omega, H) ** 2)
    assert np.var(out) == pytest.approx(expected, rel=0.05)


@pytest.mark.parametrize("cutoff, order, allowed", [
    ([122.0, 0.0, 0.0], 2, "below the Nyquist"),
    ([-1.0, 0.0, 0.0], 2, "cut-off"),
    ([float("nan"), 0.0, 0.0], 2, "finite"),
    ([5.0, 5.0, 5.0], 0, "[1, 8]"),
    ([5.0, 5.0, 5.0], 9, "[1, 8]"),
    ([5.0, 5.0, 5.0], 2.5, "[1, 8]"),
])
def test_bad_q_parameters_are_refused_with_name_and_range(cutoff, order, allowed):
    with pytest.raises(ParameterError) as info:
        gains = LearningGains([100.0, 12, 12], [2.5, 0.8, 0.8], [1.0, 4, 4], [1.5, 1, 1], 1,
                              q_cutoff=cutoff, q_order=order)
        check_configuration(paper_target_impedance(), gains, paper_grid())
    assert info.value.name in ("q_cutoff", "q_order")
    assert allowed in info.value.allowed


def test_qfilter_refuses_a_cutoff_at_nyquist_itself():
    with pytest.raises(ParameterError, match="q_cutoff"):
        QFilter([0.5 / H], 2, H)


def test_learning_update_with_q_is_q_of_the_paper_update():
    rng = np.random.default_rng(5)
    m, z = rng.normal(size=(400, 3)), rng.normal(size=(400, 3))
    gain = np.array([150.0, 12.0, 12.0])
    q = QFilter([4.0, 6.0, 8.0], 2, H)
    plain = learning_update(m, z, gain, 1)
    np.testing.assert_array_equal(learning_update(m, z, gain, 1, q), q.apply(plain))
    for j, col in enumerate(q.apply(plain).T):
        ref = sig.sosfiltfilt(sig.butter(2, q.cutoff[j], fs=1 / H, output="sos"), plain[:, j])
        np.testing.assert_allclose(col, ref, atol=1e-12 * np.max(np.abs(plain)))
