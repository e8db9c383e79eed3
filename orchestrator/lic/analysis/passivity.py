"""Check 1: is the compensator (16) passive, and the feedback (13)+(16) positive real?

:func:`compensator_passivity` checks the core ``1/(s+α)`` of (16) (strictly passive with
index ``α``), its sampled form, and the whole feedback from the velocity error to ``k1 z``
(by (18) positive real iff ``C_m α >= K_m + K_s``) on a frequency grid, and with
python-control's LMI test (KYP lemma, solved by cvxopt) when cvxopt is installed.
"""
from __future__ import annotations

import math

import numpy as np

from lic_controller.law import compensator_discretization, compensator_gains

from ..lazy import lazy_import
from ..scenario import Scenario
from .frequency import omega_grid
from .linearize import CONTACT_JOINT, Mode
from .systems import compensator_system

ct = lazy_import("control")  # python-control loads on first use, not at every `lic` start-up


def compensator_passivity(scenario: Scenario, joint: int, mode: Mode) -> dict:
    """Check 1: is the compensator (16) (strictly) passive, by the positive-real condition?

    Two maps are checked on a frequency grid, and (with cvxopt) by python-control's LMI test
    ``ispassive`` with the passivity indices (``lmi``, see :func:`_lmi_passivity`):

    * the core of (16), ``y/u = 1/(s+α)`` with ``u = L_p e + L_v ė + L_r F`` -- the system the
      paper calls strictly passive. ``Re H(jω) = α |H(jω)|²``: output strictly passive with
      index ``α`` (the margin), strictly positive real; sampled (``Γ/(z-Φ)``) it is not
      positive real (a strictly proper discrete system never is), by ``min Re`` ≈ ``-h/2``;
    * the whole feedback (13)+(16) from the velocity error ``ė`` to ``k1 z`` with ``e = ė/s``
      and ``F = K_s e`` -- the interconnection the passivity argument needs. By (18) it is
      ``k1 (M_m s² + C_m s + K_m + K_s)/(M_m s (s+α))``, positive real iff
      ``C_m α >= K_m + K_s``; its margin is ``min_ω Re``.

    Returns
    -------
    dict
        ``core_strictly_passive`` (bool), ``core_passivity_index`` (α [1/s]),
        ``core_min_real_part``, ``sampled_core_min_real_part``, ``feedback_positive_real``,
        ``feedback_min_real_part`` [N s/m or N m s/rad] and the frequency where it occurs [Hz],
        ``lmi`` (python-control's ``ispassive``, output-feedback and input-feedforward indices).
    """
    comp = compensator_system(scenario, joint, discrete=False)
    lp, lv, lr = (g[joint] for g in compensator_gains(scenario.target, scenario.gains))
    alpha = float(scenario.gains.alpha[joint])
    h = scenario.grid.step_size
    w = omega_grid(None, 800, 1e-3, 1e5)
    core = ct.ss([[-alpha]], [[1.0]], [[1.0]], [[0.0]])
    core_fr = ct.frequency_response(ct.tf(core), w).complex.ravel()
    index = float(np.min(core_fr.real / np.abs(core_fr) ** 2))
    phi, gamma = compensator_discretization(alpha, h)
    sampled = ct.ss([[float(phi)]], [[float(gamma)]], [[1.0]], [[0.0]], h)
    wd = omega_grid(h, 800)
    sampled_min = float(np.min(ct.frequency_response(ct.tf(sampled), wd).complex.real))
    # feedback from ė: e = ė/s, F = K_s e (contact on the z axis only)
    ks = mode.stiffness if joint == CONTACT_JOINT else 0.0
    integ = ct.ss([[0.0]], [[1.0]], [[1.0]], [[0.0]], inputs=["edot"], outputs=["e"], name="int")
    env = ct.ss([], [], [], [[ks]], inputs=["e"], outputs=["F"], name="env")
    k1 = ct.ss([], [], [], [[float(scenario.gains.k1[joint])]], inputs=["z"], outputs=["Tfb"],
               name="k1")
    fb = ct.interconnect([integ, env, comp, k1], inplist=["edot"], outlist=["Tfb"],
                         inputs=["edot"], outputs=["Tfb"], check_unused=False)
    fb_fr = ct.frequency_response(ct.tf(fb), w).complex.ravel()
    i = int(np.argmin(fb_fr.real))
    lmi = _lmi_passivity(core, sampled, fb)
    return {"lmi": lmi,
            "core_strictly_passive": bool(index > 0.0 and np.all(core_fr.real > 0.0)),
            "core_passivity_index": index,
            "core_min_real_part": float(core_fr.real.min()),
            "sampled_core_min_real_part": sampled_min,
            "feedback_positive_real": bool(fb_fr.real.min() >= -1e-12 * np.abs(fb_fr).max()),
            "feedback_min_real_part": float(fb_fr.real[i]),
            "feedback_min_real_part_frequency_hz": float(w[i] / (2 * math.pi)),
            "L_p": float(lp), "L_v": float(lv), "L_r": float(lr)}


def _lmi_passivity(core: ct.StateSpace, sampled: ct.StateSpace, feedback: ct.StateSpace) -> dict:
    """python-control's LMI passivity test (KYP lemma, solved by cvxopt) of the three maps.

    Returns
    -------
    dict
        ``core_passive``, ``core_output_feedback_index`` (``ρ`` of ``∫ u y >= ρ ∫ y²``, [1/s]:
        α for ``1/(s+α)``), ``core_input_feedforward_index`` (``ν`` of ``∫ u y >= ν ∫ u²``),
        ``sampled_core_passive``, ``feedback_passive``; or ``{"available": False, "reason"}``
        when cvxopt is missing.
    """
    try:
        import cvxopt  # noqa: F401  (python-control's LMI solver)
    except ImportError as exc:
        return {"available": False, "reason": f"cvxopt is not installed ({exc})"}
    return {"available": True,
            "core_passive": bool(ct.ispassive(core)),
            "core_output_feedback_index": float(ct.get_output_fb_index(core)),
            "core_input_feedforward_index": float(ct.get_input_ff_index(core)),
            "sampled_core_passive": bool(ct.ispassive(sampled)),
            "feedback_passive": bool(ct.ispassive(feedback))}
