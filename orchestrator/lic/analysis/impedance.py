"""The impedance side of the theorem: the error map (21), the target (28), condition (23).

* :func:`impedance_error_map` -- check 2: ``w̄/z = M_m (s+α)/(M_m s² + C_m s + K_m)`` (21),
  poles, stability, strict properness;
* :func:`target_impedance` -- check 3: the target impedance with the environment (28),
  ``ζ``, ``ω_n`` and the ``γ`` bounds of the theorem and of Remark 5;
* :func:`estimate_bounds` -- the theorem's bounds (:data:`BOUND_NAMES`: Lipschitz constants,
  norm bounds of ``M``, ``Ṁ``, ``m_e``) estimated from the plant core along the reference;
* :func:`sufficient_condition` -- check 6: ``l1, l2, l3`` of the sufficient condition (23)
  with the constants ``c1 .. c9`` of the Appendix, and the smallest ``k1`` that meets it.
"""
from __future__ import annotations

import math

import numpy as np

from scara_plant.dynamics import accelerations, bias_forces, contact_force, friction, inertia_matrix

from ..lazy import lazy_import
from ..scenario import Scenario
from .linearize import CONTACT_JOINT, Mode, analysis_robot, mode_environment

ct = lazy_import("control")  # python-control loads on first use, not at every `lic` start-up


def impedance_error_map(scenario: Scenario, joint: int) -> dict:
    """Check 2: the indirect impedance error map (21), ``w̄/z = M_m (s+α)/(M_m s² + C_m s + K_m)``.

    Returns
    -------
    dict
        ``poles`` (list of [re, im]), ``stable``, ``strictly_proper``, ``dc_gain``, and the
        ZOH-sampled poles' largest modulus ``sampled_pole_radius``.
    """
    mm, cm, km = (float(v[joint]) for v in (scenario.target.inertia, scenario.target.damping,
                                            scenario.target.stiffness))
    alpha = float(scenario.gains.alpha[joint])
    sys = ct.tf([mm, mm * alpha], [mm, cm, km])
    poles = sys.poles()
    num, den = sys.num[0][0], sys.den[0][0]
    sampled = ct.c2d(sys, scenario.grid.step_size, "zoh")
    return {"poles": _complex_list(poles), "stable": bool(np.all(poles.real < 0.0)),
            "strictly_proper": bool(len(np.trim_zeros(num, "f")) < len(np.trim_zeros(den, "f"))),
            "dc_gain": float(np.real(sys.dcgain())),
            "sampled_pole_radius": float(np.max(np.abs(sampled.poles())))}


def _complex_list(values) -> list:
    return [[float(np.real(v)), float(np.imag(v))] for v in np.atleast_1d(values)]


def target_impedance(scenario: Scenario, joint: int, mode: Mode) -> dict:
    """Check 3: target impedance with the environment (28) and the γ bounds of the theorem.

    ``M_m ë + C_m ė + (K_m + K_s) e = ...``: natural frequency ``ω_n`` and damping ratio
    ``ζ`` from python-control's ``damp``. With ``A_1 = M_m⁻¹(K_m+K_s) - α M_m⁻¹C_m + α²`` and
    ``A_2 = M_m⁻¹C_m - α`` (per joint, scalars), the theorem needs
    ``γ < min{(λ12 λ2)^½ / b_a1, λ2² / (2 b_a1), 1}``; Remark 5 (α = 0) gives
    ``min{2ζ, 2ζ², 1}``.

    Returns
    -------
    dict
        ``natural_frequency_hz``, ``natural_frequency_rad_s``, ``damping_ratio``, ``A1``,
        ``A2``, ``gamma_bound`` (with the joint's α; 0 when A1 or A2 is not positive),
        ``gamma_bound_remark5`` (α = 0).
    """
    mm, cm, km = (float(v[joint]) for v in (scenario.target.inertia, scenario.target.damping,
                                            scenario.target.stiffness))
    ks = mode.stiffness if joint == CONTACT_JOINT else 0.0
    wn, zeta, _ = ct.damp(ct.tf([1.0], [mm, cm, km + ks]), doprint=False)
    wn, zeta = float(wn[0]), float(zeta[0])
    a1, a2 = _theorem_a(scenario, joint, ks)
    return {"natural_frequency_rad_s": wn, "natural_frequency_hz": wn / (2 * math.pi),
            "damping_ratio": zeta, "environment_stiffness": ks, "A1": a1, "A2": a2,
            "gamma_bound": _gamma_bound(a1, a2),
            "gamma_bound_remark5": float(min(2 * zeta, 2 * zeta ** 2, 1.0))}


def _theorem_a(scenario: Scenario, joint: int, ks: float):
    mm, cm, km = (float(v[joint]) for v in (scenario.target.inertia, scenario.target.damping,
                                            scenario.target.stiffness))
    alpha = float(scenario.gains.alpha[joint])
    return (km + ks) / mm - alpha * cm / mm + alpha ** 2, cm / mm - alpha


def _gamma_bound(a1: float, a2: float) -> float:
    if a1 <= 0.0 or a2 <= 0.0:
        return 0.0
    return float(min(math.sqrt(a1 * a2 * a2) / a1, a2 * a2 / (2.0 * a1), 1.0))


BOUND_NAMES = ("c_f", "c_M", "b_M", "kappa1", "kappa2", "b_me", "b_g1")
"""Bounds of the theorem (Appendix): Lipschitz constants ``c_f`` of ``f`` and ``c_M`` of
``M⁻¹``; norm bounds ``b_M`` of ``Ṁ``, ``κ̄1`` (and ``κ̄2``, which (72) uses but the paper
does not define; taken equal to ``κ̄1``) of ``M``; ``b_me = sup ||m_e||``; ``b_g1`` (used in
``c2`` and ``c4`` but not defined in the paper; 0 unless given)."""


def estimate_bounds(scenario: Scenario, mode: Mode, coulomb: str = "ignore",
                    points: int = 61) -> dict:
    """Estimate the theorem's bounds from the plant core along the reference.

    Parameters
    ----------
    scenario : Scenario
    mode : Mode
        The environment's ``K_s`` enters ``f`` (and so ``c_f``) and ``m_e``.
    coulomb : {"ignore", "slope"}
    points : int
        Reference instants sampled.

    Returns
    -------
    dict
        The entries of :data:`BOUND_NAMES`, estimated (``b_g1 = 0``).
    """
    robot = analysis_robot(scenario, coulomb)
    times = np.linspace(0.0, scenario.grid.duration, points)
    xd, xdd, xddd = scenario.trajectory.sample(times)
    env = mode_environment(scenario, mode, float(np.min(xd[:, 0])))
    kappa = c_m = b_m = c_f = b_me = 0.0
    eps = 1e-6
    for x, v, acc in zip(xd, xdd, xddd):
        m = np.array(inertia_matrix(robot, x[2]))
        kappa = max(kappa, np.linalg.norm(m, 2))
        dm = (np.array(inertia_matrix(robot, x[2] + eps)) - np.array(inertia_matrix(robot, x[2] - eps))) / (2 * eps)
        b_m = max(b_m, np.linalg.norm(dm * v[2], 2))
        dinv = (np.linalg.inv(inertia_matrix(robot, x[2] + eps))
                - np.linalg.inv(inertia_matrix(robot, x[2] - eps))) / (2 * eps)
        c_m = max(c_m, np.linalg.norm(dinv, 2))
        jac = np.empty((3, 6))
        for i in range(6):
            d = np.zeros(6)
            d[i] = eps
            qp, qm = list(x + d[:3]), list(x - d[:3])
            vp, vm = list(v + d[3:]), list(v - d[3:])
            jac[:, i] = (np.array(accelerations(robot, env, qp, vp, [0.0] * 3)[0])
                         - np.array(accelerations(robot, env, qm, vm, [0.0] * 3)[0])) / (2 * eps)
        c_f = max(c_f, np.linalg.norm(jac, 2))
        bias = np.array(bias_forces(robot, x[2], v[1], v[2]))
        fric = np.array([friction(robot, i, v[i]) for i in range(3)])
        force = np.array([contact_force(env, x[0], v[0]), 0.0, 0.0]) if mode.stiffness else 0.0
        b_me = max(b_me, np.linalg.norm(m @ acc + bias + fric - force))
    return {"c_f": float(c_f), "c_M": float(c_m), "b_M": float(b_m), "kappa1": float(kappa),
            "kappa2": float(kappa), "b_me": float(b_me), "b_g1": 0.0}


def sufficient_condition(scenario: Scenario, joint: int, mode: Mode, bounds: dict,
                         k1: float | None = None) -> dict:
    """Check 6: ``l1, l2, l3`` of the theorem's condition (23) for one joint.

    The theorem is written for scalar ``k1, α`` and matrices; the experiment's gains are per
    joint, so each joint is checked with its own ``k1, α, β`` and its own (scalar) ``A_1, A_2``,
    with ``b_a1 = |A_1|``, ``b_a2 = |A_2|``, ``λ1 = A_1``, ``λ2 = A_2``, ``λ12 = A_1 A_2``;
    ``γ`` is taken at 0.99 of its bound.

    Parameters
    ----------
    scenario : Scenario
    joint : int
    mode : Mode
    bounds : dict
        The entries of :data:`BOUND_NAMES` (see :func:`estimate_bounds`).
    k1 : float, optional
        Evaluate with this ``k1`` instead of the scenario's.

    Returns
    -------
    dict
        ``l1, l2, l3``, ``satisfied``, ``gamma``, ``c`` (the constants ``c1 .. c9``) and
        ``k1_required`` (the smallest ``k1`` found that satisfies (23); None if none up to 1e9).
    """
    beta = float(scenario.gains.beta[joint])
    k1 = float(scenario.gains.k1[joint]) if k1 is None else float(k1)
    ks = mode.stiffness if joint == CONTACT_JOINT else 0.0
    a1, a2 = _theorem_a(scenario, joint, ks)
    gamma = 0.99 * _gamma_bound(a1, a2)
    c = _theorem_constants(a1, a2, gamma, bounds)
    l1, l2, l3 = _ls(k1, beta, gamma, a1, c)
    out = {"l1": l1, "l2": l2, "l3": l3, "gamma": gamma, "A1": a1, "A2": a2,
           "satisfied": bool(gamma > 0 and min(l1, l2, l3) >= 0.0),
           "c": {f"c{i}": float(v) for i, v in sorted(c.items())}, "bounds": dict(bounds)}
    out["k1_required"] = _k1_required(beta, gamma, a1, c) if gamma > 0 else None
    return out


def _theorem_constants(a1, a2, gamma, b):
    ba1, ba2, lam1, lam2 = abs(a1), abs(a2), a1, a2
    k1b, k2b = b["kappa1"], b.get("kappa2", b["kappa1"])
    c1 = b["c_f"] + b["c_M"] * b["b_me"]
    c = {1: c1,
         2: b["b_g1"] + (2 * ba2 + 2 * c1) / k1b,
         3: ba2 ** 2 * b["b_M"] + (2 * ba1 * ba2 + 2 * c1 * ba2) / k1b,
         4: ba2 * b["b_g1"] + (ba2 ** 2 + ba1 + c1 + c1 * ba2) / k2b,
         5: b["b_M"] * ba1 + (ba1 * ba2 + c1 * ba1) / k1b,
         6: b["b_M"] * ba1 * ba2 + (ba1 ** 2 + c1 * ba1) / k1b,
         7: lam2 ** 2 - 2 * gamma * lam1,
         8: ba1 ** 2 * b["b_M"]}
    c[9] = 2 * c[4] * c[5] * c[6] - c[3] * c[5] ** 2
    return c


def _ls(k1, beta, gamma, lam1, c):
    g = (2.0 - beta) * k1
    if gamma <= 0 or c[7] <= 0:
        return -math.inf, -math.inf, -math.inf
    l1 = g - c[2] / gamma
    if l1 <= 0:
        return float(l1), -math.inf, -math.inf
    l2 = g - c[3] / c[7] - c[4] ** 2 / (gamma * l1 * c[7])
    if l2 <= 0:
        return float(l1), float(l2), -math.inf
    l3 = (g * (1 - c[3] ** 2 / (gamma ** 2 * lam1 ** 2 * l1 * l2))
          - c[6] ** 2 / (gamma * lam1 ** 2 * c[7] * l2)
          - c[9] / (gamma ** 2 * lam1 ** 2 * c[7] * l1 * l2)
          - c[8] / (gamma * lam1 ** 2))
    return float(l1), float(l2), float(l3)


def _k1_required(beta, gamma, lam1, c):
    ks = np.logspace(-2, 9, 221)
    ok = [k for k in ks if min(_ls(k, beta, gamma, lam1, c)) >= 0.0]
    return float(ok[0]) if ok else None
