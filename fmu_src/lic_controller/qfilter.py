"""The Q-filter of the learning update: a zero-phase Butterworth low-pass over the trial.

Learning (14) adds ``β k1 z_k`` to the feedforward in every trial, so whatever in ``z_k``
does not repeat from trial to trial -- measurement noise above all -- is summed into
``m_k``. The usual remedy of iterative learning control (Bristow, Tharayil & Alleyne, *A
survey of iterative learning control*, IEEE Control Systems Magazine 26(3), 2006) filters
the update,

    m_{k+1} = Q (m_k + β k1 z_k[· + lead]),

with ``Q`` a low-pass that passes the repeating part of the error and stops the rest.
Between trials the whole trial is known, so ``Q`` may be non-causal: here it is a
Butterworth low-pass of order ``q_order`` and cut-off ``q_cutoff`` applied forward and then
backward over the trial (zero phase: ``Q(e^{jωh}) = |H(e^{jωh})|²``, real, in [0, 1]), with
the edges handled as ``scipy.signal.sosfiltfilt`` does (odd extension of ``padlen`` samples,
each pass started in the steady state of its first sample).

This module needs only numpy (it runs inside the controller FMU in any host): the
Butterworth design (second-order sections), the cascade filter and the forward-backward
pass are written out here and checked against scipy in ``tests/test_qfilter.py``.
"""
from __future__ import annotations

import math

import numpy as np

from .parameters import ParameterError

MAX_ORDER = 8
"""Highest Butterworth order accepted for ``q_order``."""


def butterworth_sos(order: int, cutoff_hz: float, step_size: float) -> np.ndarray:
    """Digital Butterworth low-pass as second-order sections (bilinear transform, pre-warped).

    The analog prototype's poles ``p_m = -exp(jπ m / (2N))``, ``m = -N+1, -N+3, ..., N-1``,
    scaled to ``ω_a = (2/h) tan(π f_c h)`` and mapped by ``z = (1 + K p)/(1 - K p)`` with
    ``K = tan(π f_c h)``; all ``N`` zeros are at ``z = -1``. Each section has unit gain at
    ``z = 1`` (``Q`` passes a constant unchanged).

    Parameters
    ----------
    order : int
        ``N``, in [1, :data:`MAX_ORDER`].
    cutoff_hz : float
        ``f_c`` [Hz] (-3 dB of one pass), in ``(0, 1/(2h))``.
    step_size : float
        Sample period ``h`` [s].

    Returns
    -------
    ndarray, shape (ceil(N/2), 6)
        Rows ``[b0, b1, b2, 1, a1, a2]`` of ``(b0 + b1 z⁻¹ + b2 z⁻²)/(1 + a1 z⁻¹ + a2 z⁻²)``
        (the layout of ``scipy.signal.sosfilt``); a first-order section (odd ``N``) has
        ``b2 = a2 = 0``. Sections are ordered by the distance of their poles to the unit
        circle, the closest last.
    """
    k = math.tan(math.pi * cutoff_hz * step_size)
    sections = []
    for m in range(-order + 1, 0, 2):               # one pole of each conjugate pair
        p = -complex(math.cos(math.pi * m / (2 * order)), math.sin(math.pi * m / (2 * order)))
        zp = (1.0 + k * p) / (1.0 - k * p)
        gain = k * k / abs(1.0 - k * p) ** 2       # |1 - z_p|² / 4: unit gain at z = 1
        sections.append((1.0 - abs(zp), [gain, 2.0 * gain, gain, 1.0, -2.0 * zp.real, abs(zp) ** 2]))
    if order % 2:                                  # the real pole p = -1
        zr = (1.0 - k) / (1.0 + k)
        gain = k / (1.0 + k)                       # (1 - z_r) / 2
        sections.append((1.0 - zr, [gain, gain, 0.0, 1.0, -zr, 0.0]))
    sections.sort(key=lambda s: -s[0])
    return np.array([s for _, s in sections], dtype=float)


def sos_steady_state(sos: np.ndarray) -> np.ndarray:
    """Initial states of the cascade for the steady state of a unit constant input.

    Transposed direct form II per section (``y = b0 x + s0``, ``s0 <- b1 x - a1 y + s1``,
    ``s1 <- b2 x - a2 y``): with a constant input ``u`` and output ``g u``,
    ``s1 = (b2 - a2 g) u`` and ``s0 = (b1 + b2 - (a1 + a2) g) u``; the input of each section
    is the output of the one before. Returns shape (sections, 2) (``scipy.signal.sosfilt_zi``).
    """
    out = np.zeros((sos.shape[0], 2))
    u = 1.0
    for i, (b0, b1, b2, _, a1, a2) in enumerate(sos):
        g = (b0 + b1 + b2) / (1.0 + a1 + a2)
        out[i] = ((b1 + b2 - (a1 + a2) * g) * u, (b2 - a2 * g) * u)
        u *= g
    return out


def sos_filter(sos: np.ndarray, x, state=None) -> tuple[np.ndarray, np.ndarray]:
    """Run the cascade ``sos`` over the 1-D signal ``x`` (transposed direct form II).

    Parameters
    ----------
    sos : ndarray, shape (sections, 6)
    x : array_like, shape (N,)
    state : ndarray, shape (sections, 2), optional
        Initial section states (default zeros).

    Returns
    -------
    (y, final_state)
    """
    values = np.asarray(x, dtype=float).tolist()
    state = np.zeros((sos.shape[0], 2)) if state is None else np.asarray(state, dtype=float)
    final = np.empty_like(state)
    for i, (b0, b1, b2, _, a1, a2) in enumerate(sos.tolist()):
        s0, s1 = float(state[i, 0]), float(state[i, 1])
        out = [0.0] * len(values)
        for j, u in enumerate(values):
            y = b0 * u + s0
            s0 = b1 * u - a1 * y + s1
            s1 = b2 * u - a2 * y
            out[j] = y
        final[i] = (s0, s1)
        values = out
    return np.array(values, dtype=float), final


def default_padlen(sos: np.ndarray) -> int:
    """``3 (2 S + 1 - min(#{b2 = 0}, #{a2 = 0}))`` samples (scipy's ``sosfiltfilt`` default)."""
    first_order = min(int(np.sum(sos[:, 2] == 0.0)), int(np.sum(sos[:, 5] == 0.0)))
    return 3 * (2 * sos.shape[0] + 1 - first_order)


def forward_backward(sos: np.ndarray, x, padlen: int | None = None) -> np.ndarray:
    """Zero-phase filtering of the 1-D signal ``x``: ``sos`` forward, then backward.

    The signal is extended at both ends by ``padlen`` samples of its odd reflection about
    the end sample (``2 x[0] - x[padlen:0:-1]`` before, likewise after), each pass starts
    in the steady state of its first input sample, and the extension is cut off again --
    ``scipy.signal.sosfiltfilt(sos, x, padtype='odd', padlen=padlen)``. A signal shorter
    than the default extension uses ``padlen = N - 1`` (scipy refuses such a signal); a
    single sample is returned as it is.

    Parameters
    ----------
    sos : ndarray, shape (sections, 6)
    x : array_like, shape (N,)
    padlen : int, optional
        Samples of extension at each end (default :func:`default_padlen`, at most ``N - 1``).

    Returns
    -------
    ndarray, shape (N,)
    """
    x = np.asarray(x, dtype=float)
    n = x.shape[0]
    if n <= 1:                      # a single sample is the steady state of itself
        return x.copy()
    pad = default_padlen(sos) if padlen is None else int(padlen)
    pad = max(0, min(pad, n - 1))
    if pad:
        ext = np.concatenate([2.0 * x[0] - x[pad:0:-1], x, 2.0 * x[-1] - x[-2:-pad - 2:-1]])
    else:
        ext = x
    zi = sos_steady_state(sos)
    y, _ = sos_filter(sos, ext, zi * ext[0])
    y, _ = sos_filter(sos, y[::-1], zi * y[-1])
    y = y[::-1]
    return y[pad:pad + n].copy() if pad else y


def zero_phase_response(sos: np.ndarray, omega, step_size: float) -> np.ndarray:
    """``Q(e^{jωh}) = |H(e^{jωh})|²`` of the forward-backward filter (real), shape of ``omega``.

    Parameters
    ----------
    sos : ndarray, shape (sections, 6)
    omega : array_like
        Angular frequencies [rad/s].
    step_size : float
        ``h`` [s].
    """
    zinv = np.exp(-1j * np.asarray(omega, dtype=float) * step_size)
    h = np.ones_like(zinv)
    for b0, b1, b2, a0, a1, a2 in sos:
        h = h * (b0 + b1 * zinv + b2 * zinv ** 2) / (a0 + a1 * zinv + a2 * zinv ** 2)
    return np.abs(h) ** 2


class QFilter:
    """The Q-filter of the learning update, one Butterworth low-pass per joint.

    Parameters
    ----------
    cutoff : array_like, shape (n,)
        ``q_cutoff`` per joint [Hz]: 0 leaves that joint's update unfiltered (the paper's
        (14)), else in ``(0, 1/(2h))``.
    order : int
        ``q_order``, the Butterworth order of one pass, in [1, :data:`MAX_ORDER`] (the
        zero-phase filter has twice this order).
    step_size : float
        ``h`` [s].
    """

    def __init__(self, cutoff, order: int, step_size: float):
        cutoff = np.asarray(cutoff, dtype=float).reshape(-1)
        check_q_filter(cutoff, order, step_size)
        self.cutoff = cutoff
        self.order = int(order)
        self.step_size = float(step_size)
        self.sections = [butterworth_sos(self.order, f, self.step_size) if f > 0.0 else None
                         for f in cutoff]

    @property
    def active(self) -> bool:
        """Whether any joint is filtered."""
        return any(s is not None for s in self.sections)

    def apply(self, m) -> np.ndarray:
        """``Q m`` for a profile of shape (N, n); unfiltered joints are returned unchanged."""
        m = np.asarray(m, dtype=float)
        out = m.copy()
        for i, sos in enumerate(self.sections):
            if sos is not None:
                out[:, i] = forward_backward(sos, m[:, i])
        return out

    def response(self, omega) -> np.ndarray:
        """``Q_i(e^{jωh})`` per joint, shape (len(omega), n) (1 for an unfiltered joint)."""
        omega = np.asarray(omega, dtype=float)
        return np.stack([np.ones(omega.shape) if sos is None else
                         zero_phase_response(sos, omega, self.step_size)
                         for sos in self.sections], axis=-1)


def check_q_filter(cutoff, order, step_size: float) -> None:
    """Raise :class:`ParameterError` unless ``q_cutoff`` / ``q_order`` are usable at ``h``."""
    nyquist = 0.5 / float(step_size)
    cutoff = np.asarray(cutoff, dtype=float).reshape(-1)
    if not np.all(np.isfinite(cutoff)) or np.any(cutoff < 0.0) or np.any(cutoff >= nyquist):
        raise ParameterError("q_cutoff", [float(v) for v in cutoff],
                             f"every entry 0 (no Q-filter on that joint) or a cut-off in Hz in "
                             f"(0, {nyquist:g}) (below the Nyquist frequency 1/(2h))")
    if isinstance(order, bool) or not isinstance(order, (int, np.integer)) \
            or not 1 <= int(order) <= MAX_ORDER:
        raise ParameterError("q_order", order, f"an integer in [1, {MAX_ORDER}]")


__all__ = ["MAX_ORDER", "butterworth_sos", "sos_steady_state", "sos_filter", "default_padlen",
           "forward_backward", "zero_phase_response", "QFilter", "check_q_filter"]
