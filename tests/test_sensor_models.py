"""The sensor models (plant/sensor_models): encoders, velocity estimator, force sensor and
the [noise] section, on signals of the real SCARA plant core."""
from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.signal as sig

from scara_plant.parameters import EnvironmentParameters, ScaraParameters
from scara_plant.plant import ScaraPlant
from sensor_models import SensorModel, SensorParameterError, SensorParameters, encoder_resolution, seiko_tt3000

H = 1.0 / 244.0
N = 600


@pytest.fixture(scope="module")
def plant_trial():
    """True X, Ẋ, F of the SCARA pressed into the plane by a torque ramp, shape (N, 3) each."""
    plant = ScaraPlant(ScaraParameters(), EnvironmentParameters(contact_height=-0.01),
                       (0.0, 2.017, 1.885))
    X, V, F = (np.zeros((N, 3)) for _ in range(3))
    for j in range(N):
        X[j], V[j], F[j] = plant.q, plant.qd, plant.force
        t = j * H
        plant.step(H, [39.24 - 30.0 * math.sin(2.0 * t), 0.3 * math.sin(3.0 * t), -0.1 * math.cos(t)])
    assert F[:, 0].max() > 5.0                  # the plane is touched
    return X, V, F


def test_everything_off_measures_the_true_signals_bit_for_bit(plant_trial):
    X, V, F = plant_trial
    model = SensorModel(SensorParameters(), H, seed=3, trial=2, samples=N)
    assert not model.active
    for j in range(N):
        x, v, f = X[j].tolist(), V[j].tolist(), F[j].tolist()
        got = model.measure(j, x, v, f)
        assert got[0] is x and got[1] is v and got[2] is f
    out = model.measure_trial(X, V, F)
    for a, b in zip(out, plant_trial):
        assert np.array_equal(a, b)


def test_noise_section_is_the_draw_the_masters_made(plant_trial):
    # the [noise] section as the masters applied it before the sensor models: one draw
    # standard_normal((3, N, 3)) from default_rng([seed, trial, 7919]); F on the z axis only
    X, V, F = plant_trial
    seed, trial, stds = 5, 4, (1e-5, 2e-3, 0.5)
    model = SensorModel(SensorParameters.from_noise(dict(zip(
        ("position_std", "velocity_std", "force_std"), stds))), H, seed, trial, N)
    draw = np.random.default_rng([seed, trial, 7919]).standard_normal((3, N, 3))
    force_noise = draw[2] * stds[2]
    force_noise[:, 1:] = 0.0
    for j in range(N):
        xm, vm, fm = model.measure(j, X[j].tolist(), V[j].tolist(), F[j].tolist())
        assert xm == [X[j, i] + draw[0, j, i] * stds[0] for i in range(3)]
        assert vm == [V[j, i] + draw[1, j, i] * stds[1] for i in range(3)]
        assert fm == [F[j, i] + force_noise[j, i] for i in range(3)]


def test_draws_are_seeded_per_trial(plant_trial):
    X, V, F = plant_trial
    params = SensorParameters(position_std=1e-4, force_noise_std=1.0)
    a = SensorModel(params, H, seed=1, trial=7, samples=N).measure_trial(X, V, F)
    b = SensorModel(params, H, seed=1, trial=7, samples=N).measure_trial(X, V, F)
    c = SensorModel(params, H, seed=1, trial=8, samples=N).measure_trial(X, V, F)
    d = SensorModel(params, H, seed=2, trial=7, samples=N).measure_trial(X, V, F)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[2], b[2])
    assert not np.allclose(a[0], c[0]) and not np.allclose(a[0], d[0])
    assert not np.allclose(a[2], c[2])


def test_encoders_quantise_to_their_resolution(plant_trial):
    X, V, F = plant_trial
    res = seiko_tt3000()
    np.testing.assert_allclose(res, [1.044e-5, 2 * np.pi / 2400, 2 * np.pi / 3200])
    xm, vm, fm = SensorModel(SensorParameters(position_resolution=res), H, samples=N).measure_trial(X, V, F)
    counts = xm / np.array(res)
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)
    assert np.all(np.abs(xm - X) <= np.array(res) / 2 * (1 + 1e-12))
    assert np.array_equal(vm, V) and np.array_equal(fm, F)      # only the position changes


def test_encoder_resolution_of_a_revolute_axis():
    assert encoder_resolution(600, 4) == pytest.approx(2 * np.pi / 2400)
    assert encoder_resolution(500, 1, gear_ratio=100.0) == pytest.approx(2 * np.pi / 50000)
    for bad in (dict(pulses_per_revolution=0), dict(pulses_per_revolution=600, quadrature=3),
                dict(pulses_per_revolution=600, gear_ratio=-1.0)):
        with pytest.raises(SensorParameterError):
            encoder_resolution(**bad)


@pytest.mark.parametrize("cutoff", [0.0, 5.0, 40.0])
def test_velocity_is_the_low_passed_backward_difference_of_the_encoder(plant_trial, cutoff):
    X, V, F = plant_trial
    res = (1e-5, 1e-3, 1e-3)
    params = SensorParameters(position_resolution=res, differentiate_position=True,
                              velocity_cutoff=cutoff)
    xm, vm, _ = SensorModel(params, H, samples=N).measure_trial(X, V, F)
    diff = np.vstack([V[:1], np.diff(xm, axis=0) / H])           # starts settled on Ẋ(0)
    if cutoff == 0.0:
        np.testing.assert_array_equal(vm, diff)
    else:
        # y[j] = p y[j-1] + (1 - p) u[j] with p = exp(-2π f h): scipy's lfilter
        p = math.exp(-2 * math.pi * cutoff * H)
        ref = sig.lfilter([1 - p], [1, -p], diff[1:], axis=0, zi=p * diff[:1])[0]
        np.testing.assert_allclose(vm[1:], ref, rtol=1e-9, atol=1e-12)
    # the estimate follows the true velocity at low frequency
    err = vm - V
    assert np.sqrt(np.mean(err[:, 0] ** 2)) < 0.2 * np.sqrt(np.mean(V[:, 0] ** 2)) + 0.02


def test_force_sensor_bias_noise_and_low_pass(plant_trial):
    X, V, F = plant_trial
    cutoff, bias, std = 10.0, 1.5, 0.8
    params = SensorParameters(force_bias=bias, force_noise_std=std, force_cutoff=cutoff)
    seed, trial = 9, 3
    _, _, fm = SensorModel(params, H, seed, trial, N).measure_trial(X, V, F)
    noise = np.random.default_rng([seed, trial, 7937]).standard_normal((N, 3))[:, 0] * std
    u = F[:, 0] + bias + noise
    p = math.exp(-2 * math.pi * cutoff * H)
    ref = sig.lfilter([1 - p], [1, -p], u, zi=[p * (F[0, 0] + bias)])[0]
    np.testing.assert_allclose(fm[:, 0], ref, rtol=1e-10, atol=1e-10)
    assert np.array_equal(fm[:, 1:], F[:, 1:])                    # the sensor reads f1 only (34)
    # the low-pass leaves the bias and takes noise variance out: (1-p)/(1+p) of it
    assert np.mean(fm[:, 0] - F[:, 0]) == pytest.approx(bias, abs=0.25)


def test_state_snapshot_continues_the_trial_identically(plant_trial):
    X, V, F = plant_trial
    params = SensorParameters(position_resolution=seiko_tt3000(), differentiate_position=True,
                              velocity_cutoff=20.0, force_bias=0.3, force_noise_std=0.5,
                              force_cutoff=15.0, velocity_std=1e-3)
    model = SensorModel(params, H, 0, 1, N)
    for j in range(200):
        model.measure(j, X[j], V[j], F[j])
    state = model.get_state()
    first = [model.measure(j, X[j], V[j], F[j]) for j in range(200, 260)]
    again = SensorModel(params, H, 0, 1, N)
    again.set_state(state)
    second = [again.measure(j, X[j], V[j], F[j]) for j in range(200, 260)]
    assert first == second


def test_samples_are_measured_once_each_in_order(plant_trial):
    X, V, F = plant_trial
    model = SensorModel(SensorParameters(differentiate_position=True), H, samples=N)
    model.measure(0, X[0], V[0], F[0])
    with pytest.raises(ValueError, match="sample 2 measured, sample 1 expected"):
        model.measure(2, X[2], V[2], F[2])


def test_a_run_longer_than_the_trial_draws_further_blocks():
    model = SensorModel(SensorParameters(position_std=1.0), H, samples=4)
    xs = [model.measure(j, [0.0] * 3, [0.0] * 3, [0.0] * 3)[0] for j in range(8)]
    first = np.random.default_rng([0, 0, 7919]).standard_normal((3, 4, 3))[0]
    np.testing.assert_array_equal(np.array(xs[:4]), first)
    assert not np.allclose(np.array(xs[4:]), first)


@pytest.mark.parametrize("kwargs, name", [
    (dict(position_resolution=-1e-3), "position_resolution"),
    (dict(position_resolution=[1e-3, 1e-3]), "position_resolution"),
    (dict(velocity_cutoff=-1.0), "velocity_cutoff"),
    (dict(force_noise_std=float("inf")), "force_noise_std"),
    (dict(force_measured=[True, "no", False]), "force_measured"),
    (dict(position_std="0.1"), "position_std"),
    (dict(differentiate_position=1), "differentiate_position"),
])
def test_bad_parameters_are_named(kwargs, name):
    with pytest.raises(SensorParameterError) as info:
        SensorParameters(**kwargs)
    assert info.value.name == name


def test_cutoffs_must_be_below_nyquist():
    with pytest.raises(SensorParameterError, match="velocity_cutoff.*below 1/\\(2h\\)"):
        SensorModel(SensorParameters(differentiate_position=True, velocity_cutoff=122.0), H)
    with pytest.raises(SensorParameterError, match="force_cutoff"):
        SensorModel(SensorParameters(force_cutoff=[200.0, 0.0, 0.0]), H)
