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
