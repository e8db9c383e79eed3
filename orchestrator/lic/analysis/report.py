"""The whole analysis of a scenario and its presentation: JSON document, table, plot.

:func:`analyze` runs checks 1-6 for every joint and mode (:func:`analyze_joint`), the
coupled θ2-θ3 loop and, on request, the time-varying model, then the analysis with the
scenario's Q-filter and sensors (:func:`lic.analysis.noise.learning_with_q`: the
``monotonic_bound_q``, the ``predicted_floor``, the ``converged_error``, a suggested
cut-off), and returns one
JSON-ready document (``lic analyze --json``); :func:`format_table` is the human table,
:func:`plot_loop_gain` the plot of ``|1 + βk1 e^{jωhL} P|`` against frequency, and
:func:`strip_responses` drops the frequency-response arrays kept for that plot.
"""
from __future__ import annotations

import numpy as np

from lic_controller.parameters import ParameterError

from ..scenario import Scenario
from .convergence import coupled_learning, learning_convergence, time_varying_learning
from .frequency import feedback_stability, loop_gain_response
from .impedance import (estimate_bounds, impedance_error_map, sufficient_condition,
                        target_impedance)
from .linearize import (CONTACT_JOINT, COUPLED_JOINTS, JOINTS, Mode, analysis_modes,
                        coupled_linearization, joint_linearization, linearization_time)
from .noise import learning_with_q
from .passivity import compensator_passivity
from .systems import closed_loop
from .verdict import VERDICTS


def analyze_joint(scenario: Scenario, joint: int, mode: Mode, trials: int = 10,
                  at_time: float | None = None, coulomb: str = "ignore",
                  with_response: bool = False) -> dict:
    """Checks 1-5 for one joint in one mode (see the module docstring).

    Returns
    -------
    dict
        ``linearization``, ``compensator``, ``impedance_error_map``, ``target_impedance``,
        ``feedback`` and the learning entries of :func:`learning_convergence` at top level
        (``spectral_radius``, ``lifted_norm``, ``monotonic_bound``, ``peak_frequency_hz``,
        ``closed_loop_stable``, ``verdict``, ...). With ``with_response`` the frequency
        response of ``|1 + βk1 e^{jωhL}P|`` is kept under ``_loop_gain`` (arrays, not JSON).
    """
    lin = joint_linearization(scenario, mode, joint, at_time, coulomb)
    loops = closed_loop(scenario, lin, joint)
    loops["lin"] = lin
    fb = feedback_stability(loops)
    freq = loop_gain_response(loops, float(scenario.gains.learning_gain[joint]),
                              scenario.gains.lead, scenario.grid.step_size)
    learn = learning_convergence(scenario, joint, loops, trials, freq)
    entry = {"joint": JOINTS[joint], "mode": mode.name, "environment_stiffness": mode.stiffness
             if joint == CONTACT_JOINT else 0.0,
             **learn, "closed_loop_stable": fb["closed_loop_stable"], "feedback": fb,
             "compensator": compensator_passivity(scenario, joint, mode),
             "impedance_error_map": impedance_error_map(scenario, joint),
             "target_impedance": target_impedance(scenario, joint, mode),
             "linearization": lin}
    if not fb["closed_loop_stable"]:
        entry["verdict"] = VERDICTS[2]
        entry["suggestion"] = "the feedback loop is unstable without learning: raise k1 or a"
    if with_response:
        entry["_loop_gain"] = freq
    return entry


def check_at_time(scenario: Scenario, at_time: float | None, name: str = "at_time") -> None:
    """Refuse a linearisation instant outside the trial, ``0 <= t* <= N h``, with a
    :class:`ParameterError` naming ``name`` and that range (``None``: mid-trial, allowed)."""
    if at_time is None:
        return
    end = scenario.grid.duration
    if isinstance(at_time, bool) or not isinstance(at_time, (int, float, np.number)) \
            or not np.isfinite(at_time) or not 0.0 <= at_time <= end:
        raise ParameterError(name, at_time, f"0 <= T <= {end:.4g} s, a time on the trial "
                                            f"(N = {scenario.grid.samples} samples of "
                                            f"h = {scenario.grid.step_size:.6g} s)")


def analyze(scenario: Scenario, stiffnesses=(), trials: int = 10, at_time: float | None = None,
            coulomb: str | None = None, bounds: dict | None = None,
            with_response: bool = False, time_varying: bool = False, stride: int = 1,
            with_q: bool = True) -> dict:
    """All checks for every joint and mode of ``scenario``.

    A URDF robot's scenario (``plant.kind = "robot"``) gets check 5 along the reference per
    axis instead (:func:`lic.analysis.robot.analyze_robot`; ``at_time``, ``bounds``,
    ``with_response`` and ``time_varying`` do not apply: its model is always time-varying).

    Parameters
    ----------
    scenario : Scenario
    stiffnesses : sequence of float
        Further environment stiffnesses ``K_s`` [N/m] to analyse in contact.
    trials : int
        ``K`` for the transient growth ``max_{k<=K} ||G^k||``.
    at_time : float, optional
        Linearisation instant on the reference [s] (default the middle of the trial).
    coulomb : {"ignore", "slope"}, optional
        Treatment of the smooth Coulomb friction (default: ``"ignore"`` for the SCARA,
        ``"slope"`` for a robot, whose drives' Coulomb slope dominates its damping).
    bounds : dict, optional
        Bounds for (23) (any of :data:`BOUND_NAMES`); missing ones are estimated.
    with_response : bool
        Keep the loop-gain frequency responses (for :func:`plot_loop_gain`).
    time_varying : bool
        Also the lifted model linearised along the reference (:func:`time_varying_learning`;
        seconds per mode for the paper's 3600 samples).
    stride : int
        With ``time_varying``: linearise every ``stride``-th sample (>= 1).
    with_q : bool
        Also the analysis with the scenario's Q-filter and sensors (a second or two).

    Returns
    -------
    dict
        A JSON-ready document (unless ``with_response``): ``scenario``, ``settings``,
        ``joints`` -> joint -> mode -> entry (see :func:`analyze_joint`; its ``verdict`` is
        that of the paper's update (14) with exact sensors, "monotonic" from a certified
        upper bound of ``||G||``), ``coupled`` -> mode -> the θ2-θ3 loop
        (:func:`coupled_learning`), ``time_varying`` -> mode -> group -> entry (only with
        ``time_varying``), ``sufficient_condition`` -> joint -> mode, and
        ``learning_with_q`` (with ``with_q``: ``q_cutoff_hz``, ``monotonic_bound_q``,
        ``predicted_floor``, ``converged_error``, ``suggested_q_cutoff_hz``, see
        :func:`lic.analysis.noise.learning_with_q`).

    Raises
    ------
    ParameterError
        ``at_time`` outside the trial (:func:`check_at_time`).
    """
    if scenario.plant == "robot":
        for name, given in (("at_time", at_time is not None), ("bounds", bool(bounds)),
                            ("plot", with_response)):
            if given:
                raise ParameterError(name, "given", "nothing for a robot scenario: its learning "
                                     "map is linearised along the whole reference (no t*, no "
                                     "frequency response, no bounds of (23))")
        from .robot import analyze_robot
        return analyze_robot(scenario, stiffnesses, trials, coulomb or "slope", stride)
    coulomb = coulomb or "ignore"
    check_at_time(scenario, at_time)
    modes = analysis_modes(scenario, stiffnesses)
    joints: dict = {name: {} for name in JOINTS}
    suff: dict = {name: {} for name in JOINTS}
    cache: dict = {}
    for mode in modes:
        est = estimate_bounds(scenario, mode, coulomb)
        use = {**est, **(bounds or {})}
        for j, name in enumerate(JOINTS):
            lin = joint_linearization(scenario, mode, j, at_time, coulomb)
            key = (j, tuple(round(v, 12) for v in lin.values()))
            if key not in cache:
                cache[key] = analyze_joint(scenario, j, mode, trials, at_time, coulomb, with_response)
            entry = dict(cache[key])
            entry["mode"] = mode.name
            joints[name][mode.name] = entry
            suff[name][mode.name] = sufficient_condition(scenario, j, mode, use)
    coupled: dict = {}
    for mode in modes:   # the plane acts on z only: the θ2-θ3 loop repeats unless it changes
        lin = coupled_linearization(scenario, mode, COUPLED_JOINTS, at_time, coulomb)
        key = ("coupled", np.round(np.concatenate([lin["A"].ravel(), lin["B"].ravel()]), 12).tobytes())
        if key not in cache:
            cache[key] = coupled_learning(scenario, mode, COUPLED_JOINTS, trials, at_time, coulomb)
        coupled[mode.name] = dict(cache[key])
    report_tv = None
    if time_varying:
        report_tv = {m.name: time_varying_learning(scenario, m, trials, coulomb, stride)
                     for m in modes}
    out = {"scenario": scenario.name,
            "settings": {"step_size": scenario.grid.step_size, "samples": scenario.grid.samples,
                         "lead": scenario.gains.lead, "master": scenario.master,
                         "trials_analyzed": int(trials), "coulomb_friction": coulomb,
                         "linearized_at_s": linearization_time(scenario, at_time),
                         "modes": {m.name: m.stiffness for m in modes},
                         "time_varying": bool(time_varying), "stride": int(stride)},
           "joints": joints, "coupled": coupled, "sufficient_condition": suff}
    if report_tv is not None:
        out["time_varying"] = report_tv
    if with_q:
        out["learning_with_q"] = learning_with_q(scenario, coulomb)
    return out


def strip_responses(report: dict) -> dict:
    """A copy of ``report`` without the ``_loop_gain`` arrays (JSON-ready)."""
    if report.get("plant") == "robot":
        return report
    out = dict(report)
    out["joints"] = {j: {m: {k: v for k, v in e.items() if k != "_loop_gain"}
                         for m, e in modes.items()} for j, modes in report["joints"].items()}
    return out


SHOWN = {"theta2": "θ2", "theta3": "θ3", "theta2+theta3": "θ2+θ3"}
"""Joint names as the human table shows them (θ2, as the other console tables and the plots
do); the JSON document and the sweep columns keep the ASCII names (``theta2``)."""


def format_table(report: dict) -> str:
    """The compact human table: one row per joint and mode, then the coupled θ2-θ3 loop
    (time-invariant, MIMO) and, if computed, the time-varying model (mode ``… LTV``).
    Joints are named as :data:`SHOWN` says. A robot's report is
    :func:`lic.analysis.robot.format_robot_table`'s."""
    if report.get("plant") == "robot":
        from .robot import format_robot_table
        return format_robot_table(report)
    w = 6
    head = (f"{'joint':<{w}} {'mode':<19} {'CL':<3} {'PM°':>6} {'ζ(28)':>6} {'ρ(G)':>8} "
            f"{'||G||':>7} {'||G||≤':>7} {'sup|g|':>7} {'f_pk Hz':>8} {'max||G^k||':>10} "
            f"{'l1,l2,l3 ≥0':<12} verdict")
    rows = [head, "-" * len(head)]

    def num(v, fmt):
        return "-" if v is None else format(v, fmt)

    for joint, modes in report["joints"].items():
        for mode, e in modes.items():
            pm = e["feedback"]["phase_margin_deg"]
            sc = report["sufficient_condition"][joint][mode]
            growth = e["transient_growth"]
            rows.append(
                f"{SHOWN.get(joint, joint):<{w}} {mode:<19} {'ok' if e['closed_loop_stable'] else 'NO':<3} "
                f"{num(pm, '.0f'):>6} "
                f"{e['target_impedance']['damping_ratio']:>6.2f} {e['spectral_radius']:>8.5f} "
                f"{e['lifted_norm']:>7.4f} {num(e.get('lifted_norm_bound'), '.4f'):>7} "
                f"{e['monotonic_bound']:>7.4f} "
                f"{e['peak_frequency_hz']:>8.3g} {growth:>10.3g} "
                f"{'yes' if sc['satisfied'] else 'no':<12} {e['verdict']}")
            if e.get("suggestion"):
                rows.append(f"{'':<{w + 20}}-> {e['suggestion']}")
    coupled = [("theta2+theta3", mode, e, e["closed_loop_stable"])
               for mode, e in report.get("coupled", {}).items()]
    varying = [(group, f"{mode} LTV", e, None)
               for mode, groups in report.get("time_varying", {}).items()
               for group, e in groups.items()]
    for group, mode, e, stable in coupled + varying:
        rows.append(
            f"{SHOWN.get(group, group):<{w}} {mode:<19} {'-' if stable is None else ('ok' if stable else 'NO'):<3} "
            f"{'-':>6} {'-':>6} {e['spectral_radius']:>8.5f} {e['lifted_norm']:>7.4f} "
            f"{num(e.get('lifted_norm_bound'), '.4f'):>7} "
            f"{num(e['monotonic_bound'], '.4f'):>7} {num(e['peak_frequency_hz'], '.3g'):>8} "
            f"{e['transient_growth']:>10.3g} {'-':<12} {e['verdict']}")
        if e.get("suggestion"):
            rows.append(f"{'':<{w + 20}}-> {e['suggestion']}")
    s = report["settings"]
    rows.append(f"h = {s['step_size']:.6g} s, N = {s['samples']}, lead = {s['lead']}, "
                f"master = {s['master']}, horizon K = {s['trials_analyzed']} trials, Coulomb friction "
                f"{s['coulomb_friction']}d, linearised at t = {s['linearized_at_s']:.3g} s"
                + (f"; LTV: along the reference, every {s['stride']} sample(s)"
                   if s.get("time_varying") else ""))
    rows.append("verdicts: the paper's update (14) with exact sensors; ||G|| by power iteration "
                "(a lower bound), ||G||≤ a certified upper bound (the Toeplitz symbol's sup on "
                "an FFT grid + its Lipschitz term) that decides 'monotonic'"
                + ("; LTV rows: power iteration only, not certified" if s.get("time_varying")
                   else ""))
    if "learning_with_q" in report:
        rows += format_q_block(report["learning_with_q"])
    return "\n".join(rows)


def format_q_block(q: dict) -> list:
    """The table's lines for the analysis with the Q-filter and the sensors."""
    def vec(v, fmt=".3g"):
        return "/".join("-" if x is None else ("inf" if x == float("inf") else format(x, fmt))
                        for x in v)

    cut = "off" if not any(q["q_cutoff_hz"]) else f"{vec(q['q_cutoff_hz'])} Hz, order {q['q_order']}"
    rows = [f"with the scenario's Q-filter ({cut}) and sensors "
                f"({'on' if _sensors_on(q['sensors']) else 'off'}), long-trial, frozen-time:"]
    for group, b in q["monotonic_bound_q"].items():
        rows.append(f"  {SHOWN.get(group, group):<6} monotonic_bound_q = sup σ(Q(I + e^(jωhλ)ΛP)) = "
                    f"{b['bound']:.4f} at {b['peak_frequency_hz']:.3g} Hz, t = {b['at_time_s']:.3g} s: "
                    + ("learning contracts" if b["contracts"] else "learning does NOT contract"))
    f = q["predicted_floor"]
    rows.append(f"  predicted_floor (true RMS impedance error z1/θ2/θ3 learning leaves) "
                f"{vec(f['learning'], '.4g')} [N, N m]; learning off, noise and bias only "
                f"{vec(f['feedback'], '.4g')}")
    rows.append(f"    parts: noise {vec(f['noise'], '.4g')}, force-sensor bias "
                f"{vec(f['force_bias'], '.4g')}, contact-height variation "
                f"{vec(f['contact_variation'], '.4g')}")
    c = q.get("converged_error")
    if c is not None:
        rows.append(f"  converged_error (RMS that learning leaves of the repeating part, noise-free) "
                    f"z1/θ2/θ3: impedance error {vec(c['rms_impedance_error'], '.4g')} [N, N m], "
                    f"z {vec(c['rms_z'], '.3g')} [m/s, rad/s]")
        rows.append("    along the trial: " + "; ".join(
            f"{SHOWN.get(g, g)} " + _settling(c, g) for g in c["settled"]))
    rows.append(f"  suggested q_cutoff {vec(q['suggested_q_cutoff_hz'])} Hz: "
                + "; ".join(f"{SHOWN.get(g, g)}: {r}" for g, r in q["suggestion"].items()))
    return rows


def _settling(c: dict, group: str) -> str:
    """How the converged error of ``group`` was reached (:func:`format_q_block`)."""
    if c["trials"][group] is None:
        return (f"the fixed point of (14), ρ(G) = {c['spectral_radius'][group]:.4f} "
                f"({'converges' if c['settled'][group] else 'does NOT converge'})")
    passes = c["contact_passes"][group]
    return ((f"settled after {c['trials'][group]} updates" if c["settled"][group]
             else f"does NOT settle ({c['trials'][group]} updates)")
            + (f", {passes} contact sets" if passes > 1 else ""))


def _sensors_on(record: dict) -> bool:
    from sensor_models import SensorParameters
    return SensorParameters(**{k: (tuple(v) if isinstance(v, list) else v)
                               for k, v in record.items()}).active


def plot_loop_gain(report: dict, path: str) -> str:
    """Plot ``|1 + βk1 e^{jωhL} P(e^{jωh})|`` per joint and mode against frequency, with 1.

    ``report`` must come from :func:`analyze` with ``with_response=True``. Writes ``path``
    (any format matplotlib knows from the suffix) and returns it.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(report["joints"]), figsize=(13, 4), sharey=True)
    for ax, (joint, modes) in zip(np.atleast_1d(axes), report["joints"].items()):
        for mode, e in modes.items():
            g = e["_loop_gain"]
            ax.semilogx(g["frequency_hz"], g["magnitude"], label=f"{mode} (sup {g['bound']:.3f})")
        ax.axhline(1.0, color="k", lw=0.8, ls="--", label="1 (monotonic limit)")
        ax.set_title(joint)
        ax.set_xlabel("frequency [Hz]")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    np.atleast_1d(axes)[0].set_ylabel(r"$|1 + \beta k_1 e^{j\omega hL} P(e^{j\omega h})|$")
    fig.suptitle(f"learning loop gain, scenario {report['scenario']}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
