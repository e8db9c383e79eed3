"""A certified upper bound of the lifted learning map's 2-norm (item 4 of issue 16).

``lic analyze`` decides "monotonic" from ``||G||₂`` computed by power iteration, which
approaches the norm from below: at contact stiffness 3.4e4-3.5e4 N/m it reports a norm
below 1 while the exact one is above. Here the verdict comes from an upper bound.

For a time-invariant loop with Markov blocks ``H_k`` (``m`` to ``z``, ``H_k = 0`` for
``k < delay``), learning gain ``Λ`` and lead ``λ``, the lifted map on ``z[delay:]`` is

    G = I + P Λ S,      G[r, c] = δ_rc I + H_{r - c + λ} Λ     (r, c >= delay),

plus, when ``λ > delay``, the clamp of the last ``λ`` samples of ``S`` onto the trial's last
sample (:func:`lic_controller.learning.lead_indices`), which adds ``Σ_{delay <= k < λ}``
terms to the last block column (``E``). Without ``E`` (``λ = delay``, the default) ``G`` is
exactly the ``(N - delay)``-section of the block Toeplitz operator with the trigonometric
polynomial symbol

    a(θ) = I + Σ_{n = delay - λ}^{N - 1 - delay} H_{n + λ} Λ e^{jnθ},

and a finite section of a Toeplitz operator is a compression of multiplication by ``a``
on ``ℓ²``, so ``||G||₂ <= max_θ σ_max(a(θ))`` (Böttcher & Silbermann, *Introduction to
Large Truncated Toeplitz Matrices*, 1999, ch. 1). ``a`` is evaluated exactly on ``M``
points of the circle by an FFT of its coefficients; between the points ``σ_max(a)`` moves
by at most ``K |Δθ|`` with ``K = Σ |n| ||H_{n+λ} Λ||₂`` (the derivative bound of the
polynomial), so

    ||G||₂ <= max_i σ_max(a(θ_i)) + K π / M + ||E||₂.

``M`` is a power of two (at least ``2**16``, at most ``2**24``) with ``K π / M`` below
``tolerance``; by default the tolerance is a tenth of the distance of the coarse bound to 1,
so the verdict "monotonic" (bound < 1) is decided at little cost away from 1.
"""
from __future__ import annotations

import math

import numpy as np


def _blocks(markov) -> np.ndarray:
    h = np.asarray(markov, dtype=float)
    return h[:, None, None] if h.ndim == 1 else h


def toeplitz_norm_bound(markov, learning_gain, lead: int, delay: int,
                        tolerance: float | None = None, max_points: int = 1 << 24) -> dict:
    """An upper bound of ``||G||₂`` for the lifted learning map (see the module docstring).

    Parameters
    ----------
    markov : ndarray, shape (N,) or (N, p, p)
        Markov parameters (blocks) ``H_k`` of ``P`` (``m`` [N, N m] to ``z``).
    learning_gain : float or array_like, shape (p,)
        ``βk1`` (``Λ``).
    lead, delay : int
        Lead ``λ`` of the update and the loop delay (first ``k`` with ``H_k ≠ 0``).
    tolerance : float, optional
        Largest allowed grid term ``K π / M`` (default: adaptive, see the module docstring).

    Returns
    -------
    dict
        ``bound`` (the certified upper bound), ``grid_max`` (``max_i σ_max(a(θ_i))``, itself
        a lower bound of the symbol's sup), ``grid_term`` (``K π / M``), ``clamp_term``
        (``||E||₂``), ``points`` ``M``, ``method`` (a sentence for the report).
    """
    h = _blocks(markov)
    n, p, _ = h.shape
    if lead < delay:
        return {"bound": math.inf, "grid_max": math.inf, "grid_term": 0.0, "clamp_term": 0.0,
                "points": 0, "method": f"lead {lead} < delay {delay}: G has unit eigenvalues"}
    lam = np.broadcast_to(np.asarray(learning_gain, dtype=float).reshape(-1), (p,))
    size = n - delay
    # coefficients t_m of a(θ) = I + Σ t_m e^{jmθ}, m = n_index: t_m = H_{m + λ} Λ for
    # -(size-1) <= m <= size-1 (the section uses no others)
    ms = np.arange(-(size - 1), size)
    ks = ms + lead
    coef = np.zeros((ms.size, p, p))
    valid = (ks >= delay) & (ks < n)
    coef[valid] = h[ks[valid]] * lam[None, None, :]
    coef[ms == 0] += np.eye(p)
    norms = np.linalg.norm(coef, ord=2, axis=(1, 2)) if p > 1 else np.abs(coef[:, 0, 0])
    lipschitz = float(np.sum(np.abs(ms) * np.where(ms == 0, 0.0, norms)))
    def evaluate(points):
        # a(θ_i) = Σ t_m e^{j m θ_i}, θ_i = 2π i / M: an FFT of the coefficients at m mod M
        placed = np.zeros((points, p, p), dtype=complex)
        np.add.at(placed, ms % points, coef)
        values = np.fft.ifft(placed, axis=0) * points
        sig = np.linalg.svd(values, compute_uv=False)[:, 0] if p > 1 else np.abs(values[:, 0, 0])
        return float(np.max(sig))

    points = 1 << max(16, int(math.ceil(math.log2(2 * ms.size))))
    grid_max = evaluate(points)
    tol = tolerance if tolerance is not None else max(1e-9, 0.1 * abs(1.0 - grid_max))
    want = 1 << int(math.ceil(math.log2(max(lipschitz * math.pi / tol, 1.0))))
    if want > points:
        points = min(want, max_points)
        grid_max = evaluate(points)
    grid_term = lipschitz * math.pi / points
    # the clamp: S maps m[N-1-λ .. N-1] onto z[N-1]; the Toeplitz part counted only m[N-1-λ]
    clamp = 0.0
    if lead > delay:
        col = np.zeros((size, p, p))
        for r in range(delay, n):
            for i in range(n - lead, n):          # the extra m samples that also land on N-1
                k = r - i
                if delay <= k < n:
                    col[r - delay] += h[k] * lam[None, :]
        clamp = float(np.linalg.norm(col.reshape(size * p, p), 2))
    bound = grid_max + grid_term + clamp
    return {"bound": bound, "grid_max": grid_max, "grid_term": grid_term, "clamp_term": clamp,
            "points": points,
            "method": (f"upper bound: sup of the Toeplitz symbol on {points} points "
                       f"(FFT) + Lipschitz term {grid_term:.2g}"
                       + (f" + lead clamp {clamp:.2g}" if clamp else ""))}


def dense_norm(markov, learning_gain, lead: int, delay: int) -> float:
    """``||G||₂`` by a dense SVD (for checks; O(N³))."""
    h = _blocks(markov)
    n, p, _ = h.shape
    lam = np.broadcast_to(np.asarray(learning_gain, dtype=float).reshape(-1), (p,))
    big = np.zeros((n * p, n * p))
    for r in range(n):
        for c in range(r + 1):
            big[r * p:(r + 1) * p, c * p:(c + 1) * p] = h[r - c]
    index = np.minimum(np.arange(n) + lead, n - 1)
    s = np.zeros((n * p, n * p))
    for j in range(n):
        s[j * p:(j + 1) * p, index[j] * p:(index[j] + 1) * p] = np.diag(lam)
    g = np.eye(n * p) + big @ s
    g = g[delay * p:, delay * p:]
    return float(np.linalg.norm(g, 2))


__all__ = ["toeplitz_norm_bound", "dense_norm"]
