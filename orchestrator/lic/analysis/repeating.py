"""The repeating error and what learning with the Q-filter leaves of it: the converged error.

Trial 0 runs without feedforward (``m_0 = 0``). What repeats from trial to trial is the
feedforward the loop lacks, ``m*``: the torque with which the plant follows the trajectory
``X*`` that the target impedance (28) prescribes with the plane -- ``w ≡ 0`` of (9), so
``z ≡ 0`` by (18) (:func:`target_trajectory`, :func:`ideal_feedforward`). About ``X*``, per
joint group (:data:`~lic.analysis.linearize.GROUPS`) the sampled loop with the scenario's
sensor chain (noise-free) is ``z = P (m − m*)``, ``w = W (m − m*)`` over the trial; the
repeating disturbance of trial 0 is ``d = −P m*``, and the update
``m_{k+1} = Q(m_k + Λ z_k[· + λ])`` settles at (long-trial SISO form, ``G = −P``,
``L = βk1`` with the lead)

    z_∞ = (I − Q(I − LG))⁻¹ (I − Q) d,      w_∞ = W (m_∞ − m*),

which :func:`~lic.analysis.lifted.converged_error` reaches by iterating the lifted update
with the core's Q-filter over the finite trial (its edges included). Without Q it is 0
where learning converges; with Q it is what the low-pass takes out of ``m*`` and the loop
does not correct.

The lifted model is time-varying (:class:`TrialModel`): the loops of
:func:`~lic.analysis.systems.sampled_loop` linearised about the reference at the middle of
:data:`SEGMENTS` equal parts of the trial, with the smooth Coulomb friction's slope (its
slope near rest dominates z1's damping), in contact on the samples where the tool is below
the plane. The plane is piecewise linear: the samples in contact are those of the
*converged* trajectory ``X* + δx``, not of ``X*`` (a Q-filtered feedforward lets the tool
reach the plane earlier), so the contact set is iterated until it repeats, with the force
``K_s (X_s − X*) − F(X*)`` that the switch adds as an input (:func:`converged_repeating_error`).
Without Q, where learning contracts, the fixed point of (14) is known and taken instead of
the iteration (:func:`_without_q`).

Measurement noise, a force-sensor bias and the plane height's variation are not here: they
are :func:`~lic.analysis.noise.predicted_floor`'s.
"""
from __future__ import annotations

import numpy as np

from lic_controller.qfilter import QFilter, default_padlen, sos_steady_state
from scara_plant.dynamics import contact_force

from ..scenario import Scenario
from .lifted import TimeVaryingLearning, converged_error
from .linearize import CONTACT_JOINT, GROUPS, JOINTS, Mode, coupled_linearization, reference_torque
from .systems import sampled_loop

SEGMENTS = 18
"""Equal parts of the trial, each with the loop linearised at its middle (:class:`TrialModel`)."""

CONTACT_PASSES = 8
"""The most passes of the contact set's iteration (:func:`converged_repeating_error`)."""

SUBSTEPS = 2
"""Runge-Kutta steps per sample of :func:`target_trajectory`."""


def target_trajectory(scenario: Scenario):
    """``X*, Ẋ*, Ẍ*`` on the sample grid, each (N, 3): the reference (33) with the target
    impedance's answer to the plane.

    On the contact joint ``M_m ë + C_m ė + K_m e + F(X_d − e, Ẋ_d − ė) = 0`` (``w = 0`` of
    (9), ``F`` the plane (6) of the plant core at its nominal height ``X_s``), from
    ``e(0) = ė(0) = 0``, by classical Runge-Kutta with :data:`SUBSTEPS` steps per sample;
    ``e ≡ 0`` on the other joints (no force acts on them).
    """
    h, n = scenario.grid.step_size, scenario.grid.samples
    xd, vd, ad = scenario.trajectory.sample(scenario.grid.times())
    env = scenario.environment
    if env.contact_stiffness <= 0.0:
        return xd, vd, ad
    j = CONTACT_JOINT
    mm, cm, km = (float(v[j]) for v in (scenario.target.inertia, scenario.target.damping,
                                        scenario.target.stiffness))
    dt = h / SUBSTEPS
    stages = np.arange(n)[:, None] * h + np.arange(2 * SUBSTEPS + 1)[None, :] * (dt / 2)
    sx, sv, _ = scenario.trajectory.sample(stages.ravel())
    sx, sv = (v[:, j].reshape(stages.shape).tolist() for v in (sx, sv))

    def accel(k, s, e, ed):        # ë at stage s (half steps) of sample k
        return (-contact_force(env, sx[k][s] - e, sv[k][s] - ed) - cm * ed - km * e) / mm

    e, ed = 0.0, 0.0
    out = np.empty((n, 3))
    for k in range(n):
        out[k] = e, ed, accel(k, 0, e, ed)
        for i in range(SUBSTEPS):
            s = 2 * i
            a1 = accel(k, s, e, ed)
            e2, v2 = e + dt / 2 * ed, ed + dt / 2 * a1
            a2 = accel(k, s + 1, e2, v2)
            e3, v3 = e + dt / 2 * v2, ed + dt / 2 * a2
            a3 = accel(k, s + 1, e3, v3)
            e4, v4 = e + dt * v3, ed + dt * a3
            a4 = accel(k, s + 2, e4, v4)
            e, ed = (e + dt / 6 * (ed + 2 * v2 + 2 * v3 + v4),
                     ed + dt / 6 * (a1 + 2 * a2 + 2 * a3 + a4))
    x, v, a = xd.copy(), vd.copy(), ad.copy()
    x[:, j] -= out[:, 0]
    v[:, j] -= out[:, 1]
    a[:, j] -= out[:, 2]
    return x, v, a


def ideal_feedforward(scenario: Scenario, trajectory=None) -> np.ndarray:
    """``m*`` (N, 3) [N, N m]: the plant core's inverse dynamics (with its friction and the
    plane) along :func:`target_trajectory` -- the feedforward for which ``z ≡ 0``."""
    x, v, a = target_trajectory(scenario) if trajectory is None else trajectory
    robot, env = scenario.robot, scenario.environment
    return np.array([reference_torque(robot, env, x[k], v[k], a[k]) for k in range(x.shape[0])])


class TrialModel:
    """One joint group's sampled loop along the trial, linear and time-varying.

    ``s[j+1] = A_j s[j] + B_j m[j] + b_j f[j]``, ``z[j] = C s[j]``,
    ``w[j] = C_w,j s[j] + D_w,j m[j] + d_w,j f[j]``: on each of ``segments`` equal parts of
    the trial the loop of :func:`~lic.analysis.systems.sampled_loop` linearised about the
    reference at the part's middle, in contact (the scenario's ``K_s``) on the samples of
    ``contact``; ``f`` is a force [N] on the contact joint added to the plane's (on its
    acceleration and on the force the sensor measures, held over the sample).

    Parameters
    ----------
    scenario : Scenario
    joints : tuple of int
        The group (:data:`~lic.analysis.linearize.GROUPS`).
    contact : ndarray of bool, shape (N,)
        The samples in contact (used only when ``joints`` holds the contact joint).
    coulomb : {"slope", "ignore"}
        The smooth Coulomb friction in the linearisation.
    segments : int
        Parts of the trial with one linearisation each.
    cache : dict, optional
        Loops already made (shared by the passes of :func:`converged_repeating_error`).
    previous : TrialModel, optional
        The same group's model on another contact set: its products' chunks where no
        sample's loop changed are taken over.
    """

    def __init__(self, scenario: Scenario, joints, contact, coulomb: str = "slope",
                 segments: int = SEGMENTS, cache: dict | None = None,
                 previous: "TrialModel | None" = None):
        s = scenario
        n, idx = s.grid.samples, tuple(joints)
        self.samples, self.joints, self.p = n, idx, len(idx)
        touches = CONTACT_JOINT in idx and s.environment.contact_stiffness > 0.0
        contact = np.asarray(contact, dtype=bool) & touches
        part = np.minimum(np.arange(n) * segments // n, segments - 1)
        middles = (np.arange(segments) + 0.5) * s.grid.duration / segments
        cache = {} if cache is None else cache
        code = part * 2 + contact                       # (part, in contact) per sample
        keys, which = np.unique(code, return_inverse=True)
        keys = [(int(c) // 2, bool(c % 2)) for c in keys]
        loops = {k: self._loop(s, idx, middles[k[0]], k[1], coulomb, cache) for k in keys}
        first = loops[keys[0]]
        zr, wr, mc = first.block("out", "z"), first.block("out", "w"), first.block("in", "m")
        fc = first.block("in", "x_s").start          # the force input (0 without the contact joint)
        stack = [loops[k] for k in keys]
        self.A = np.stack([lp.A for lp in stack])[which]
        self.B = np.stack([lp.B[:, mc] for lp in stack])[which]
        self.C = first.C[zr]
        self.Cw = np.stack([lp.C[wr] for lp in stack])[which]
        self.Dw = np.stack([lp.D[wr, mc] for lp in stack])[which]
        self.b = np.stack([lp.B[:, fc] for lp in stack])[which]
        self.dw = np.stack([lp.D[wr, fc] for lp in stack])[which]
        if any(np.any(lp.C[zr] != self.C) or np.any(lp.D[zr, mc]) for lp in stack):
            raise ValueError("z = C s with one C and no feedthrough from m expected")
        self.gain = np.asarray(s.gains.learning_gain, dtype=float)[list(idx)]
        self.lead, self.delay, self.code = int(s.gains.lead), first.delay, code
        self._previous = previous

    @property
    def lifted(self) -> TimeVaryingLearning:
        """The products with ``P`` (made on first use, with ``previous``' unchanged chunks)."""
        if "_lifted" not in self.__dict__:
            old = self._previous
            reuse = None if old is None or "_lifted" not in old.__dict__ else \
                (old._lifted, old.code == self.code)
            self._lifted = TimeVaryingLearning.from_matrices(
                self.A, self.B, self.C, self.gain, self.lead, self.delay, reuse=reuse)
            self._previous = None
        return self._lifted

    def spectral_radius(self) -> float:
        """``ρ(G)`` of the update (14) without Q, ``G = I + P Λ S`` on ``z[delay:]``: lower
        triangular when the lead equals the delay, so the largest modulus of the eigenvalues
        of its diagonal blocks ``I + C A_{r-1} ... A_{r-d+1} B_{r-d} Λ`` (exact); else
        ARPACK on the products."""
        if self.lead != self.delay:
            return self.lifted.spectral_radius()
        d, n = self.delay, self.samples
        prod = self.B[:n - d]
        for k in range(1, d):
            prod = self.A[k:n - d + k] @ prod
        blocks = np.eye(self.p)[None] + (self.C[None] @ prod) * self.gain[None, None, :]
        return float(np.max(np.abs(np.linalg.eigvals(blocks))))

    @staticmethod
    def _loop(s: Scenario, idx, t: float, touching: bool, coulomb: str, cache: dict):
        key = (idx, round(float(t), 12), bool(touching), coulomb)
        if key not in cache:
            ks = s.environment.contact_stiffness
            mode = Mode("contact", ks) if touching else Mode("free", 0.0)
            lin = coupled_linearization(s, mode, idx, t, coulomb)
            extra = None
            if CONTACT_JOINT in idx:     # a force f on the contact joint: ∂q̈/∂f = M⁻¹e_z, ∂F/∂f = 1
                k = idx.index(CONTACT_JOINT)
                extra = {"acceleration": lin["B"][len(idx):, k], "force": 1.0}
            cache[key] = sampled_loop(s, lin, contact_height=extra)
        return cache[key]

    def z(self, m) -> np.ndarray:
        """``P m`` [m/s, rad/s] for ``m`` [N, N m] of shape (N, p), zero initial state (by
        :class:`~lic.analysis.lifted.TimeVaryingLearning`'s chunked products)."""
        return self.lifted._p(np.asarray(m, dtype=float))

    def run(self, m, force=None):
        """``(z, w, s)`` of the loop driven by ``m`` (N, p) [N, N m] and ``force`` (N,) [N],
        step by step from the zero state: ``z`` (N, p) [m/s, rad/s], ``w`` (N, p) [N, N m],
        the states (N, nx) (their first ``p`` entries: ``δx`` of the joints [m, rad])."""
        m = np.asarray(m, dtype=float)
        f = np.zeros(self.samples) if force is None else np.asarray(force, dtype=float)
        drive = np.einsum("jik,jk->ji", self.B, m) + self.b * f[:, None]
        states = np.empty((self.samples, self.A.shape[1]))
        x = np.zeros(self.A.shape[1])
        for j in range(self.samples):
            states[j] = x
            x = self.A[j] @ x + drive[j]
        z = states @ self.C.T
        w = np.einsum("jik,jk->ji", self.Cw, states) + np.einsum("jik,jk->ji", self.Dw, m) \
            + self.dw * f[:, None]
        return z, w, states


class _ForwardBackward:
    """The core's Q-filter (:meth:`lic_controller.qfilter.QFilter.apply`: odd extension,
    each pass from the steady state of its first sample) with the passes in scipy's C
    ``sosfilt`` instead of the core's Python loop -- for the many iterations of
    :func:`~lic.analysis.lifted.converged_error` (the two agree to rounding,
    tests/test_noise_analysis.py)."""

    def __init__(self, q_filter: QFilter):
        self.sections = [None if sos is None else (sos, sos_steady_state(sos), default_padlen(sos))
                         for sos in q_filter.sections]

    def apply(self, m) -> np.ndarray:
        from scipy.signal import sosfilt
        m = np.asarray(m, dtype=float)
        out = m.copy()
        n = m.shape[0]
        if n <= 1:
            return out
        for i, entry in enumerate(self.sections):
            if entry is None:
                continue
            sos, zi, pad = entry
            pad = max(0, min(pad, n - 1))
            x = m[:, i]
            ext = np.concatenate([2.0 * x[0] - x[pad:0:-1], x, 2.0 * x[-1] - x[-2:-pad - 2:-1]])
            y = sosfilt(sos, ext, zi=zi * ext[0])[0]
            y = sosfilt(sos, y[::-1], zi=zi * y[-1])[0][::-1]
            out[:, i] = y[pad:pad + n]
        return out


def _group_q(scenario: Scenario, idx):
    g = scenario.gains
    cut = np.asarray(g.q_cutoff, dtype=float)[list(idx)]
    if not np.any(cut > 0):
        return None
    return _ForwardBackward(QFilter(cut, g.q_order, scenario.grid.step_size))


def converged_repeating_error(scenario: Scenario, coulomb: str = "slope",
                              segments: int = SEGMENTS, tol: float = 1e-8,
                              trials: int = 1000, contracts: dict | None = None) -> dict:
    """The ``z`` and true impedance error (36) that learning with the scenario's Q-filter
    leaves of the repeating part of trial 0, noise-free, per joint (see the module docstring).

    Per joint group: the contact set starts as that of :func:`target_trajectory`; each pass
    builds the :class:`TrialModel` on it, drives it by ``−m*`` and the switch's force
    ``f = K_s (X_s − X*) − F(X*)`` (in contact) or ``−F(X*)`` (not), iterates the update to
    its fixed point (:func:`~lic.analysis.lifted.converged_error`; from ``m = 0``, then from
    the previous pass's ``m``) and takes the samples where ``X* + δx`` is below the plane as
    the next contact set, until it repeats (at most :data:`CONTACT_PASSES` passes).

    Parameters
    ----------
    scenario : Scenario
        A SCARA scenario; its Q-filter (``controller.q_cutoff``, ``q_order``; 0: the paper's
        (14)), gains, sensor chain and plane.
    coulomb : {"slope", "ignore"}
        The smooth Coulomb friction in the loops (default its slope).
    segments : int
        Parts of the trial of :class:`TrialModel`.
    tol, trials : float, int
        The update's stopping rule (:func:`~lic.analysis.lifted.converged_error`): settled
        when the next update would change ``m`` by less than ``tol (1 + max|m|)``; at most
        ``trials`` updates.
    contracts : dict, optional
        Per group (``"z1"``, ``"theta2+theta3"``): whether learning contracts at every
        frequency (``monotonic_bound_q < 1`` at every instant,
        :func:`~lic.analysis.noise.learning_with_q`). A group without Q-filter that does,
        with the lead equal to the delay and ``ρ(G) < 1``, gets the fixed point of (14)
        (:func:`_without_q`) instead of the iteration: the same limit, without the
        hundreds of updates. Default: iterate every group.

    Returns
    -------
    dict
        Per joint, lists [z1, θ2, θ3]: ``rms_z`` [m/s, rad/s] and ``rms_impedance_error``
        [N, N m] over the trial (``inf`` where the update does not settle),
        ``rms_feedforward_change`` (RMS of ``m_∞ − m*``) and ``max_abs_feedforward``
        (``max|m_∞|``) [N, N m]; per group: ``trials`` (updates from ``m = 0`` until settled,
        over all passes; None for the fixed point of :func:`_without_q`), ``contact_passes``,
        ``settled``, ``spectral_radius`` (``ρ(G)`` of :func:`_without_q`, else None);
        ``method``.
    """
    s = scenario
    traj = target_trajectory(s)
    mstar = ideal_feedforward(s, traj)
    plane = _Plane(s, traj)
    keys = ("rms_z", "rms_impedance_error", "rms_feedforward_change", "max_abs_feedforward")
    out = {key: [0.0] * 3 for key in keys}
    out.update({"trials": {}, "contact_passes": {}, "settled": {}, "spectral_radius": {}})
    cache: dict = {}
    for name, idx in GROUPS.items():
        cols = list(idx)
        touch = plane.touches and CONTACT_JOINT in idx

        def model_on(contact, previous=None, idx=idx):
            return TrialModel(s, idx, contact, coulomb, segments, cache, previous)

        model = model_on(plane.below if touch else np.zeros(s.grid.samples, dtype=bool))
        q = _group_q(s, idx)
        exact = q is None and model.lead == model.delay and bool((contracts or {}).get(name))
        res = _without_q(model, mstar[:, cols]) if exact else None
        if res is None or not res["settled"]:
            res = _iterated(model, model_on, mstar[:, cols], q, plane if touch else None, tol,
                          trials)
        settled = res["settled"]
        values = (_rms(res["z"]), _rms(res["w"]), _rms(res["m"] - mstar[:, cols]),
                  np.max(np.abs(res["m"]), axis=0))
        for key, value in zip(keys, values):
            for k, i in enumerate(cols):
                out[key][i] = float(value[k]) if settled else float("inf")
        out["trials"][name], out["contact_passes"][name] = res["trials"], res["passes"]
        out["settled"][name], out["spectral_radius"][name] = settled, res["spectral_radius"]
    out["method"] = (f"the loop linearised along the trial ({segments} parts, Coulomb friction "
                     f"{coulomb}, the sensor chain, no noise) about the target impedance's "
                     f"trajectory with the plane; the lifted update iterated to its fixed point "
                     f"(tol {tol:g}), the contact set iterated; without Q where learning "
                     f"contracts, the fixed point m* of (14) and the exact spectral radius of "
                     f"its lifted map")
    return out


class _Plane:
    """The plane (6) along ``X*``: where it is below the plane, its force ``F(X*)`` and the
    force of the linear contact ``K_s (X_s − X*) − c Ẋ*`` [N], per sample."""

    def __init__(self, scenario: Scenario, trajectory):
        env = scenario.environment
        x, v = trajectory[0][:, CONTACT_JOINT], trajectory[1][:, CONTACT_JOINT]
        self.touches = env.contact_stiffness > 0.0
        self.x, self.height = x, env.contact_height
        self.below = x < env.contact_height
        self.force = np.array([contact_force(env, a, b) for a, b in zip(x.tolist(), v.tolist())])
        self.pressed = env.contact_stiffness * (env.contact_height - x) - env.contact_damping * v

    def switch_force(self, contact) -> np.ndarray:
        """What the linear model on the contact set ``contact`` misses of the plane at ``X*``:
        ``K_s (X_s − X*) − c Ẋ* − F(X*)`` in contact, ``−F(X*)`` out of it, shape (N,) [N]."""
        return np.where(contact, self.pressed - self.force, -self.force)


def _without_q(model: TrialModel, mstar: np.ndarray) -> dict:
    """The paper's (14) with the lead equal to the delay: ``G`` is lower triangular, learning
    converges iff ``ρ(G) < 1`` (its diagonal, exact), and then to ``z = 0`` on every sample
    the feedforward reaches: ``m_∞ = m*`` but on the last ``λ`` samples, which reach no
    ``z`` and get the updates of sample ``N - 1 - λ`` (the lead's clamp,
    :func:`lic_controller.learning.lead_indices`), so ``m_∞ = m*[N - 1 - λ]`` there. The
    plane's switch adds no force (the contact set is ``X*``'s)."""
    rho = model.spectral_radius()
    lam, n = model.lead, model.samples
    m = mstar.copy()
    m[n - lam:] = mstar[n - 1 - lam]
    z, w, _ = model.run(m - mstar)
    return {"z": z, "w": w, "m": m, "settled": bool(rho < 1.0), "trials": None, "passes": 1,
            "spectral_radius": rho}


def _iterated(model: TrialModel, model_on, mstar, q, plane, tol: float, trials: int) -> dict:
    """The passes of :func:`converged_repeating_error`: the update with the Q-filter ``q``
    (None: the paper's (14)) iterated on each contact set (``plane``: None for a group the
    plane does not act on)."""
    m, updates, contact = None, 0, None if plane is None else plane.below
    for passes in range(1, CONTACT_PASSES + 1):
        force = None if plane is None else plane.switch_force(contact)
        d, w, states = model.run(-mstar, force)                # trial 0 of this model
        res = converged_error(model, d, model.gain, model.lead, q, trials=trials - updates,
                              tol=tol, initial=m)             # learning goes on on the new model
        m, updates = res["m"], updates + res["trials"]
        _, wm, sm = model.run(m)                                 # linear: add what m does
        w, states = w + wm, states + sm
        if plane is None or not res["settled"]:
            break
        below = plane.x + states[:, model.joints.index(CONTACT_JOINT)] < plane.height  # X* + δx
        if np.array_equal(below, contact):
            break
        contact = below
        model = model_on(contact, model)
    return {"z": res["z"], "w": w, "m": m, "settled": bool(res["settled"]), "trials": updates,
            "passes": passes, "spectral_radius": None}


def _rms(a) -> np.ndarray:
    return np.sqrt(np.mean(np.square(a), axis=0))


__all__ = ["SEGMENTS", "CONTACT_PASSES", "SUBSTEPS", "target_trajectory", "ideal_feedforward",
           "TrialModel", "converged_repeating_error", "JOINTS"]
