"""Check 5: does learning (14) converge for the scenario's trial length, and how?

One entry per loop, from its lifted map (:mod:`~lic.analysis.lifted`), its frequency response
(:mod:`~lic.analysis.frequency`) and the verdict (:mod:`~lic.analysis.verdict`):

* :func:`learning_convergence` -- one joint's diagonal SISO loop;
* :func:`coupled_learning` -- the coupled θ2-θ3 loop, time-invariant about ``t*``;
* :func:`time_varying_learning` -- the time-varying model along the reference, per
  independent joint group (:data:`~lic.analysis.linearize.GROUPS`).
"""
from __future__ import annotations

import numpy as np

from ..scenario import Scenario
from .frequency import loop_gain_response, loop_gain_response_mimo
from .lifted import (LiftedLearning, LiftedLearningMIMO, markov_blocks, markov_parameters,
                     time_varying_model, toeplitz_norm_bound)
from .linearize import COUPLED_JOINTS, GROUPS, JOINTS, Mode, coupled_linearization
from .systems import coupled_closed_loop
from .verdict import VERDICTS, decide_verdict, suggest_changes


def learning_convergence(scenario: Scenario, joint: int, loops: dict, trials: int = 10,
                         freq: dict | None = None) -> dict:
    """Check 5: convergence of learning (14) for the scenario's trial length.

    Parameters
    ----------
    scenario : Scenario
    joint : int
    loops : dict
        From :func:`closed_loop`.
    trials : int
        ``K``: the transient growth is ``max_{k<=K} ||G^k||``.
    freq : dict, optional
        A :func:`loop_gain_response` already computed.

    Returns
    -------
    dict
        ``spectral_radius``, ``spectral_radius_without_lead`` (the literal update, lead 0),
        ``lifted_norm`` (power iteration: a lower bound), ``lifted_norm_bound`` (a certified
        upper bound, :func:`~lic.analysis.lifted.toeplitz_norm_bound`) and
        ``lifted_norm_method``, ``monotonic_bound``, ``peak_frequency_hz``,
        ``transient_growth`` (``max_k ||G^k||``), ``transient_peak_trial``, ``power_norms``
        (list), ``verdict`` ("monotonic" only when the upper bound is below 1),
        ``suggestion``.
    """
    gains = scenario.gains
    n = scenario.grid.samples
    lg = float(gains.learning_gain[joint])
    markov = markov_parameters(loops["learning"], n)
    lifted = LiftedLearning(markov, lg, gains.lead, loops["delay"])
    literal = LiftedLearning(markov, lg, 0, loops["delay"])
    rho = lifted.spectral_radius()
    bound = toeplitz_norm_bound(markov, lg, gains.lead, loops["delay"])
    # ||G^k|| <= ||G||^k < 1 when the bound is below 1: then only ||G|| is computed
    norms = lifted.power_norms(max(1, int(trials)), stop_below_one=bound["bound"] < 1.0)
    freq = freq or loop_gain_response(loops, lg, gains.lead, scenario.grid.step_size)
    peak = int(np.argmax(norms))
    verdict = decide_verdict(rho, bound["bound"])
    out = {"spectral_radius": rho, "spectral_radius_without_lead": literal.spectral_radius(),
           "lifted_norm": float(norms[0]), "lifted_norm_bound": bound["bound"],
           "lifted_norm_method": bound["method"], "monotonic_bound": freq["bound"],
           "peak_frequency_hz": freq["peak_frequency_hz"],
           "transient_growth": float(max(1.0, norms[peak])),
           "transient_peak_trial": int(peak + 1) if norms[peak] > 1.0 else 0,
           "power_norms": [float(v) for v in norms], "trials_analyzed": int(trials),
           "first_markov_parameter": float(markov[loops["delay"]]), "verdict": verdict}
    out["suggestion"] = suggest_changes(scenario, joint, out, freq, loops)
    return out


def coupled_learning(scenario: Scenario, mode: Mode, joints=COUPLED_JOINTS, trials: int = 10,
                     at_time: float | None = None, coulomb: str = "ignore") -> dict:
    """Check 5 for the coupled loop of ``joints`` (default θ2-θ3), time-invariant about t*.

    Returns
    -------
    dict
        ``joints``, ``spectral_radius``, ``lifted_norm``, ``monotonic_bound`` (``sup_ω σ_max``),
        ``peak_frequency_hz``, ``transient_growth``, ``power_norms``, ``closed_loop_stable``,
        ``pole_radius``, ``verdict``, ``suggestion``.
    """
    lin = coupled_linearization(scenario, mode, joints, at_time, coulomb)
    loops = coupled_closed_loop(scenario, lin)
    poles = loops["learning"].poles()
    radius = float(np.max(np.abs(poles))) if poles.size else 0.0
    lg = scenario.gains.learning_gain[list(joints)]
    blocks = markov_blocks(loops["learning"], scenario.grid.samples)
    lifted = LiftedLearningMIMO(blocks, lg, scenario.gains.lead, loops["delay"])
    freq = loop_gain_response_mimo(loops, lg, scenario.gains.lead, scenario.grid.step_size)
    bound = toeplitz_norm_bound(blocks, lg, scenario.gains.lead, loops["delay"])
    return _learning_entry(scenario, lifted, trials, radius, freq, joints, bound=bound)


_POWER_ONLY = {"bound": None, "method": "power iteration (a lower bound of ||G||: the verdict "
                                        "'monotonic' is not certified for a time-varying map)"}


def _learning_entry(scenario, lifted, trials, radius, freq, joints, tol=1e-5, max_iter=60,
                    bound=None):
    rho = lifted.spectral_radius()
    bound = _POWER_ONLY if bound is None else bound
    certified = bound["bound"] is not None and bound["bound"] < 1.0
    norms = lifted.power_norms(max(1, int(trials)), tol, max_iter,
                               stop_below_one=certified or bound["bound"] is None)
    peak = int(np.argmax(norms))
    decided_by = norms[0] if bound["bound"] is None else bound["bound"]
    out = {"joints": [JOINTS[i] for i in joints], "spectral_radius": rho,
           "lifted_norm": float(norms[0]), "lifted_norm_bound": bound["bound"],
           "lifted_norm_method": bound["method"],
           "monotonic_bound": None if freq is None else freq["bound"],
           "peak_frequency_hz": None if freq is None else freq["peak_frequency_hz"],
           "transient_growth": float(max(1.0, norms[peak])),
           "transient_peak_trial": int(peak + 1) if norms[peak] > 1.0 else 0,
           "power_norms": [float(v) for v in norms], "trials_analyzed": int(trials),
           "closed_loop_stable": bool(radius < 1.0), "pole_radius": radius,
           "verdict": decide_verdict(rho, decided_by) if radius < 1.0 else VERDICTS[2]}
    out["suggestion"] = ""
    if out["verdict"] != VERDICTS[0]:
        if radius >= 1.0:
            out["suggestion"] = "the feedback loop is unstable without learning: raise k1 or a"
        elif lifted.lead < lifted.delay:
            out["suggestion"] = f"set controller.lead = {lifted.delay}"
        elif freq is not None and freq["bound"] >= 1.0:
            out["suggestion"] = "lower beta on these joints or a Q-filter on the update"
    return out


def time_varying_learning(scenario: Scenario, mode: Mode, trials: int = 10,
                          coulomb: str = "ignore", stride: int = 1, model=None) -> dict:
    """Check 5 on the time-varying lifted model, per independent joint group (:data:`GROUPS`).

    ``ρ(G)`` exactly (block-diagonal), ``||G^k||`` by power iteration (tolerance 1e-4);
    ``monotonic_bound`` and ``peak_frequency_hz`` are None (no frequency response of a
    time-varying map).

    Returns
    -------
    dict
        group name -> entry (as :func:`coupled_learning`).
    """
    model = model or time_varying_model(scenario, mode, coulomb, stride)
    out = {}
    for name, joints in GROUPS.items():
        sub = model.restricted(joints)
        entry = _learning_entry(scenario, sub, trials, 0.0, None, joints, tol=1e-4, max_iter=40)
        del entry["closed_loop_stable"], entry["pole_radius"]
        entry["stride"] = int(stride)
        out[name] = entry
    return out
