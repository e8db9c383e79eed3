"""Frequency-domain measures of the sampled loops: margins and the learning loop gain.

* :func:`feedback_stability` -- check 4: a trial without learning, closed-loop poles and the
  gain/phase/stability margins of the loop transfer ``L``;
* :func:`loop_gain_response` -- ``g(ω) = 1 + βk1 e^{jωhL} P(e^{jωh})`` of the update (14)
  with its lead ``L`` up to Nyquist; ``sup_ω |g| < 1`` is the long-trial condition for
  monotonic convergence;
* :func:`loop_gain_response_mimo` -- ``σ_max(I + e^{jωhL} P(e^{jωh}) Λ)`` for the coupled loop;
* :func:`omega_grid` -- the log-spaced frequencies they are evaluated on.
"""
from __future__ import annotations

import math

import numpy as np

from ..lazy import lazy_import

ct = lazy_import("control")  # python-control loads on first use, not at every `lic` start-up


def omega_grid(step_size: float | None, points: int = 2000, low: float = 1e-3,
                high: float | None = None) -> np.ndarray:
    """Log-spaced frequencies [rad/s] up to Nyquist ``π/h`` (or ``high``)."""
    top = math.pi / step_size if high is None else high
    return np.concatenate([np.logspace(math.log10(low), math.log10(top), points)[:-1],
                           [top * (1 - 1e-9)]])


def feedback_stability(loops: dict) -> dict:
    """Check 4: a trial without learning (``m = 0``): closed-loop poles and margins of ``L``.

    Returns
    -------
    dict
        ``closed_loop_stable``, ``pole_radius`` (largest modulus of the sampled poles),
        ``gain_margin_db``, ``phase_margin_deg``, ``stability_margin`` (``min |1 + L|``),
        and the crossover frequencies [Hz].
    """
    poles = loops["learning"].poles()
    radius = float(np.max(np.abs(poles))) if poles.size else 0.0
    gm, pm, sm, wpc, wgc, wms = ct.stability_margins(loops["loop"])
    hz = lambda w: None if not np.isfinite(w) else float(w / (2 * math.pi))  # noqa: E731
    return {"closed_loop_stable": bool(radius < 1.0), "pole_radius": radius,
            "gain_margin_db": None if not np.isfinite(gm) else float(20 * math.log10(gm)),
            "phase_margin_deg": None if not np.isfinite(pm) else float(pm),
            "stability_margin": float(sm),
            "phase_crossover_hz": hz(wpc), "gain_crossover_hz": hz(wgc)}


def loop_gain_response(loops: dict, learning_gain: float, lead: int, step_size: float,
                       omega: np.ndarray | None = None) -> dict:
    """``g(ω) = 1 + βk1 e^{jωhL} P(e^{jωh})`` on a grid up to Nyquist.

    Parameters
    ----------
    loops : dict
        From :func:`closed_loop`.
    learning_gain : float
        ``βk1``.
    lead : int
        ``L`` [samples].
    step_size : float
        ``h`` [s].
    omega : ndarray, optional
        Frequencies [rad/s] (default: 2000 log-spaced points to ``π/h``).

    Returns
    -------
    dict
        ``omega`` [rad/s], ``frequency_hz``, ``response`` (complex ``P``), ``magnitude``
        ``|g|``, ``bound`` (``sup |g|``) and ``peak_frequency_hz``.
    """
    omega = omega_grid(step_size) if omega is None else np.asarray(omega, dtype=float)
    # evaluated as a transfer function (python-control's ss2tf): ~30x faster than the
    # state-space evaluation on 2000 points, relative difference ~1e-9 for these low orders
    p = ct.frequency_response(ct.tf(loops["learning"]), omega).complex.ravel()
    mag = np.abs(1.0 + learning_gain * np.exp(1j * omega * step_size * lead) * p)
    i = int(np.argmax(mag))
    return {"omega": omega, "frequency_hz": omega / (2 * math.pi), "response": p,
            "magnitude": mag, "bound": float(mag[i]),
            "peak_frequency_hz": float(omega[i] / (2 * math.pi))}


def loop_gain_response_mimo(loops: dict, learning_gain, lead: int, step_size: float,
                            omega: np.ndarray | None = None) -> dict:
    """``σ_max(I + e^{jωhL} P(e^{jωh}) Λ)`` on a grid up to Nyquist: the long-trial bound.

    Returns
    -------
    dict
        As :func:`loop_gain_response` (``magnitude`` is the largest singular value).
    """
    omega = omega_grid(step_size) if omega is None else np.asarray(omega, dtype=float)
    p = ct.frequency_response(loops["learning"], omega, squeeze=False).complex   # (p, m, F)
    p = np.moveaxis(p, -1, 0)
    lam = np.asarray(learning_gain, dtype=float)
    g = np.eye(p.shape[1])[None] + np.exp(1j * omega * step_size * lead)[:, None, None] * p * lam
    mag = np.linalg.svd(g, compute_uv=False)[:, 0]
    i = int(np.argmax(mag))
    return {"omega": omega, "frequency_hz": omega / (2 * math.pi), "magnitude": mag,
            "bound": float(mag[i]), "peak_frequency_hz": float(omega[i] / (2 * math.pi))}


# -- learning with the Q-filter, on the loop with the sensor chain ------------------------
def frequency_grid(step_size: float, points: int = 2048) -> np.ndarray:
    """``points`` frequencies uniform in ``(0, π/h)`` [rad/s], the midpoints of equal bands
    (their mean is the band average ``(1/π) ∫_0^π … dθ``)."""
    return (np.arange(points) + 0.5) * (math.pi / step_size) / points


def q_response(q_filter, joints, omega) -> np.ndarray:
    """``Q(e^{jωh})`` of the joints (1 where there is no Q-filter), shape (F, p), real."""
    if q_filter is None:
        return np.ones((np.size(omega), len(joints)))
    return q_filter.response(np.asarray(omega))[:, list(joints)]


def learning_map(loop, learning_gain, lead: int, q_filter, omega):
    """``A(ω) = Q (I + e^{jωhλ} Λ P)`` and ``E(ω) = Q e^{jωhλ} Λ``, each (F, p, p).

    The update ``m_{k+1} = Q(m_k + Λ z_k[· + λ])`` of (14) with the Q-filter is, per
    frequency in the long-trial limit, ``m_{k+1} = A m_k + E (z_k - P m_k)``: ``A`` is the
    trial-to-trial map of the feedforward, ``E`` what a non-repeating part of ``z`` adds.

    Parameters
    ----------
    loop : SampledLoop
        From :func:`~lic.analysis.systems.sampled_loop` (``P`` is its ``z``/``m`` block).
    learning_gain : array_like, shape (3,)
        ``βk1`` of every joint (``Λ`` is that of the loop's joints).
    lead : int
        ``λ`` [samples].
    q_filter : QFilter or None
        The controller core's Q-filter (:class:`lic_controller.qfilter.QFilter`).
    omega : ndarray
        Frequencies [rad/s].
    """
    idx = list(loop.joints)
    lam = np.asarray(learning_gain, dtype=float)[idx]
    P = loop.response(omega, "z", "m")
    q = q_response(q_filter, idx, omega)
    shift = np.exp(1j * np.asarray(omega) * loop.step_size * lead)[:, None, None]
    E = q[:, :, None] * shift * np.diag(lam)[None]
    return q[:, :, None] * (np.eye(loop.p)[None] + shift * lam[None, :, None] * P), E


def monotonic_bound_q(loop, learning_gain, lead: int, q_filter, omega=None) -> dict:
    """``sup_ω σ_max(Q(ω)(I + e^{jωhλ} Λ P(ω)))``: below 1, learning with Q contracts at
    every frequency (for one joint ``sup |Q (1 - e^{jωhλ} L G)|``, ``G = -P``).

    The maximum over :func:`frequency_grid` (2048 frequencies to Nyquist): the long-trial
    condition. Over one finite trial the zero-phase Q has a gain above 1 at the trial's
    edges (its edge handling), so this is not a bound of a finite trial's lifted map.

    Returns
    -------
    dict
        ``bound``, ``peak_frequency_hz``, ``omega``, ``magnitude`` (per frequency).
    """
    omega = frequency_grid(loop.step_size) if omega is None else np.asarray(omega)
    amap, _ = learning_map(loop, learning_gain, lead, q_filter, omega)
    mag = np.linalg.svd(amap, compute_uv=False)[:, 0]
    i = int(np.argmax(mag))
    return {"bound": float(mag[i]), "peak_frequency_hz": float(omega[i] / (2 * math.pi)),
            "omega": omega, "magnitude": mag}
