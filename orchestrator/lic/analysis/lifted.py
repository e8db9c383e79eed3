"""The lifted trial-to-trial learning maps ``z_{k+1} = G z_k`` and their norms.

With ``z_k = P m_k + d`` over one trial (``P`` the map from the feedforward to ``z``) and the
update (14) with the core's lead indices, ``G = I + βk1 P S`` on the samples the
feedforward reaches. This module holds ``G`` as matrix-free operators:

* :class:`LiftedLearning` -- one joint, time-invariant: ``P`` lower-triangular Toeplitz of
  the Markov parameters (:func:`markov_parameters`), products by FFT;
* :class:`LiftedLearningMIMO` -- the coupled loop, ``P`` block Toeplitz (:func:`markov_blocks`);
* :class:`TimeVaryingLearning` -- the loop linearised along the reference at every sample
  (:func:`~lic.analysis.linearize.time_varying_linearization`), products by the chunked
  state recursion and its adjoint; :func:`time_varying_model` builds it for the SCARA,
  :meth:`TimeVaryingLearning.from_matrices` from any closed loop's matrices (a URDF
  robot's, :mod:`~lic.analysis.robot`);

each with the spectral radius ``ρ(G)`` (exact when ``G`` is triangular, else ARPACK) and
``||G^k||_2`` by power iteration (the transient growth).
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np
from scipy.sparse.linalg import LinearOperator, eigs

from lic_controller.law import compensator_discretization, compensator_gains
from lic_controller.learning import lead_indices

from ..lazy import lazy_import
from ..scenario import Scenario
from .linearize import Mode, time_varying_linearization

ct = lazy_import("control")  # python-control loads on first use, not at every `lic` start-up


def markov_parameters(system: ct.StateSpace, samples: int) -> np.ndarray:
    """``[D, CB, CAB, ...]`` of a discrete SISO system (its unit-pulse response), shape (N,)."""
    h = system.dt
    resp = ct.impulse_response(system, T=np.arange(samples) * h)
    return np.asarray(resp.outputs, dtype=float).ravel() * h   # python-control scales by 1/dt


@dataclass
class LiftedLearning:
    """The trial-to-trial map of ``z`` on the samples the feedforward reaches.

    With ``z_k = P m_k + d`` (``P`` lower-triangular Toeplitz of the Markov parameters, ``d``
    the trial-invariant response to the reference) and the update (14) with the core's lead
    indices, ``m_{k+1} = m_k + βk1 S z_k`` (``S[j, lead_indices[j]] = 1``), so
    ``z_{k+1} = (I + βk1 P S) z_k``. The first ``delay`` samples of ``z`` are set by the
    initial state and never change (unit eigenvalues that learning cannot touch); ``G`` is
    the map on the others, ``z[delay:]``.

    Parameters
    ----------
    markov : ndarray, shape (N,)
        Markov parameters of ``P`` (``m`` [N, N m] to ``z`` [m/s, rad/s]).
    learning_gain : float
        ``βk1`` of (14) [N s/m, N m s/rad].
    lead : int
        Lead ``L`` of the update, samples.
    delay : int
        Samples from ``m[j]`` to the first ``z`` it moves.
    """

    markov: np.ndarray
    learning_gain: float
    lead: int
    delay: int

    def __post_init__(self):
        n = self.markov.size
        self.samples = n
        self.index = lead_indices(n, self.lead)
        self._nfft = 1 << int(math.ceil(math.log2(2 * n)))
        self._pf = np.fft.rfft(self.markov, self._nfft)

    # P x (causal convolution) and P^T y, by FFT
    def _p(self, x):
        return np.fft.irfft(self._pf * np.fft.rfft(x, self._nfft), self._nfft)[:self.samples]

    def _pt(self, y):
        r = np.fft.irfft(np.conj(self._pf) * np.fft.rfft(y, self._nfft), self._nfft)
        return r[:self.samples]

    def apply(self, z):
        """``G z`` for ``z`` of shape (N - delay,)."""
        full = np.zeros(self.samples)
        full[self.delay:] = z
        return z + self.learning_gain * self._p(full[self.index])[self.delay:]

    def apply_transpose(self, y):
        """``Gᵀ y``."""
        full = np.zeros(self.samples)
        full[self.delay:] = y
        back = np.bincount(self.index, weights=self._pt(full), minlength=self.samples)
        return y + self.learning_gain * back[self.delay:]

    @property
    def size(self) -> int:
        return self.samples - self.delay

    def matrix(self) -> np.ndarray:
        """``G`` as a dense matrix, shape (N - delay, N - delay) (for small trials and tests)."""
        n = self.samples
        p = np.zeros((n, n))
        for j in range(n):
            p[j:, j] = self.markov[:n - j]
        s = np.zeros((n, n))
        s[np.arange(n), self.index] = 1.0
        g = np.eye(n) + self.learning_gain * p @ s
        return g[self.delay:, self.delay:]

    def is_lower_triangular(self) -> bool:
        """``G`` is lower triangular when the lead does not exceed the delay."""
        return self.lead <= self.delay

    def diagonal(self) -> np.ndarray:
        """Diagonal of ``G``: ``1 + βk1 Σ_{i: index[i] = r} P[r, i]`` for ``r >= delay``."""
        n = self.samples
        offsets = self.index - np.arange(n)           # r - i >= 0 for every i
        d = np.bincount(self.index, weights=self.markov[offsets], minlength=n)
        return 1.0 + self.learning_gain * d[self.delay:]

    def spectral_radius(self) -> float:
        """``ρ(G)``: the diagonal when ``G`` is triangular (exact), else ARPACK."""
        if self.is_lower_triangular():
            return float(np.max(np.abs(self.diagonal())))
        op = LinearOperator((self.size, self.size), matvec=self.apply, dtype=float)
        vals = eigs(op, k=1, which="LM", return_eigenvectors=False, tol=1e-8, maxiter=5000)
        return float(np.max(np.abs(vals)))

    def power_norms(self, trials: int, tol: float = 1e-5, max_iter: int = 60,
                    stop_below_one: bool = False) -> np.ndarray:
        """``||G^k||_2`` for ``k = 1 .. trials`` (power iteration on ``(G^k)ᵀ G^k``, warm-started;
        with ``stop_below_one`` only ``||G||`` when it is < 1, see :func:`_power_norms`)."""
        return _power_norms(self.apply, self.apply_transpose, self.size, trials, tol, max_iter,
                            stop_below_one)


def markov_blocks(system: ct.StateSpace, samples: int) -> np.ndarray:
    """``[D, CB, CAB, ...]`` of a square discrete MIMO system, shape (N, p, p)."""
    resp = ct.impulse_response(system, T=np.arange(samples) * system.dt, squeeze=False)
    out = np.asarray(resp.outputs, dtype=float) * system.dt        # (p, m, N)
    return np.moveaxis(out, -1, 0)


def _power_norms(apply, apply_t, shape, trials: int, tol: float, max_iter: int,
                 stop_below_one: bool = False) -> np.ndarray:
    """``||G^k||_2``, ``k = 1 .. trials``, by power iteration on ``(G^k)ᵀ G^k`` (warm-started).

    With ``stop_below_one`` only ``||G||`` is computed when it is < 1 (then
    ``||G^k|| <= ||G||^k < 1`` for every k: no transient growth), shape (1,).
    """
    rng = np.random.default_rng(0)
    v = rng.standard_normal(shape)
    v /= np.linalg.norm(v)
    norms = np.empty(trials)
    for k in range(1, trials + 1):
        if stop_below_one and k == 2 and norms[0] < 1.0:
            return norms[:1]
        sigma = 0.0
        for _ in range(max_iter):
            u = v
            for _ in range(k):
                u = apply(u)
            new = float(np.linalg.norm(u))
            for _ in range(k):
                u = apply_t(u)
            v = u / np.linalg.norm(u)
            if abs(new - sigma) <= tol * new:
                sigma = new
                break
            sigma = new
        norms[k - 1] = sigma
    return norms


class _LiftedMap:
    """Shared by the multivariable lifted maps: ``G = I + P Λ S`` on ``z[delay:]``, shape (N - delay, p).

    Subclasses provide ``_p(u)`` (``P u`` for ``u`` of shape (N, p)), ``_pt(y)`` (``Pᵀ y``) and
    ``_diagonal_blocks()`` (the p x p blocks ``∂z[r]/∂m[r - delay]``, shape (N, p, p), for
    ``r >= delay``; the others unused).
    """

    samples: int
    channels: int
    delay: int
    lead: int

    def _setup(self, learning_gain, lead: int, delay: int):
        self.gain = np.asarray(learning_gain, dtype=float).reshape(-1)
        self.lead, self.delay = int(lead), int(delay)
        self.index = lead_indices(self.samples, self.lead)

    @property
    def shape(self) -> tuple:
        return (self.samples - self.delay, self.channels)

    def apply(self, z):
        """``G z`` for ``z`` of shape (N - delay, p): the next trial's ``z[delay:]``."""
        full = np.zeros((self.samples, self.channels))
        full[self.delay:] = z
        return z + self._p(self.gain * full[self.index])[self.delay:]

    def apply_transpose(self, y):
        """``Gᵀ y``."""
        full = np.zeros((self.samples, self.channels))
        full[self.delay:] = y
        back = self._pt(full)
        out = np.empty_like(full)
        for c in range(self.channels):                 # Sᵀ: scatter-add onto the lead indices
            out[:, c] = np.bincount(self.index, weights=back[:, c], minlength=self.samples)
        return y + self.gain * out[self.delay:]

    def predict(self, z):
        """The next trial's ``z`` (shape (N, p)) from this trial's: ``z[:delay]`` is kept."""
        z = np.asarray(z, dtype=float)
        out = z.copy()
        out[self.delay:] = self.apply(z[self.delay:])
        return out

    def spectral_radius(self) -> float:
        """``ρ(G)``: from the diagonal blocks when ``G`` is block lower triangular, else ARPACK."""
        if self.lead < self.delay:
            return 1.0
        if self.lead == self.delay:
            blocks = self._diagonal_blocks()[self.delay:]
            g = np.eye(self.channels) + blocks * self.gain[None, None, :]
            # the last sample's m reaches no z of the trial; its block is still ∂z[N-1]/∂m[N-2]
            return float(np.max(np.abs(np.linalg.eigvals(g))))
        n = int(np.prod(self.shape))
        op = LinearOperator((n, n), matvec=lambda v: self.apply(v.reshape(self.shape)).ravel(),
                            dtype=float)
        vals = eigs(op, k=1, which="LM", return_eigenvectors=False, tol=1e-8, maxiter=5000)
        return float(np.max(np.abs(vals)))

    def power_norms(self, trials: int, tol: float = 1e-5, max_iter: int = 60,
                    stop_below_one: bool = False) -> np.ndarray:
        """``||G^k||_2`` for ``k = 1 .. trials`` (see :func:`_power_norms`)."""
        return _power_norms(self.apply, self.apply_transpose, self.shape, trials, tol, max_iter,
                            stop_below_one)


class LiftedLearningMIMO(_LiftedMap):
    """Time-invariant multivariable lifted map: ``P`` block lower-triangular Toeplitz.

    Parameters
    ----------
    markov : ndarray, shape (N, p, p)
        Markov blocks of ``P`` (:func:`markov_blocks`).
    learning_gain : array_like, shape (p,)
        ``βk1`` per joint (``Λ``).
    lead, delay : int
        As in :class:`LiftedLearning`.
    """

    def __init__(self, markov, learning_gain, lead: int, delay: int):
        self.markov = np.asarray(markov, dtype=float)
        self.samples, self.channels = self.markov.shape[0], self.markov.shape[1]
        self._setup(learning_gain, lead, delay)
        self._nfft = 1 << int(math.ceil(math.log2(2 * self.samples)))
        self._pf = np.fft.rfft(self.markov, self._nfft, axis=0)

    def _p(self, u):
        spec = np.einsum("frc,fc->fr", self._pf, np.fft.rfft(u, self._nfft, axis=0))
        return np.fft.irfft(spec, self._nfft, axis=0)[:self.samples]

    def _pt(self, y):
        # (Pᵀ y)[i] = Σ_{r>=i} H[r-i]ᵀ y[r]: correlation, by FFT
        spec = np.einsum("frc,fr->fc", np.conj(self._pf), np.fft.rfft(y, self._nfft, axis=0))
        return np.fft.irfft(spec, self._nfft, axis=0)[:self.samples]

    def _diagonal_blocks(self):
        return np.broadcast_to(self.markov[self.delay], (self.samples, self.channels, self.channels))


class TimeVaryingLearning(_LiftedMap):
    """The lifted learning map of the linear time-varying loop along the reference.

    State ``x = [δq, δq̇, y]`` (plus the held torque under the Jacobi master), per sample
    ``x[j+1] = A_j x[j] + B_j m[j]``, ``z[j] = C x[j]`` with the diagonal law (13) and
    compensator (16) closed around the sampled plant of :func:`time_varying_linearization`.
    ``P`` is applied by running that recursion (and its adjoint backwards): O(N) per product.

    Parameters
    ----------
    scenario : Scenario
        A SCARA scenario (for other loops: :meth:`from_matrices`).
    lin : dict
        From :func:`time_varying_linearization`.
    """

    def __init__(self, scenario: Scenario, lin: dict):
        g = scenario.gains
        h = scenario.grid.step_size
        jacobi = scenario.master == "jacobi"
        lp, lv, lr = compensator_gains(scenario.target, g)
        phi, gamma = compensator_discretization(g.alpha, h)
        nx = 12 if jacobi else 9
        c = np.zeros((3, nx))
        c[:, :3], c[:, 3:6], c[:, 6:9] = -np.diag(g.a), -np.eye(3), np.eye(3)
        ad, bd, fs = lin["Ad"], lin["Bd"], lin["force"]
        n = scenario.grid.samples
        a = np.zeros((n, nx, nx))
        comp_in = np.zeros((n, 3, 6))
        comp_in[:, :, :3] = -np.diag(lp)
        comp_in[:, :, 3:] = -np.diag(lv)
        comp_in[:, 0, :] += lr[0] * fs                 # the measured force enters joint 1's y
        a[:, 6:9, :6] = gamma[None, :, None] * comp_in
        a[:, 6:9, 6:9] = np.diag(phi)
        b = np.zeros((n, nx, 3))
        k1c = g.k1[:, None] * c                        # T = k1 z + m
        if jacobi:                                     # the plant holds T_{j-1}
            a[:, :6, :6] = ad
            a[:, :6, 9:] = bd
            a[:, 9:, :] = k1c
            b[:, 9:, :] = np.eye(3)
        else:
            a[:, :6, :6] = ad
            a[:, :6, :] += bd @ k1c
            b[:, :6, :] = bd
        self._assemble(a, b, c, g.learning_gain, g.lead, 2 if jacobi else 1)

    @classmethod
    def from_matrices(cls, A, B, C, learning_gain, lead: int, delay: int = 1,
                      chunk: int = 64, reuse=None) -> "TimeVaryingLearning":
        """The lifted map of the closed loop ``x[j+1] = A_j x[j] + B_j m[j]``, ``z[j] = C x[j]``.

        Parameters
        ----------
        A : ndarray, shape (N, nx, nx)
            The sampled closed loop (plant, law (13), compensator (16)) at every sample.
        B : ndarray, shape (N, nx, p)
            How the feedforward ``m[j]`` enters.
        C : ndarray, shape (p, nx)
            ``z = C x`` (15).
        learning_gain : array_like, shape (p,)
            ``βk1`` per axis (14).
        lead : int
            The update's lead ``L``.
        delay : int
            Samples from ``m[j]`` to the first ``z`` it moves (1 under Gauss-Seidel, 2 under
            Jacobi).
        chunk : int
            Samples per chunk of the products (:meth:`_build_chunks`).
        reuse : (TimeVaryingLearning, ndarray of bool (N,)), optional
            A model with the same ``C`` and ``chunk`` and the samples where its ``A_j``,
            ``B_j`` are these: its chunks of such samples only are taken over.
        """
        model = cls.__new__(cls)
        model._assemble(np.asarray(A, dtype=float), np.asarray(B, dtype=float),
                        np.asarray(C, dtype=float), learning_gain, lead, delay, chunk, reuse)
        return model

    def _assemble(self, a, b, c, learning_gain, lead, delay, chunk=64, reuse=None):
        n, nx = a.shape[0], a.shape[1]
        if a.shape != (n, nx, nx) or b.shape[:2] != (n, nx) or c.shape != (b.shape[2], nx):
            raise ValueError(f"A (N, nx, nx), B (N, nx, p), C (p, nx) expected, got "
                             f"{a.shape}, {b.shape}, {c.shape}")
        self.samples, self.channels = n, c.shape[0]
        self._setup(learning_gain, lead, delay)
        self.A, self.B, self.C = a, b, c
        self._at = np.ascontiguousarray(np.swapaxes(a, 1, 2))
        self._chunks = self._build_chunks(chunk, reuse)

    def _build_chunks(self, length: int, reuse=None) -> list:
        """Per chunk of ``length`` samples: ``z_c = O x_c + T u_c``, ``x_{c+1} = Φ x_c + R u_c``.

        Exact (the same recursion, grouped); a product with ``P`` then costs N/length
        small dense products instead of N Python steps. ``reuse``: see :meth:`from_matrices`.
        """
        a, b, c = self.A, self.B, self.C
        nx, p = a.shape[1], self.channels
        chunks = []
        for k, start in enumerate(range(0, self.samples, length)):
            n = min(length, self.samples - start)
            if reuse is not None and reuse[1][start:start + n].all():
                old = reuse[0]._chunks[k]
                if old[:2] == (start, n) and np.array_equal(reuse[0].C, c):
                    chunks.append(old)
                    continue
            basis = np.zeros((nx, nx + n * p))
            basis[:, :nx] = np.eye(nx)
            rows = np.empty((n, p, nx + n * p))
            for i in range(n):
                rows[i] = c @ basis
                basis = a[start + i] @ basis
                basis[:, nx + i * p:nx + (i + 1) * p] += b[start + i]
            rows = rows.reshape(n * p, nx + n * p)
            chunks.append((start, n, rows[:, :nx].copy(), rows[:, nx:].copy(),
                           basis[:, :nx].copy(), basis[:, nx:].copy()))
        return chunks

    def _p(self, u):
        # the inputs' parts of every chunk at once; only the chunks' start states in turn
        length = self._chunks[0][1]
        count, p = len(self._chunks), self.channels
        if "_stacked" not in self.__dict__:
            self._stacked = self._stack_chunks(length)
        obs, toe, phi, reach = self._stacked
        padded = np.zeros((count * length, p))
        padded[:self.samples] = u
        uc = padded.reshape(count, length * p)
        ys = np.matmul(toe, uc[:, :, None])[:, :, 0]
        pushed = np.matmul(reach, uc[:, :, None])[:, :, 0]
        starts = np.empty((count, self.A.shape[1]))
        x = np.zeros(self.A.shape[1])
        for c in range(count):
            starts[c] = x
            x = phi[c] @ x + pushed[c]
        ys += np.matmul(obs, starts[:, :, None])[:, :, 0]
        return ys.reshape(count * length, p)[:self.samples]

    def _stack_chunks(self, length: int):
        """The chunks' matrices stacked, the last one padded with zeros to ``length``."""
        count, p, nx = len(self._chunks), self.channels, self.A.shape[1]
        obs = np.zeros((count, length * p, nx))
        toe = np.zeros((count, length * p, length * p))
        phi = np.zeros((count, nx, nx))
        reach = np.zeros((count, nx, length * p))
        for c, (_, n, o, t, f, r) in enumerate(self._chunks):
            obs[c, :n * p], toe[c, :n * p, :n * p], phi[c], reach[c, :, :n * p] = o, t, f, r
        return obs, toe, phi, reach

    def _pt(self, y):
        out = np.empty((self.samples, self.channels))
        lam = np.zeros(self.A.shape[1])
        for start, n, obs, toe, phi, reach in reversed(self._chunks):
            yc = y[start:start + n].ravel()
            out[start:start + n] = (toe.T @ yc + reach.T @ lam).reshape(n, self.channels)
            lam = obs.T @ yc + phi.T @ lam
        return out

    def _p_stepwise(self, u):
        """``P u`` sample by sample (the reference for the chunked product)."""
        bu = np.einsum("jik,jk->ji", self.B, u)
        a = self.A
        x = np.zeros(a.shape[1])
        xs = np.empty((self.samples, a.shape[1]))
        for j in range(self.samples):
            xs[j] = x
            x = a[j] @ x + bu[j]
        return xs @ self.C.T

    def _pt_stepwise(self, y):
        """``Pᵀ y`` by the adjoint recursion, sample by sample."""
        cy = y @ self.C                                # (N, nx): Cᵀ y[j]
        at = self._at
        mu = np.zeros(at.shape[1])
        out = np.zeros((self.samples, self.channels))
        for s in range(self.samples - 1, 0, -1):
            mu = cy[s] + at[s] @ mu                    # μ_s = Cᵀ y_s + A_sᵀ μ_{s+1}
            out[s - 1] = self.B[s - 1].T @ mu          # (Pᵀ y)_{s-1} = B_{s-1}ᵀ μ_s
        return out

    def _diagonal_blocks(self):
        # ∂z[r]/∂m[r - d] = C A_{r-1} ... A_{r-d+1} B_{r-d}
        d = self.delay
        n = self.samples
        blocks = np.zeros((n, self.channels, self.channels))
        prod = self.B[:n - d]
        for s in range(1, d):
            prod = self.A[s:n - d + s] @ prod
        blocks[d:] = self.C[None] @ prod
        return blocks

    def restricted(self, joints):
        """The map on ``joints`` only (others' ``z`` and ``m`` held at 0)."""
        return _Restricted(self, tuple(joints))


class _Restricted(_LiftedMap):
    def __init__(self, parent: _LiftedMap, joints):
        self.parent, self.joints = parent, list(joints)
        self.samples, self.channels = parent.samples, len(self.joints)
        self._setup(parent.gain[self.joints], parent.lead, parent.delay)

    def _embed(self, u):
        full = np.zeros((u.shape[0], self.parent.channels))
        full[:, self.joints] = u
        return full

    def _p(self, u):
        return self.parent._p(self._embed(u))[:, self.joints]

    def _pt(self, y):
        return self.parent._pt(self._embed(y))[:, self.joints]

    def _diagonal_blocks(self):
        return self.parent._diagonal_blocks()[:, self.joints][:, :, self.joints]


def time_varying_model(scenario: Scenario, mode: Mode, coulomb: str = "ignore",
                       stride: int = 1) -> TimeVaryingLearning:
    """:class:`TimeVaryingLearning` of ``scenario`` in ``mode`` (see :func:`time_varying_linearization`)."""
    return TimeVaryingLearning(scenario, time_varying_linearization(scenario, mode, coulomb, stride))


# -- a certified upper bound of ||G|| (time-invariant loops) ------------------------------
def toeplitz_norm_bound(markov, learning_gain, lead: int, delay: int,
                        tolerance: float | None = None, max_points: int = 1 << 24) -> dict:
    """An upper bound of ``||G||₂`` of the lifted map of a time-invariant loop.

    With Markov blocks ``H_k`` of ``P`` (``H_k = 0`` for ``k < delay``), ``Λ`` and the lead
    ``λ``, ``G = I + P Λ S`` on ``z[delay:]`` is ``G[r, c] = δ_rc I + H_{r - c + λ} Λ``, plus,
    when ``λ > delay``, the clamp of the last samples of ``S`` onto the trial's last sample
    (:func:`lic_controller.learning.lead_indices`: a matrix ``E`` in the last block column).
    Without ``E``, ``G`` is the ``(N - delay)``-section of the block Toeplitz operator with
    the trigonometric polynomial symbol ``a(θ) = I + Σ_n H_{n+λ} Λ e^{jnθ}``; a finite section
    is a compression of multiplication by ``a``, so ``||G||₂ <= max_θ σ_max(a(θ))`` (Böttcher
    & Silbermann, *Introduction to Large Truncated Toeplitz Matrices*, 1999, ch. 1). ``a`` is
    evaluated exactly on ``M`` points by an FFT; between them ``σ_max(a)`` moves by at most
    ``K |Δθ|`` with ``K = Σ |n| ||H_{n+λ} Λ||₂``, so

        ||G||₂ <= max_i σ_max(a(θ_i)) + K π / M + ||E||₂.

    ``M`` is a power of two (2**16 .. ``max_points``) with ``K π / M`` below ``tolerance``
    (default: a tenth of the distance of the coarse maximum to 1, so that the verdict
    "bound < 1" costs little away from 1).

    Parameters
    ----------
    markov : ndarray, shape (N,) or (N, p, p)
        Markov parameters (blocks) of ``P`` (``m`` [N, N m] to ``z``).
    learning_gain : float or array_like, shape (p,)
        ``βk1``.
    lead, delay : int

    Returns
    -------
    dict
        ``bound`` (the upper bound), ``grid_max`` (``max_i σ_max(a(θ_i))``, a lower bound of
        the symbol's sup), ``grid_term``, ``clamp_term``, ``points``, ``method`` (a sentence).
    """
    h = np.asarray(markov, dtype=float)
    h = h[:, None, None] if h.ndim == 1 else h
    n, p, _ = h.shape
    if lead < delay:
        return {"bound": math.inf, "grid_max": math.inf, "grid_term": 0.0, "clamp_term": 0.0,
                "points": 0, "method": f"lead {lead} < delay {delay}: G has unit eigenvalues"}
    lam = np.broadcast_to(np.asarray(learning_gain, dtype=float).reshape(-1), (p,))
    size = n - delay
    ms = np.arange(-(size - 1), size)          # the coefficients the section uses
    ks = ms + lead
    coef = np.zeros((ms.size, p, p))
    valid = (ks >= delay) & (ks < n)
    coef[valid] = h[ks[valid]] * lam[None, None, :]
    coef[ms == 0] += np.eye(p)
    norms = np.linalg.norm(coef, ord=2, axis=(1, 2)) if p > 1 else np.abs(coef[:, 0, 0])
    lipschitz = float(np.sum(np.abs(ms) * np.where(ms == 0, 0.0, norms)))

    def evaluate(points):
        placed = np.zeros((points, p, p), dtype=complex)
        np.add.at(placed, ms % points, coef)
        values = np.fft.ifft(placed, axis=0) * points        # a(2π i / M)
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
    clamp = 0.0
    if lead > delay:      # S also maps m[N-1-λ .. N-1] onto z[N-1]: the Toeplitz part has one
        col = np.zeros((size, p, p))
        for r in range(delay, n):
            for i in range(n - lead, n):
                k = r - i
                if delay <= k < n:
                    col[r - delay] += h[k] * lam[None, :]
        clamp = float(np.linalg.norm(col.reshape(size * p, p), 2))
    bound = grid_max + grid_term + clamp
    return {"bound": bound, "grid_max": grid_max, "grid_term": grid_term, "clamp_term": clamp,
            "points": points,
            "method": (f"upper bound: sup of the Toeplitz symbol on {points} points (FFT) "
                       f"+ Lipschitz term {grid_term:.2g}"
                       + (f" + lead clamp {clamp:.2g}" if clamp else ""))}


# -- the repeating part with the Q-filter: the lifted update over one trial ---------------
class LiftedTrial:
    """``z = P m + d``, ``w = W m + d_w`` over one trial from the Markov blocks of a
    :class:`~lic.analysis.systems.SampledLoop` (products by FFT)."""

    def __init__(self, loop, samples: int):
        self.samples, self.p = samples, loop.p
        self.nfft = 1 << int(math.ceil(math.log2(2 * samples)))
        self.pf = np.fft.rfft(loop.markov(samples, "z", "m"), self.nfft, axis=0)
        self.wf = np.fft.rfft(loop.markov(samples, "w", "m"), self.nfft, axis=0)

    def _apply(self, spec, u):
        out = np.einsum("frc,fc->fr", spec, np.fft.rfft(u, self.nfft, axis=0))
        return np.fft.irfft(out, self.nfft, axis=0)[:self.samples]

    def z(self, m):
        """``P m`` for ``m`` of shape (N, p)."""
        return self._apply(self.pf, m)

    def w(self, m):
        """``W m``."""
        return self._apply(self.wf, m)


def converged_error(lifted, d, learning_gain, lead: int, q_filter=None,
                    trials: int = 400, tol: float = 1e-10, initial=None) -> dict:
    """The ``z`` learning leaves: ``m_{k+1} = Q(m_k + Λ (P m_k + d)[· + λ])`` iterated on
    the linear lifted model until it settles (the core's Q-filter, edges included).

    In the long-trial limit ``z_∞ = (I - Q(I - LG))⁻¹(I - Q) d`` (SISO form, ``G = -P``,
    ``L = Λ`` with the lead): without Q it is 0 where learning converges.

    Parameters
    ----------
    lifted : LiftedTrial or TrialModel
        ``P``: anything with ``samples`` (N) and ``z(m)`` (``P m`` for ``m`` of shape (N, p)).
    d : ndarray, shape (N, p)
        ``z`` of trial 0 (``m = 0``), the repeating disturbance [m/s, rad/s].
    learning_gain : array_like, shape (p,)
        ``Λ = βk1`` per joint.
    lead : int
        ``λ`` [samples] (the core's :func:`~lic_controller.learning.lead_indices`).
    q_filter : object with ``apply(m)``, optional
        The Q-filter over the trial (None: the paper's (14)).
    trials, tol : int, float
        Stop when the next update would change ``m`` by less than ``tol (1 + max|m|)``
        (settled: without Q then ``|Λ z[j]| < tol (1 + max|m|)`` on every sample the
        feedforward reaches), or after ``trials`` updates, or when the change grows past
        1e6 (1 + its first value): not settled.
    initial : ndarray, shape (N, p), optional
        ``m`` to start from (default 0: trial 0).

    Returns
    -------
    dict
        ``z`` (N, p) (the error of ``m``), ``rms_z`` (p,), ``m``, ``trials`` (updates
        applied), ``settled``.
    """
    idx = lead_indices(lifted.samples, lead)
    lam = np.asarray(learning_gain, dtype=float)
    d = np.asarray(d, dtype=float)
    m = np.zeros_like(d) if initial is None else np.array(initial, dtype=float)
    settled, first, applied = False, None, 0
    z = lifted.z(m) + d
    while applied < trials:
        new = m + lam * z[idx]
        if q_filter is not None:
            new = q_filter.apply(new)
        change = float(np.max(np.abs(new - m)))
        first = change if first is None else first
        if change < tol * (1.0 + float(np.max(np.abs(m)))):
            settled = True            # m is a fixed point to tol: keep it, z is its error
            break
        if not np.isfinite(change) or change > 1e6 * (1.0 + first):
            break
        m, applied = new, applied + 1
        z = lifted.z(m) + d
    return {"z": z, "rms_z": np.sqrt(np.mean(z ** 2, axis=0)), "m": m, "trials": applied,
            "settled": settled}
