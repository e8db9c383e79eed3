"""The analysis with the Q-filter and the sensors, and the certified verdict.

The predicted floor and the converged error of the repeating part against the
co-simulation (in-process, which equals the FMU path bit for bit,
tests/test_master_paths.py), the linear model's sensitivity to the plane's height
against finite differences of the cores, the learning map with the sensor chain (Q off
does not contract with the paper-hardware sensors, which is why those runs diverge), the
certified upper bound of ||G|| against a dense SVD, and the issue's stiffness cases.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from lic.analysis import (GROUPS, LiftedLearning, Mode, analyze, closed_loop,
                          contact_variation_response, converged_repeating_error,
                          coupled_linearization, joint_linearization, learning_with_q,
                          markov_parameters, mode_at, predicted_floor, sampled_loop,
                          toeplitz_norm_bound)
from lic.analysis.repeating import _ForwardBackward
from lic_controller.qfilter import QFilter
from lic.cli import main
from lic.experiment import run_scenario
from lic.metrics import trial_impedance_error
from lic.reference_run import make_controller, run_trial_in_process
from lic.scenario import default_scenario, load_scenario

NOISE = {"position_std": 1e-5, "velocity_std": 2e-3, "force_std": 0.5}


@pytest.mark.parametrize("q_cutoff", [0.0, 5.0], ids=["q-off", "q-5Hz"])
def test_predicted_floor_matches_the_cosimulation_within_25_percent(q_cutoff):
    # the issue's [noise] section: learning with (14) sums the noise into m_k (the level
    # rises far above trial 0's on θ), with a Q-filter it does not; the stationary level
    # is reached within ten trials
    scenario = default_scenario().with_overrides({"noise": NOISE,
                                                  "controller": {"q_cutoff": q_cutoff}})
    predicted = np.array(predicted_floor(scenario)["learning"])
    w = np.array([m["rms_impedance_error"] for m in
                  run_scenario(scenario, trials=30, engine="in-process").metrics])
    measured = w[10:].mean(axis=0)
    np.testing.assert_allclose(measured, predicted, rtol=0.25)
    if q_cutoff == 0.0:
        assert np.all(measured[1:] > 1.5 * w[0, 1:])          # the degradation of (14)
    else:
        assert np.all(measured[1:] < 1.05 * w[0, 1:])


def test_without_q_the_converged_error_is_zero_to_the_iterations_tolerance():
    """Exact sensors, Q off (the default scenario, where learning converges). Iterated, the
    update stops when it would change m by less than tol (1 + max|m|), so |βk1 z| is below
    that on every sample the feedforward reaches (z[0] is the initial state's, 0). Where
    learning contracts lic analyze takes the fixed point of (14) instead: z = 0, with the
    feedforward the iteration reaches (its remaining updates are a few times its last)."""
    s = default_scenario()
    tol = 1e-10
    iterated = converged_repeating_error(s, tol=tol)
    assert all(iterated["settled"].values())
    for name, idx in GROUPS.items():
        peak = max(iterated["max_abs_feedforward"][i] for i in idx)
        for i in idx:
            assert iterated["rms_z"][i] <= tol * (1.0 + peak) / s.gains.learning_gain[i]
    exact = converged_repeating_error(s, contracts={name: True for name in GROUPS})
    assert all(exact["settled"].values()) and exact["rms_z"] == [0.0, 0.0, 0.0]
    assert all(0.0 < r < 1.0 for r in exact["spectral_radius"].values())
    np.testing.assert_allclose(exact["max_abs_feedforward"], iterated["max_abs_feedforward"],
                               rtol=100 * tol)


def test_the_converged_error_with_q_matches_the_cosimulation_within_25_percent():
    """The paper-hardware Q-filter (0.5 Hz, order 1) with exact sensors and no noise, the
    same plane every trial: the RMS impedance error the co-simulation settles at is what the
    lifted update leaves of the repeating part. z's Coulomb friction is off: at the contact's
    onset its tanh is not linear (the velocity changes by about v_c) and the prediction is
    1.29x the co-simulation's on z1 with it (docs/analysis.md)."""
    hw = load_scenario("examples/paper-hardware.toml")
    s = default_scenario().with_overrides({
        "controller": {"q_cutoff": hw.gains.q_cutoff.tolist(), "q_order": int(hw.gains.q_order)},
        "environment": {"contact_height_variation": 0.0},
        "robot": {"coulomb_friction": [0.0, *default_scenario().robot.coulomb_friction[1:]]}})
    predicted = np.array(converged_repeating_error(s)["rms_impedance_error"])
    w = np.array([m["rms_impedance_error"] for m in
                  run_scenario(s, trials=30, engine="in-process").metrics])
    np.testing.assert_allclose(w[-1], w[-6], rtol=1e-3)          # settled
    np.testing.assert_allclose(w[-1], predicted, rtol=0.25)
    assert np.all(w[-1] > 0.01 * w[0])                            # Q leaves a part of it


def test_the_analysis_q_filter_is_the_cores():
    """The forward-backward pass in scipy's sosfilt gives the core's QFilter.apply, at the
    core's edges (odd extension, the steady state of the first sample) and on short trials."""
    rng = np.random.default_rng(1)
    for order in (1, 2, 3):
        q = QFilter([0.5, 0.0, 7.0], order, 1.0 / 244.0)
        for n in (1, 2, 3, 7, 40, 3600):
            m = rng.standard_normal((n, 3)).cumsum(axis=0)
            np.testing.assert_allclose(_ForwardBackward(q).apply(m), q.apply(m),
                                       rtol=1e-12, atol=1e-12 * np.max(np.abs(m)))


def test_the_plane_height_sensitivity_of_the_linear_model_is_the_cores():
    """dz/dX_s, dw/dX_s of z1 over a trial: the contact-mode loop driven over the contact
    (analysis) against central differences of two trials of the cores on a learned profile."""
    s = default_scenario().with_overrides({"environment": {"contact_height_variation": 0.0}})
    c = make_controller(s)
    for k in range(20):
        if k:
            c.next_trial()
        run_trial_in_process(s, c, k, -0.02)
    c.learning = False
    sims = {}
    for dx in (-1e-3, 1e-3):
        c.next_trial()
        rec = run_trial_in_process(s, c, 99, -0.02 + dx)
        sims[dx] = (rec.z[:, 0].copy(), trial_impedance_error(s, rec)[:, 0])
    dz_sim = (sims[1e-3][0] - sims[-1e-3][0]) / 2e-3
    dw_sim = (sims[1e-3][1] - sims[-1e-3][1]) / 2e-3
    # the analysis spreads the contact's start and end over the heights X_s ± variation
    dz, dw = contact_variation_response(default_scenario())
    rms = lambda v: float(np.sqrt(np.mean(np.square(v))))  # noqa: E731
    assert rms(dz) == pytest.approx(rms(dz_sim), rel=0.05)
    assert rms(dw) == pytest.approx(rms(dw_sim), rel=0.1)
    mid = slice(1000, 2000)                                    # pressed on the plane
    np.testing.assert_allclose(dw[mid, 0], dw_sim[mid], rtol=0.02)


def test_with_the_paper_hardware_sensors_learning_needs_the_q_filter():
    hw = load_scenario("examples/paper-hardware.toml")
    with_q = learning_with_q(hw)
    without = learning_with_q(hw.with_overrides({"controller": {"q_cutoff": 0.0}}))
    for group in ("z1", "theta2+theta3"):
        assert with_q["monotonic_bound_q"][group]["contracts"]
        assert not without["monotonic_bound_q"][group]["contracts"]
        assert without["monotonic_bound_q"][group]["bound"] > 1.1
    assert np.all(np.isinf(without["predicted_floor"]["learning"]))
    assert np.all(np.isfinite(with_q["predicted_floor"]["learning"]))
    # the lifted update along the trial diverges too: no converged error
    assert not any(without["converged_error"]["settled"].values())
    assert np.all(np.isinf(without["converged_error"]["rms_impedance_error"]))
    assert np.all(np.isfinite(with_q["converged_error"]["rms_impedance_error"]))
    # with exact sensors the paper's update needs no Q: the suggestion says so
    assert learning_with_q(default_scenario())["suggested_q_cutoff_hz"] == [0.0, 0.0, 0.0]


@pytest.mark.parametrize("master", ["gauss-seidel", "jacobi"])
def test_the_loop_with_the_sensors_off_is_python_controls_loop(master):
    """Sensors off, the numpy loop with the sensor chain has the Markov blocks of the
    python-control interconnection of the same linearisation (z1 in contact, θ2+θ3)."""
    from lic.analysis import coupled_closed_loop, markov_blocks
    s = default_scenario().with_overrides({"master": {"algorithm": master},
                                           "controller": {"lead": 2}})
    for joints, mode in (((0,), Mode("contact", 5000.0)), ((1, 2), Mode("free", 0.0))):
        lin = coupled_linearization(s, mode, joints, 6.0, "ignore")
        pc = markov_blocks(coupled_closed_loop(s, lin)["learning"], 300)
        loop = sampled_loop(s, lin)
        np.testing.assert_allclose(loop.markov(300, "z", "m"), pc, rtol=1e-9, atol=1e-13)
        assert loop.delay == (2 if master == "jacobi" else 1)


def test_mode_at_follows_the_reference_into_contact():
    s = default_scenario()
    assert mode_at(s, 0.5).name == "free" and mode_at(s, 7.0).name == "contact"


@pytest.mark.parametrize("stiffness", [None, 2000.0, 34000.0])
def test_the_certified_bound_is_never_below_the_exact_norm(stiffness):
    s = default_scenario().with_overrides({"trial": {"samples": 400}})
    mode = Mode("free", 0.0) if stiffness is None else Mode("contact", stiffness)
    lin = joint_linearization(s, mode, 0, at_time=0.8)
    loops = closed_loop(s, lin, 0)
    markov = markov_parameters(loops["learning"], 400)
    lifted = LiftedLearning(markov, float(s.gains.learning_gain[0]), 1, loops["delay"])
    exact = float(np.linalg.norm(lifted.matrix(), 2))
    power = float(lifted.power_norms(1)[0])
    bound = toeplitz_norm_bound(markov, float(s.gains.learning_gain[0]), 1, loops["delay"])
    assert power <= exact + 1e-12 <= bound["bound"] + 1e-12
    # tight where it matters: within a tenth of the distance to 1 (the default tolerance)
    assert bound["bound"] - exact < 0.1 * abs(1.0 - exact) + 1e-3
    # a lead past the delay adds the clamp of the last samples: still an upper bound
    lead2 = LiftedLearning(markov, float(s.gains.learning_gain[0]), 2, loops["delay"])
    b2 = toeplitz_norm_bound(markov, float(s.gains.learning_gain[0]), 2, loops["delay"])
    assert float(np.linalg.norm(lead2.matrix(), 2)) <= b2["bound"] + 1e-12


def test_the_issues_stiff_planes_are_not_called_monotonic():
    """At K_s = 3.4e4-3.5e4 N/m power iteration gives ||G|| < 1 (0.998-0.9995) while the
    norm is above 1: the verdict comes from the upper bound, and says how it was bounded."""
    report = analyze(default_scenario(), stiffnesses=[3.4e4, 3.5e4], with_q=False)
    for mode in ("contact@34000", "contact@35000"):
        e = report["joints"]["z1"][mode]
        assert e["lifted_norm"] < 1.0 < e["lifted_norm_bound"]
        assert e["verdict"] == "converges after a transient"
        assert e["transient_growth"] > 1.0
        assert "upper bound" in e["lifted_norm_method"]
    for joint in ("z1", "theta2", "theta3"):
        e = report["joints"][joint]["free"]
        assert e["verdict"] == "monotonic" and e["lifted_norm_bound"] < 1.0
    assert report["coupled"]["free"]["lifted_norm_bound"] < 1.0


def test_lic_analyze_reports_the_q_filter_the_floor_the_converged_error_and_a_cutoff(capsys):
    assert main(["analyze", "--config", "examples/paper-hardware.toml", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)["learning_with_q"]
    conv = doc["converged_error"]
    api = converged_repeating_error(load_scenario("examples/paper-hardware.toml"))
    for key in ("rms_z", "rms_impedance_error", "rms_feedforward_change", "max_abs_feedforward"):
        assert conv[key] == pytest.approx(api[key], rel=1e-12)
    assert set(conv["trials"]) == set(conv["settled"]) == {"z1", "theta2+theta3"}
    assert all(conv["settled"].values()) and all(np.isfinite(conv["rms_impedance_error"]))
    assert doc["q_cutoff_hz"] == [0.5, 0.5, 0.5]
    assert set(doc["monotonic_bound_q"]) == {"z1", "theta2+theta3"}
    assert all(b["bound"] < 1.0 for b in doc["monotonic_bound_q"].values())
    assert len(doc["predicted_floor"]["learning"]) == 3
    assert len(doc["suggested_q_cutoff_hz"]) == 3 and doc["suggestion"]
    assert main(["analyze", "--config", "examples/paper-hardware.toml"]) == 0
    table = capsys.readouterr().out
    assert "predicted_floor" in table and "suggested q_cutoff" in table and "||G||≤" in table
    line = next(r for r in table.splitlines() if "converged_error" in r)
    assert "z1/θ2/θ3" in line and "/".join(f"{v:.4g}" for v in conv["rms_impedance_error"]) in line
