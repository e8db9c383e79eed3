"""The linear-analysis checks (lic.analysis), verified against the co-simulation."""
from __future__ import annotations

import json

import numpy as np
import pytest

from lic import analysis as an
from lic.cli import main
from lic.experiment import run_scenario
from lic.reference_run import run_in_process
from lic.scenario import default_scenario
from lic_controller.law import rms

FREE_NO_FRICTION = {"environment": {"contact_stiffness": 0.0},
                    "robot": {"viscous_friction": [0, 0, 0], "coulomb_friction": [0, 0, 0]}}
STEADY_CONTACT = {"environment": {"contact_height_variation": 0.0}}
HEAVY_Z_FREE = {"robot": {"m1": 10.0}, "environment": {"contact_stiffness": 0.0}}


@pytest.fixture(scope="module")
def default_report():
    return an.analyze(default_scenario(), stiffnesses=[5e5], trials=10)


def _rms_z(records, joint):
    """RMS of ``z`` over the samples learning reaches (``z[0]`` is set by the initial state)."""
    return np.array([rms(r.z[1:, joint]) for r in records])


def test_default_scenario_is_monotonic_and_fmu_cosim_falls_every_trial(default_report, fmus):
    for joint in an.JOINTS:
        for mode in ("free", "contact"):
            e = default_report["joints"][joint][mode]
            assert e["closed_loop_stable"]
            assert e["verdict"] == "monotonic", (joint, mode, e["lifted_norm"])
            assert e["spectral_radius"] < e["lifted_norm"] < 1.0
    # trial-invariant contact point: the ILC setting the analysis is about
    s = default_scenario().with_overrides(STEADY_CONTACT)
    assert an.analyze(s)["joints"]["z1"]["contact"]["verdict"] == "monotonic"
    records = run_scenario(s, trials=10, engine="fmu", build_dir=fmus["controller"].parent).records
    for j in range(3):
        z = _rms_z(records, j)
        assert np.all(np.diff(z) < 0.0), (j, z)


def test_heavy_z_axis_is_not_monotonic_and_fmu_cosim_grows_within_bound(fmus):
    s = default_scenario().with_overrides(HEAVY_Z_FREE)     # m11 = 12.5 kg
    trials = 8
    e = an.analyze(s, trials=trials)["joints"]["z1"]["free"]
    assert e["verdict"] == "converges after a transient"
    assert e["lifted_norm"] > 1.0 and e["monotonic_bound"] > 1.0 and e["spectral_radius"] < 1.0
    assert 0.3 < e["peak_frequency_hz"] < 2.0
    norms = np.array(e["power_norms"])
    assert norms[-1] > 10.0                               # orders of magnitude of growth ahead
    records = run_scenario(s, trials=trials, engine="fmu",
                           build_dir=fmus["controller"].parent).records
    z = _rms_z(records, 0)
    grows = np.flatnonzero(np.diff(z) > 0.0)
    assert grows.size, z                                  # growth within the analysed trials
    assert z[-1] > z.min() * 2.0
    # and never faster than the worst case ||G^k|| the analysis predicts (10% slack)
    for i in range(trials):
        for k in range(i + 1, trials):
            assert z[k] <= 1.1 * norms[k - i - 1] * z[i], (i, k, z)


def test_heavier_z_axis_threshold_near_six_and_a_half_kg():
    verdicts = {}
    for m1 in (2.5, 4.0, 5.0):                            # m11 = 5, 6.5, 7.5 kg
        s = default_scenario().with_overrides({"robot": {"m1": m1}})
        verdicts[m1] = an.analyze(s, trials=2)["joints"]["z1"]["free"]["lifted_norm"]
    assert verdicts[2.5] < 1.0 < verdicts[5.0]


def test_stiff_environment_is_not_monotonic(default_report):
    e = default_report["joints"]["z1"]["contact@500000"]
    assert e["closed_loop_stable"]
    assert e["verdict"] == "converges after a transient"
    assert e["monotonic_bound"] > 1.2 and e["transient_growth"] > 10.0
    assert e["suggestion"]
    # the θ joints do not see the plane
    assert default_report["joints"]["theta2"]["contact@500000"]["verdict"] == "monotonic"


SHORT = {"trial": {"samples": 600}}                     # 2.46 s of the reference (33)


def _ratios(z_pred, z_k, z_next, joint):
    """Predicted and measured per-trial contraction ``||z_{k+1}|| / ||z_k||`` (samples 1..)."""
    norm = np.linalg.norm(z_k[1:, joint])
    return (np.linalg.norm(z_pred[1:, joint]) / norm, np.linalg.norm(z_next[1:, joint]) / norm)


# A stiff plane the tool stays pressed on: its surface at the start height, the reference
# 0.2 m "into" it (target force up to K_m 0.2 = 160 N), no Coulomb friction (its slope near
# zero speed damps the contact mode), the same plane in every trial.
STIFF_PRESSED = {"environment": {"contact_stiffness": 5e5, "contact_height": 0.0,
                                 "contact_height_variation": 0.0},
                 "trajectory": {"z_depth": 0.2}, "robot": {"coulomb_friction": [0, 0, 0]}}


def test_stiff_pressed_plane_grows_in_fmu_cosim_where_and_when_the_analysis_says(fmus):
    """K_s = 5e5 N/m: the analysis says the contact mode near 56 Hz grows (sup|g| ≈ 1.54,
    ||G^k|| > 10 by trial 5). In the FMU co-simulation the tool never leaves the plane in the
    pressed window (target force > 40 N) and there z grows: the band where |g| >= 1.25
    grows in every trial, and the window's total RMS z grows within the ten trials, never
    faster than ||G^k||."""
    s = default_scenario().with_overrides(STIFF_PRESSED)
    trials = 10
    report = an.analyze(s, trials=trials, with_response=True)
    e = report["joints"]["z1"]["contact"]
    assert e["closed_loop_stable"] and e["verdict"] == "converges after a transient"
    assert e["monotonic_bound"] > 1.5 and 50.0 < e["peak_frequency_hz"] < 60.0
    norms = np.array(e["power_norms"])
    assert norms[4] > 5.0
    records = run_scenario(s, trials=trials, engine="fmu", build_dir=fmus["controller"].parent).records
    xd = s.trajectory.sample(s.grid.times())[0][:, 0]
    window = np.flatnonzero(xd < s.environment.contact_height - 0.05)     # K_m·depth > 40 N
    for r in records:
        assert r.F[window, 0].min() > 10.0                                 # pressed: linear contact
    freq = np.fft.rfftfreq(window.size, s.grid.step_size)
    g = e["_loop_gain"]
    band = np.interp(freq, g["frequency_hz"], g["magnitude"]) >= 1.25
    assert 50.0 < freq[band].min() < freq[band].max() < 60.0
    taper = np.hanning(window.size)
    content = np.array([np.linalg.norm(np.fft.rfft(r.z[window, 0] * taper)[band]) for r in records])
    assert np.all(np.diff(content) > 0.0), content                         # grows in every trial
    assert content[-1] > 100.0 * content[0]
    pressed = np.array([rms(r.z[window, 0]) for r in records])
    assert np.any(np.diff(pressed) > 0.0) and pressed[-1] > 2.0 * pressed.min(), pressed
    z = _rms_z(records, 0)                                                 # the whole trial
    for i in range(trials):
        for k in range(i + 1, trials):
            assert z[k] <= 1.1 * norms[k - i - 1] * z[i], (i, k, z)


def test_stiff_plane_touched_at_speed_bounces_outside_the_linear_model(fmus):
    """Why the default geometry cannot show the stiff-plane growth in its total RMS z: the
    tool reaches X_s = -0.02 m at 1.4 cm/s with a 20 N preload; on a 5e5 N/m plane it
    bounces (18-22 contact switches per trial against 2-4 on a 5000 N/m plane), so the trial
    map is not the linear one. The time-varying linear model along the reference (contact switching
    included) predicts the next trial's z to 10% on the soft 5000 N/m plane, not on the
    stiff one. No friction, so contact is the only nonlinearity."""
    base = default_scenario().with_overrides({
        "environment": {"contact_height_variation": 0.0},
        "robot": {"viscous_friction": [0, 0, 0], "coulomb_friction": [0, 0, 0]}})
    errors = {}
    for ks in (5000.0, 5e5):
        s = base.with_overrides({"environment": {"contact_stiffness": ks}})
        records = run_scenario(s, trials=3, engine="fmu", build_dir=fmus["controller"].parent).records
        model = an.time_varying_model(s, an.Mode("contact", ks)).restricted((0,))
        zn = records[2].z[1:, 0]
        predicted = model.apply(records[1].z[1:, :1])[:, 0]         # trial 1 -> 2
        switches = [int(np.sum(np.diff((r.F[:, 0] > 0.0).astype(int)) != 0)) for r in records[1:]]
        errors[ks] = (np.linalg.norm(predicted - zn) / np.linalg.norm(zn), switches)
    soft, stiff = errors[5000.0], errors[5e5]
    assert soft[0] < 0.10 and max(soft[1]) <= 4, soft         # touch down, lift off: linear
    assert stiff[0] > 0.30 and min(stiff[1]) > 10, stiff      # bouncing: not the linear map


def test_free_motion_contraction_matches_fmu_cosim_within_10_percent(fmus):
    """Predicted ``||G z_k|| / ||z_k||`` equals the FMU co-simulation's for z1, θ2, θ3.

    Free motion without friction, a 600-sample trial. The time-varying lifted model
    (linearised along the reference, coupled through M(q)) predicts ``z_{k+1}`` itself; the
    per-joint SISO model fails on θ3 because it leaves out the θ2-θ3 coupling (the cause of
    the mismatch), and the coupled time-invariant model gets the contraction within 10%.
    """
    s = default_scenario().with_overrides({**FREE_NO_FRICTION, **SHORT})
    records = run_scenario(s, trials=4, engine="fmu", build_dir=fmus["controller"].parent).records
    free = an.Mode("free", 0.0)
    model = an.time_varying_model(s, free)
    coupled_loop = an.coupled_closed_loop(s, an.coupled_linearization(s, free))
    coupled = an.LiftedLearningMIMO(an.markov_blocks(coupled_loop["learning"], s.grid.samples),
                                    s.gains.learning_gain[1:], s.gains.lead, coupled_loop["delay"])
    siso = []
    for j in range(3):
        loops = an.closed_loop(s, an.joint_linearization(s, free, j), j)
        siso.append(an.LiftedLearning(an.markov_parameters(loops["learning"], s.grid.samples),
                                      float(s.gains.learning_gain[j]), s.gains.lead, loops["delay"]))
    for k in range(len(records) - 1):
        zk, zn = records[k].z, records[k + 1].z
        predicted = model.predict(zk)
        for j in range(3):
            pred, meas = _ratios(predicted, zk, zn, j)
            assert meas < 1.0
            assert abs(pred - meas) <= 0.10 * meas, (an.JOINTS[j], k, pred, meas)
            # the predicted next error itself, sample by sample
            assert np.linalg.norm(predicted[1:, j] - zn[1:, j]) <= 0.10 * np.linalg.norm(zn[1:, j])
        pc = np.column_stack([zk[:, 0], coupled.predict(zk[:, 1:])])
        for j in (1, 2):
            pred, meas = _ratios(pc, zk, zn, j)
            assert abs(pred - meas) <= 0.10 * meas, ("coupled", an.JOINTS[j], k, pred, meas)
        # per-joint SISO: the z axis is exact, θ3 misses its coupling to θ2 by far
        ps = np.column_stack([np.concatenate([[0.0], siso[j].apply(zk[1:, j])]) for j in range(3)])
        pred, meas = _ratios(ps, zk, zn, 0)
        assert pred == pytest.approx(meas, rel=1e-6)
        pred, meas = _ratios(ps, zk, zn, 2)
        assert pred < 0.5 * meas, (k, pred, meas)


def test_free_motion_contraction_with_coulomb_friction_needs_the_time_varying_model(fmus):
    """With the default friction the Coulomb slope changes along the reference (large near
    zero velocity): the time-varying model with ``coulomb="slope"`` predicts the θ joints'
    contraction within 10%; one linearisation at mid-trial does not."""
    s = default_scenario().with_overrides({"environment": {"contact_stiffness": 0.0}, **SHORT})
    records = run_scenario(s, trials=3, engine="fmu", build_dir=fmus["controller"].parent).records
    free = an.Mode("free", 0.0)
    model = an.time_varying_model(s, free, coulomb="slope")
    loop = an.coupled_closed_loop(s, an.coupled_linearization(s, free, coulomb="slope"))
    coupled = an.LiftedLearningMIMO(an.markov_blocks(loop["learning"], s.grid.samples),
                                    s.gains.learning_gain[1:], s.gains.lead, loop["delay"])
    for k in range(len(records) - 1):
        zk, zn = records[k].z, records[k + 1].z
        predicted = model.predict(zk)
        pc = np.column_stack([zk[:, 0], coupled.predict(zk[:, 1:])])
        for j in (1, 2):
            pred, meas = _ratios(predicted, zk, zn, j)
            assert abs(pred - meas) <= 0.10 * meas, (an.JOINTS[j], k, pred, meas)
            pred_ti, _ = _ratios(pc, zk, zn, j)
            assert abs(pred_ti - meas) > 0.10 * meas, (an.JOINTS[j], k, pred_ti, meas)


def test_time_varying_lifted_map_is_consistent():
    """``Gᵀ`` is the adjoint of ``G``; ``ρ(G)`` from the diagonal blocks equals the dense
    matrix's; the coupled time-invariant map likewise; short trial in contact."""
    s = default_scenario().with_overrides({"trial": {"samples": 40},
                                           "environment": {"contact_height": 0.0}})
    rng = np.random.default_rng(3)
    model = an.time_varying_model(s, an.Mode("contact", s.environment.contact_stiffness))
    loop = an.coupled_closed_loop(s, an.coupled_linearization(s, an.Mode("free", 0.0)))
    coupled = an.LiftedLearningMIMO(an.markov_blocks(loop["learning"], 40),
                                    s.gains.learning_gain[1:], 1, loop["delay"])
    u = rng.standard_normal((40, 3))                     # chunked products = the recursion
    np.testing.assert_allclose(model._p(u), model._p_stepwise(u), rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(model._pt(u), model._pt_stepwise(u), rtol=1e-10, atol=1e-14)
    long = an.time_varying_model(default_scenario().with_overrides({"trial": {"samples": 300}}),
                                 an.Mode("free", 0.0))
    u = rng.standard_normal((300, 3))
    np.testing.assert_allclose(long._p(u), long._p_stepwise(u), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(long._pt(u), long._pt_stepwise(u), rtol=1e-9, atol=1e-12)
    for op in (model, model.restricted((1, 2)), coupled):
        x, y = rng.standard_normal(op.shape), rng.standard_normal(op.shape)
        assert np.sum(op.apply(x) * y) == pytest.approx(np.sum(x * op.apply_transpose(y)), rel=1e-10)
        n = int(np.prod(op.shape))
        dense = np.column_stack([op.apply(e.reshape(op.shape)).ravel() for e in np.eye(n)])
        # block lower triangular (lead 1 = delay): ρ is that of its diagonal blocks (the dense
        # eigvals of such a nearly defective matrix are not accurate enough to compare with)
        rows, p = op.shape
        blocks = dense.reshape(rows, p, rows, p)
        assert all(np.all(np.abs(blocks[r, :, c, :]) < 1e-12) for r in range(rows) for c in range(r + 1, rows))
        diag = max(np.max(np.abs(np.linalg.eigvals(blocks[r, :, r, :]))) for r in range(rows))
        assert op.spectral_radius() == pytest.approx(diag, rel=1e-10)
        # power iteration: a lower bound of ||G||_2, converged to within 1% here
        exact = np.linalg.norm(dense, 2)
        assert 0.99 * exact <= op.power_norms(1)[0] <= exact * (1 + 1e-12)


def test_report_has_the_coupled_loop_and_the_time_varying_option(default_report):
    c = default_report["coupled"]["free"]
    assert c["joints"] == ["theta2", "theta3"] and c["closed_loop_stable"]
    assert c["verdict"] == "monotonic" and c["spectral_radius"] < c["lifted_norm"] < 1.0
    assert c["monotonic_bound"] == pytest.approx(c["lifted_norm"], rel=0.01)
    assert "time_varying" not in default_report
    short = default_scenario().with_overrides(SHORT)
    tv = an.analyze(short, trials=2, time_varying=True, stride=2)["time_varying"]
    for mode in ("free", "contact"):
        for group in an.GROUPS:
            e = tv[mode][group]
            assert e["verdict"] == "monotonic" and e["spectral_radius"] < e["lifted_norm"] < 1.0


def test_lifted_operator_equals_core_update_and_dense_matrix():
    """G built from the core's lead indices: G z == z-change of one learning_update."""
    from lic_controller.learning import learning_update
    rng = np.random.default_rng(1)
    n, lg = 40, 150.0
    markov = np.concatenate([[0.0], -0.004 * 0.97 ** np.arange(n - 1)])
    for lead in (0, 1, 3):
        lifted = an.LiftedLearning(markov, lg, lead, 1)
        z = np.concatenate([[0.0], rng.standard_normal(n - 1)])
        dm = learning_update(np.zeros((n, 1)), z[:, None], [lg], lead)[:, 0]
        p = np.array([[markov[r - c] if r >= c else 0.0 for c in range(n)] for r in range(n)])
        np.testing.assert_allclose(lifted.apply(z[1:]), (z + p @ dm)[1:], atol=1e-12)
        np.testing.assert_allclose(lifted.matrix() @ z[1:], lifted.apply(z[1:]), atol=1e-12)
        g = lifted.matrix()
        np.testing.assert_allclose(lifted.apply_transpose(z[1:]), g.T @ z[1:], atol=1e-12)
        np.testing.assert_allclose(lifted.power_norms(2)[1], np.linalg.norm(g @ g, 2), rtol=1e-4)


def test_literal_update_has_spectral_radius_one(default_report):
    for joint in an.JOINTS:
        e = default_report["joints"][joint]["free"]
        assert e["spectral_radius_without_lead"] == pytest.approx(1.0, abs=1e-12)
    lit = an.analyze(default_scenario().with_overrides({"controller": {"lead": 0}}), trials=2)
    for joint in an.JOINTS:
        assert lit["joints"][joint]["free"]["spectral_radius"] == pytest.approx(1.0, abs=1e-12)
        assert lit["joints"][joint]["free"]["verdict"] == "does not converge"


def test_jacobi_needs_a_lead_of_two():
    s = default_scenario().with_overrides({"master": {"algorithm": "jacobi"}})
    e = an.analyze(s, trials=2)["joints"]["z1"]["free"]
    assert e["spectral_radius"] == pytest.approx(1.0, abs=1e-12)
    assert "lead = 2" in e["suggestion"]
    two = an.analyze(s.with_overrides({"controller": {"lead": 2}}), trials=2)["joints"]["z1"]["free"]
    assert two["spectral_radius"] < 1.0


def test_compensator_impedance_map_and_target_impedance(default_report):
    s = default_scenario()
    for j, joint in enumerate(an.JOINTS):
        e = default_report["joints"][joint]["contact"]
        comp = e["compensator"]
        assert comp["core_strictly_passive"]
        assert comp["core_passivity_index"] == pytest.approx(s.gains.alpha[j], rel=1e-6)
        assert comp["sampled_core_min_real_part"] < 0.0          # sampled: not positive real
        # whole feedback from ė: positive real iff C_m α >= K_m + K_s (false for (32), (35))
        assert not comp["feedback_positive_real"]
        # python-control's LMI test (cvxopt) agrees, and gives the index α of 1/(s+α)
        lmi = comp["lmi"]
        assert lmi["available"] and lmi["core_passive"]
        assert lmi["core_output_feedback_index"] == pytest.approx(s.gains.alpha[j], rel=1e-6)
        assert lmi["core_input_feedforward_index"] == pytest.approx(0.0, abs=1e-6)
        assert not lmi["sampled_core_passive"] and not lmi["feedback_passive"]
        imap = e["impedance_error_map"]
        assert imap["stable"] and imap["strictly_proper"]
        ks = s.environment.contact_stiffness if j == 0 else 0.0
        mm, cm, km = s.target.inertia[j], s.target.damping[j], s.target.stiffness[j]
        ti = e["target_impedance"]
        assert ti["natural_frequency_rad_s"] == pytest.approx(np.sqrt((km + ks) / mm))
        assert ti["damping_ratio"] == pytest.approx(cm / (2 * np.sqrt((km + ks) * mm)))
        assert 0.0 < ti["gamma_bound"] <= 1.0


def test_sufficient_condition_reports_ls_and_the_k1_that_meets_them(default_report):
    s = default_scenario()
    sc = default_report["sufficient_condition"]["theta2"]["free"]
    assert {"l1", "l2", "l3", "satisfied", "k1_required"} <= set(sc)
    assert not sc["satisfied"] and sc["k1_required"] > s.gains.k1[1]
    mode = an.Mode("free", 0.0)
    ok = an.sufficient_condition(s, 1, mode, sc["bounds"], k1=sc["k1_required"] * 1.01)
    assert ok["satisfied"] and min(ok["l1"], ok["l2"], ok["l3"]) >= 0.0


def test_cli_json_table_and_plot(tmp_path, capsys):
    assert main(["analyze", "--json", "--horizon", "3"]) == 0
    doc = json.loads(capsys.readouterr().out)
    for joint in an.JOINTS:
        for mode in ("free", "contact"):
            e = doc["joints"][joint][mode]
            for key in ("spectral_radius", "lifted_norm", "monotonic_bound", "peak_frequency_hz",
                        "closed_loop_stable", "verdict"):
                assert key in e
    png = tmp_path / "gain.png"
    assert main(["analyze", "--horizon", "2", "--stiffness", "5e4", "--plot", str(png)]) == 0
    out = capsys.readouterr().out
    assert "contact@50000" in out and "monotonic" in out
    assert png.stat().st_size > 10_000
    assert main(["analyze", "--stiffness", "-1"]) == 2
