"""Learning analysis with the Q-filter and measurement noise (draft for ``lic.analysis``).

The sampled closed loop of a group of joints (``z1`` alone, or ``θ2+θ3`` coupled through
``M(q)``), linearised about the reference at an instant ``t`` and run exactly as the FMUs
run it (plant ZOH, law (13) with (22), compensator (16) as the core steps it, the sensor
chain of :mod:`sensor_models` -- velocity estimator and force-sensor low-pass -- in the
loop), with inputs

* ``m``: the learned feedforward (14) [N, N m];
* the measurement noises ``n_x`` (position, incl. encoder quantisation), ``n_v`` (velocity),
  ``n_s`` (force sensor, before its low-pass) and ``n_f`` (force, after it);

and outputs ``z`` (15) and the true impedance error ``w`` (36) at the samples (with the
plant's acceleration at ``t_j`` under the torque of sample ``j``).

With ``P = ∂z/∂m``, ``W = ∂w/∂m``, ``N_z = ∂z/∂n``, ``N_w = ∂w/∂n`` (transfer matrices at
``e^{jωh}``), ``Λ = diag(βk1)``, the lead ``λ`` and ``Q`` the zero-phase Q-filter, the update
``m_{k+1} = Q(m_k + Λ z_k[· + λ])`` is, per frequency in the long-trial limit,

    m_{k+1} = A m_k + Q e^{jωhλ} Λ (d + N_z n_k),      A(ω) = Q(ω) (I + e^{jωhλ} Λ P(ω)),

so

* learning contracts at every frequency (monotonically, in the long-trial 2-norm) iff
  ``sup_ω σ_max(A(ω)) < 1`` -- for one joint ``sup |Q (1 - e^{jωhλ} L G)|`` with ``G = -P``
  (:func:`monotonic_bound_q`);
* the repeating disturbance ``d`` (``z`` of trial 0) leaves ``z_∞ = (I - Q(I - LG))⁻¹(I - Q) d``
  (SISO form; :func:`converged_error` iterates the lifted update with the core's QFilter,
  edges included, and gives ``z_∞`` and ``w_∞``);
* noise that is independent from trial to trial settles in ``m`` with the stationary
  covariance ``S_m = A S_m Aᴴ + B S_n Bᴴ``, ``B = Q e^{jωhλ} Λ N_z`` (a Lyapunov equation per
  frequency), and the true impedance error's noise has the spectrum
  ``S_w = W S_m Wᴴ + N_w S_n N_wᴴ`` (the second term is the floor without learning); its
  integral over the band is the predicted noise floor (:func:`noise_floor`).

The model is frozen-time: the loop is linearised at several instants along the reference
(``M(θ3)``, the Coulomb slope, contact on/off) and the noise variances averaged over them
(:func:`predicted_floor`). Encoder quantisation is modelled as white position noise of
variance ``min(r²/12, r |Ẋ_d| h / 2)`` (:func:`noise_variances`); a loop that limit-cycles
between counts (coarse encoders at rest) is outside this model.

numpy and scipy only (python-control is not needed; the plant core's
:func:`~scara_plant.dynamics.accelerations` is differentiated numerically).
"""
from __future__ import annotations

from dataclasses import dataclass, replace
import math

import numpy as np
from scipy.linalg import expm

from lic_controller.law import compensator_discretization, compensator_gains
from lic_controller.learning import lead_indices
from lic_controller.qfilter import QFilter
from scara_plant.dynamics import accelerations, contact_force, inertia_matrix
from scara_plant.parameters import EnvironmentParameters
from sensor_models import SensorParameters
from sensor_models.lowpass import lowpass_coefficient

GROUPS = {"z1": (0,), "theta2+theta3": (1, 2)}
NOISES = ("n_x", "n_v", "n_s", "n_f")


# ---------------------------------------------------------------------------------------
# linearisation of the plant core along the reference
# ---------------------------------------------------------------------------------------
def _robot(robot, coulomb: str):
    if coulomb == "ignore":
        return replace(robot, coulomb_friction=(0.0, 0.0, 0.0))
    if coulomb != "slope":
        raise ValueError(f"coulomb must be 'ignore' or 'slope', got {coulomb!r}")
    return robot


def plant_linearization(setup, t: float, joints, coulomb: str = "slope",
                        contact: bool | None = None) -> dict:
    """``d/dt [δq, δq̇] = A [δq, δq̇] + B δτ`` of ``joints`` about ``X_d(t)`` with the
    inverse-dynamics torque, and the measured force's ``∂F/∂[δq, δq̇]``.

    ``contact``: the plane at the nominal ``X_s`` is touched (default: ``X_d(t)[0] < X_s``).
    """
    robot = _robot(setup.robot, coulomb)
    q, qd, qdd = setup.reference.at(t)
    base = setup.environment
    touching = (q[0] < base.contact_height) if contact is None else contact
    env = EnvironmentParameters(base.contact_stiffness if touching else 0.0,
                                q[0] + 1e-3 if touching else base.contact_height,
                                base.contact_damping if touching else 0.0)
    free = np.array(accelerations(robot, env, list(q), list(qd), [0.0] * 3)[0])
    tau = list(np.array(inertia_matrix(robot, q[2])) @ (np.asarray(qdd) - free))
    point = list(q) + list(qd)
    jac = np.empty((3, 6))
    fjac = np.empty(6)
    for i in range(6):
        d = 1e-7 if i < 3 else 1e-6
        hi, lo = list(point), list(point)
        hi[i] += d
        lo[i] -= d
        ahi, fhi = accelerations(robot, env, hi[:3], hi[3:], tau)
        alo, flo = accelerations(robot, env, lo[:3], lo[3:], tau)
        jac[:, i] = (np.array(ahi) - np.array(alo)) / (2 * d)
        fjac[i] = (fhi - flo) / (2 * d)
    idx = list(joints)
    cols = idx + [3 + i for i in idx]
    p = len(idx)
    a = np.zeros((2 * p, 2 * p))
    a[:p, p:] = np.eye(p)
    a[p:, :] = jac[np.ix_(idx, cols)]
    b = np.vstack([np.zeros((p, p)), np.linalg.inv(inertia_matrix(robot, q[2]))[np.ix_(idx, idx)]])
    force = np.zeros((p, 2 * p))
    if 0 in idx:
        force[idx.index(0)] = fjac[cols]
    return {"A": a, "B": b, "force": force, "joints": tuple(idx), "time": float(t),
            "contact": bool(touching)}


# ---------------------------------------------------------------------------------------
# the sampled closed loop with the sensor chain
# ---------------------------------------------------------------------------------------
@dataclass
class SampledLoop:
    """``s[j+1] = A s[j] + B u[j]``, ``y[j] = C s[j] + D u[j]`` with named input/output blocks.

    Inputs ``m, n_x, n_v, n_s, n_f`` (each ``p`` entries), outputs ``z, w`` (``p`` each).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    p: int
    step_size: float
    delay: int

    def block(self, kind: str, name: str) -> slice:
        names = ("m",) + NOISES if kind == "in" else ("z", "w")
        i = names.index(name)
        return slice(i * self.p, (i + 1) * self.p)

    def response(self, omega, outputs: str, inputs: str) -> np.ndarray:
        """Transfer matrix block at ``e^{jωh}``, shape (len(omega), p, p)."""
        bi, bo = self.block("in", inputs), self.block("out", outputs)
        return self.resolvent(omega)[1][:, bo, bi]

    def resolvent(self, omega):
        """``(ω, C (e^{jωh} I - A)⁻¹ B + D)`` for every input and output, cached per grid."""
        omega = np.asarray(omega, dtype=float)
        key = omega.tobytes()
        cached = getattr(self, "_cache", None)
        if cached is None or cached[0] != key:
            zs = np.exp(1j * omega * self.step_size)
            n = self.A.shape[0]
            lhs = zs[:, None, None] * np.eye(n)[None] - self.A[None]
            h = self.C[None] @ np.linalg.solve(lhs, np.broadcast_to(self.B, (zs.size,) + self.B.shape)) + self.D[None]
            self._cache = cached = (key, h)
        return omega, cached[1]

    def markov(self, samples: int, outputs: str, inputs: str) -> np.ndarray:
        """Unit-pulse response blocks ``[D, CB, CAB, ...]``, shape (samples, p, p)."""
        bi, bo = self.block("in", inputs), self.block("out", outputs)
        out = np.empty((samples, self.p, self.p))
        out[0] = self.D[bo, bi]
        x = self.B[:, bi].copy()
        for k in range(1, samples):
            out[k] = self.C[bo] @ x
            x = self.A @ x
        return out


def sampled_loop(setup, lin: dict, sensors: SensorParameters | None = None,
                 master: str = "gauss-seidel") -> SampledLoop:
    """The loop of ``lin["joints"]`` as the FMUs run it, with the sensor chain of ``sensors``.

    Per sample: the sensors measure ``X̃ = X + n_x``, the velocity ``Ṽ`` (the true one, or the
    low-passed backward difference of ``X̃``) ``+ n_v`` and the force ``F̃ = LP_f(F + n_s) + n_f``;
    the controller forms ``e = -X̃, ė = -Ṽ`` (deviations from the reference), ``z = a e + ė + y``,
    ``T = k1 z + m``, ``y ← Φ y + Γ (L_p e + L_v ė + L_r F̃)``; the plant holds ``T`` over the
    sample (one sample later with the Jacobi master); ``w = -M_m δẍ(t_j^+) - C_m δv - K_m δx + δF``.
    """
    sensors = sensors or SensorParameters()
    idx = list(lin["joints"])
    p = len(idx)
    h = setup.grid.step_size
    g, tgt = setup.gains, setup.target
    lp, lv, lr = (v[idx] for v in compensator_gains(tgt, g))
    phi, gam = (np.asarray(v)[idx] for v in compensator_discretization(g.alpha, h))
    a, k1 = g.a[idx], g.k1[idx]
    mm, cm, km = tgt.inertia[idx], tgt.damping[idx], tgt.stiffness[idx]
    jacobi = master == "jacobi"
    aug = np.zeros((3 * p, 3 * p))
    aug[:2 * p, :2 * p] = lin["A"]
    aug[:2 * p, 2 * p:] = lin["B"]
    disc = expm(aug * h)
    ad, bd = disc[:2 * p, :2 * p], disc[:2 * p, 2 * p:]
    acc_state, acc_input = lin["A"][p:], lin["B"][p:]
    fmat = lin["force"]
    diff = sensors.differentiate_position
    cv = np.array([lowpass_coefficient(sensors.velocity_cutoff[i], h) for i in idx])
    measured = np.array([sensors.force_measured[i] for i in idx])
    cf = np.array([lowpass_coefficient(sensors.force_cutoff[i], h) if measured[k] else 1.0
                   for k, i in enumerate(idx)])
    filt_force = np.any(cf < 1.0)
    # state layout: x (p), v (p), y (p), [x_prev (p), v_f (p)], [f (p)], [T_prev (p)]
    sl = {}
    n = 0
    for name, on in (("x", True), ("v", True), ("y", True), ("xp", diff), ("vf", diff),
                     ("f", filt_force), ("Tp", jacobi)):
        if on:
            sl[name] = slice(n, n + p)
            n += p
    nu = 5 * p

    def step(s, u):
        x, v, y = s[sl["x"]], s[sl["v"]], s[sl["y"]]
        m, nx, nv, ns, nf = (u[i * p:(i + 1) * p] for i in range(5))
        force = fmat @ np.concatenate([x, v])
        xm = x + nx
        nxt = np.zeros(n)
        if diff:
            raw = (xm - s[sl["xp"]]) / h
            vf = s[sl["vf"]] + cv * (raw - s[sl["vf"]])
            nxt[sl["xp"]], nxt[sl["vf"]] = xm, vf
            vm = vf + nv
        else:
            vm = v + nv
        u_force = force + ns * measured
        if filt_force:
            f = s[sl["f"]] + cf * (u_force - s[sl["f"]])
            nxt[sl["f"]] = f
        else:
            f = u_force
        fm = f + nf * measured
        e, ed = -xm, -vm
        z = a * e + ed + y
        T = k1 * z + m
        nxt[sl["y"]] = phi * y + gam * (lp * e + lv * ed + lr * fm)
        held = s[sl["Tp"]] if jacobi else T
        state = np.concatenate([x, v])
        nxt_plant = ad @ state + bd @ held
        nxt[sl["x"]], nxt[sl["v"]] = nxt_plant[:p], nxt_plant[p:]
        if jacobi:
            nxt[sl["Tp"]] = T
        acc = acc_state @ state + acc_input @ held
        w = -mm * acc - cm * v - km * x + force
        return nxt, np.concatenate([z, w])

    A = np.zeros((n, n))
    C = np.zeros((2 * p, n))
    B = np.zeros((n, nu))
    D = np.zeros((2 * p, nu))
    for i in range(n):
        e = np.zeros(n)
        e[i] = 1.0
        A[:, i], C[:, i] = step(e, np.zeros(nu))
    for i in range(nu):
        e = np.zeros(nu)
        e[i] = 1.0
        B[:, i], D[:, i] = step(np.zeros(n), e)
    return SampledLoop(A, B, C, D, p, h, 2 if jacobi else 1)


# ---------------------------------------------------------------------------------------
# learning with Q: the monotonic bound, the converged error, the noise floor
# ---------------------------------------------------------------------------------------
def frequency_grid(step_size: float, points: int = 2048) -> np.ndarray:
    """``points`` frequencies uniform in ``(0, π/h]`` [rad/s] (midpoints: the band integral)."""
    return (np.arange(points) + 0.5) * (math.pi / step_size) / points


def _q_diag(q_filter: QFilter | None, idx, omega) -> np.ndarray:
    if q_filter is None:
        return np.ones((omega.size, len(idx)))
    return q_filter.response(omega)[:, list(idx)]


def learning_map(loop: SampledLoop, learning_gain, lead: int, q_filter, idx, omega):
    """``A(ω) = Q (I + e^{jωhλ} Λ P)`` and ``E(ω) = Q e^{jωhλ} Λ``, each (F, p, p)."""
    lam = np.asarray(learning_gain, dtype=float)[list(idx)]
    P = loop.response(omega, "z", "m")
    q = _q_diag(q_filter, idx, omega)
    shift = np.exp(1j * omega * loop.step_size * lead)[:, None, None]
    eye = np.eye(loop.p)[None]
    E = q[:, :, None] * shift * np.diag(lam)[None]
    return q[:, :, None] * (eye + shift * lam[None, :, None] * P), E


def monotonic_bound_q(loop: SampledLoop, learning_gain, lead: int, q_filter, idx,
                      omega=None) -> dict:
    """``sup_ω σ_max(Q(ω)(I + e^{jωhλ} Λ P(ω)))`` on a grid to Nyquist, and where it peaks.

    For one joint ``sup |Q (1 - e^{jωhλ} L G)|`` with ``G = -P``. (A grid maximum; see
    :mod:`research.certified` for an upper bound of the sup.)
    """
    omega = frequency_grid(loop.step_size) if omega is None else np.asarray(omega)
    amap, _ = learning_map(loop, learning_gain, lead, q_filter, idx, omega)
    mag = np.linalg.svd(amap, compute_uv=False)[:, 0]
    i = int(np.argmax(mag))
    return {"bound": float(mag[i]), "peak_frequency_hz": float(omega[i] / (2 * math.pi)),
            "omega": omega, "magnitude": mag}


def _lyapunov(a: np.ndarray, q0: np.ndarray) -> np.ndarray:
    """``S = a S aᴴ + q0`` for stacks of small square ``a`` (spectral radius < 1), (F, p, p)."""
    f, p, _ = a.shape
    lhs = np.eye(p * p)[None] - np.einsum("fij,fkl->fikjl", np.conj(a), a).reshape(f, p * p, p * p)
    # vec in column-major order: vec(a S aᴴ) = (conj(a) ⊗ a) vec(S)
    rhs = np.swapaxes(q0, 1, 2).reshape(f, p * p)
    sol = np.linalg.solve(lhs, rhs[..., None])[..., 0]
    return np.swapaxes(sol.reshape(f, p, p), 1, 2)


def noise_variances(setup, sensors: SensorParameters, idx, t: float) -> np.ndarray:
    """Per-sample variances of ``n_x, n_v, n_s, n_f`` for ``idx`` at ``t``, shape (4, p).

    Gaussian noise: its variance. Encoder quantisation (resolution ``r``): white, of variance
    ``min(r²/12, r |Ẋ_d| h / 2)`` -- uniform in a count while the axis moves several counts
    per sample; while it moves slower the reading changes by one count every
    ``r / (|Ẋ_d| h)`` samples, so the difference of the reading has the variance
    ``r |Ẋ_d| h`` per sample (that of white noise of variance ``r |Ẋ_d| h / 2``). While the
    reference holds still the position loop hunts over a count (a limit cycle of the
    quantiser, the compensator and friction; measured at 0.1-0.3 count changes per sample):
    ``r²/12`` again -- a heuristic that the research runs bear out for fine encoders.
    """
    h = setup.grid.step_size
    _, vd, _ = setup.reference.at(t)
    out = np.zeros((4, len(idx)))
    for k, i in enumerate(idx):
        r = sensors.position_resolution[i]
        quant = 0.0
        if r > 0.0:
            step = abs(vd[i]) * h
            # at rest (the reference holds) the loop hunts over a count: uniform, r²/12
            quant = r * r / 12.0 if step < 1e-3 * r else min(r * r / 12.0, r * step / 2.0)
        out[0, k] = sensors.position_std[i] ** 2 + quant
        out[1, k] = sensors.velocity_std[i] ** 2
        m = sensors.force_measured[i]
        out[2, k] = sensors.force_noise_std[i] ** 2 if m else 0.0
        out[3, k] = sensors.force_std[i] ** 2 if m else 0.0
    return out


def noise_floor(loop: SampledLoop, variances: np.ndarray, learning_gain, lead: int,
                q_filter, idx, learning: bool = True, omega=None) -> dict:
    """Mean-square of the true impedance error's noise per joint, with and without learning.

    ``variances``: (4, p) per-sample variances of the white noises ``n_x, n_v, n_s, n_f``
    (independent between trials). Returns ``{"learning": (p,), "feedback": (p,)}`` (``inf``
    where ``A(ω)`` does not contract at some frequency): the
    mean-square ``(1/π) ∫_0^π S_w,ii dθ`` with the stationary ``S_m`` of learning, and the
    one of the feedback alone (learning off).
    """
    omega = frequency_grid(loop.step_size) if omega is None else np.asarray(omega)
    p = loop.p
    sn = np.diag(variances.reshape(-1))               # (4p, 4p): n_x, n_v, n_s, n_f
    Nz = np.concatenate([loop.response(omega, "z", k) for k in NOISES], axis=2)
    Nw = np.concatenate([loop.response(omega, "w", k) for k in NOISES], axis=2)
    W = loop.response(omega, "w", "m")
    fb = np.einsum("fik,kl,fjl->fij", Nw, sn, np.conj(Nw)).real
    out = {"feedback": np.mean(np.diagonal(fb, axis1=1, axis2=2), axis=0)}
    if learning:
        amap, E = learning_map(loop, learning_gain, lead, q_filter, idx, omega)
        b = E @ Nz
        q0 = b @ sn[None] @ np.conj(np.swapaxes(b, 1, 2))
        radius = np.max(np.abs(np.linalg.eigvals(amap)), axis=1)
        sm = _lyapunov(amap, q0)
        sm[radius >= 1.0] = np.inf            # learning does not contract there: no stationary level
        sw = W @ sm @ np.conj(np.swapaxes(W, 1, 2)) + Nw @ sn[None] @ np.conj(np.swapaxes(Nw, 1, 2))
        total = np.real(np.diagonal(sw, axis1=1, axis2=2))
        out["learning"] = np.mean(total, axis=0)
    return out


def bias_error(loop: SampledLoop, bias) -> dict:
    """The constant true impedance error a constant force-sensor bias ``b`` leaves (DC).

    A bias repeats from trial to trial, so learning treats it as part of the disturbance:
    at DC (where ``Q = 1``) the converged ``m`` cancels its effect on the measured ``z``,
    ``m_∞ = -P(1)⁻¹ N_z,f(1) b``, and the true error is
    ``w = (N_w,f(1) - W(1) P(1)⁻¹ N_z,f(1)) b`` -- the controller realises the target
    impedance for the force it measures. Without learning it is ``N_w,f(1) b``.
    Returns ``{"learning": (p,), "feedback": (p,)}`` [N, N m].
    """
    dc = np.array([0.0])
    b = np.asarray(bias, dtype=float)
    P = loop.response(dc, "z", "m")[0].real
    W = loop.response(dc, "w", "m")[0].real
    nz = loop.response(dc, "z", "n_f")[0].real @ b
    nw = loop.response(dc, "w", "n_f")[0].real @ b
    return {"learning": nw - W @ np.linalg.solve(P, nz), "feedback": nw}


def disturbance_floor(loop: SampledLoop, dz, dw, std: float, learning_gain, lead: int,
                      q_filter, idx, omega=None) -> dict:
    """Mean-square of the true impedance error that a non-repeating disturbance leaves.

    The trial-0 responses change with a parameter that varies from trial to trial
    independently (the contact height ``X_s``, uniform in ``±variation``: ``std =
    variation/√3``) by ``δz = dz δX_s``, ``δw = dw δX_s`` (``dz, dw``: the sensitivities,
    shape (N, p), from two trial-0 runs). Per frequency, with the periodograms
    ``S_d = std² |DFT(dz)|² / N`` (and ``S_dw`` of ``dw``): ``S_m = A S_m Aᴴ + E S_d Eᴴ``,
    ``S_w = W S_m Wᴴ + S_dw``. Returns ``{"learning": (p,), "feedback": (p,)}``.
    """
    omega = frequency_grid(loop.step_size) if omega is None else np.asarray(omega)
    n = dz.shape[0]
    h = loop.step_size
    basis = np.exp(-1j * np.outer(omega * h, np.arange(n)))          # (F, N)
    fz = basis @ np.asarray(dz, dtype=float) / math.sqrt(n)            # (F, p)
    fw = basis @ np.asarray(dw, dtype=float) / math.sqrt(n)
    sd = std ** 2 * fz[:, :, None] * np.conj(fz[:, None, :])
    sdw = std ** 2 * np.real(fw * np.conj(fw))
    amap, E = learning_map(loop, learning_gain, lead, q_filter, idx, omega)
    W = loop.response(omega, "w", "m")
    sm = _lyapunov(amap, E @ sd @ np.conj(np.swapaxes(E, 1, 2)))
    sw = np.real(np.diagonal(W @ sm @ np.conj(np.swapaxes(W, 1, 2)), axis1=1, axis2=2)) + sdw
    return {"learning": np.mean(sw, axis=0), "feedback": np.mean(sdw, axis=0)}


def predicted_floor(setup, sensors: SensorParameters, q_filter=None, times=None,
                    coulomb: str = "auto", master: str = "gauss-seidel") -> dict:
    """The noise part of the true RMS impedance error per joint, frozen-time averaged.

    Parameters
    ----------
    setup
        Target, gains, grid, reference, robot and environment (``research.driver.Setup``;
        in ``lic.analysis`` a Scenario).
    sensors : SensorParameters
    q_filter : QFilter, optional
    times : array_like, optional
        Instants of the frozen-time models (default 36 spread over the trial) [s].
    coulomb : {"auto", "slope", "ignore"}
        The smooth Coulomb friction's slope at ``Ẋ_d(t)`` in the linearisation; ``"auto"``:
        with the slope, except at an instant where the learning map then does not contract
        at some frequency (near rest, where the slope is steepest), which is taken without it.

    Returns
    -------
    dict
        ``learning`` and ``feedback`` (learning off): ``[z1, θ2, θ3]`` [N, N m], the square
        root of the mean-square averaged over ``times`` of the noise (:func:`noise_floor`)
        and of the force-sensor bias's constant error (:func:`bias_error`); ``fallback``:
        the instants and groups taken without the Coulomb slope.
    """
    g = setup.grid
    times = np.linspace(0.5, g.duration - 0.5, 36) if times is None else np.asarray(times)
    acc = {"learning": np.zeros(3), "feedback": np.zeros(3)}
    fallback = []
    for t in times:
        for name, idx in GROUPS.items():
            var = noise_variances(setup, sensors, idx, float(t))
            modes = ("slope", "ignore") if coulomb == "auto" else (coulomb,)
            for cm in modes:
                lin = plant_linearization(setup, float(t), idx, cm)
                loop = sampled_loop(setup, lin, sensors, master)
                nf = noise_floor(loop, var, setup.gains.learning_gain, setup.gains.lead,
                                 q_filter, idx)
                if np.all(np.isfinite(nf["learning"])) or cm == modes[-1]:
                    break
            if cm != modes[0]:
                fallback.append((float(t), name))
            bias = np.array([sensors.force_bias[i] if sensors.force_measured[i] else 0.0
                             for i in idx])
            be = bias_error(loop, bias) if np.any(bias) else {"learning": 0.0, "feedback": 0.0}
            for key in acc:
                acc[key][list(idx)] += nf[key] + np.asarray(be[key]) ** 2
    out = {k: np.sqrt(v / len(times)).tolist() for k, v in acc.items()}
    out["fallback"] = fallback
    return out


# ---------------------------------------------------------------------------------------
# the repeating part: the lifted update with the core's Q-filter
# ---------------------------------------------------------------------------------------
class LiftedTrial:
    """``z = P m + d``, ``w = W m + d_w`` over one trial with the Toeplitz Markov blocks of ``loop``."""

    def __init__(self, loop: SampledLoop, samples: int):
        self.samples = samples
        self.p = loop.p
        self.nfft = 1 << int(math.ceil(math.log2(2 * samples)))
        self.pf = np.fft.rfft(loop.markov(samples, "z", "m"), self.nfft, axis=0)
        self.wf = np.fft.rfft(loop.markov(samples, "w", "m"), self.nfft, axis=0)

    def _apply(self, spec, u):
        out = np.einsum("frc,fc->fr", spec, np.fft.rfft(u, self.nfft, axis=0))
        return np.fft.irfft(out, self.nfft, axis=0)[:self.samples]

    def z(self, m):
        return self._apply(self.pf, m)

    def w(self, m):
        return self._apply(self.wf, m)


def converged_error(lifted: LiftedTrial, d, learning_gain, lead: int, q_filter=None,
                    inertia=None, alpha=None, step_size=None, trials: int = 400,
                    tol: float = 1e-10) -> dict:
    """Iterate ``m_{k+1} = Q(m_k + Λ (P m_k + d)[· + λ])`` on the linear lifted model.

    ``d``: ``z`` of trial 0 (``m = 0``), shape (N, p) -- the repeating disturbance. Returns
    the converged ``z_∞`` (with Q the long-trial ``(I - Q(I - LG))⁻¹(I - Q) d``), its RMS per
    joint, the trials it took and, given ``inertia`` (``M_m``), ``alpha`` and ``step_size``,
    the impedance error it leaves by identity (18), ``w_∞ = M_m (Δz_∞/h + α z_∞)`` (without
    the O(h) residual of the held torque, which is there with or without Q).
    """
    n = lifted.samples
    idx = lead_indices(n, lead)
    lam = np.asarray(learning_gain, dtype=float)
    m = np.zeros_like(d)
    for k in range(trials):
        new = m + lam * (lifted.z(m) + d)[idx]
        if q_filter is not None:
            new = q_filter.apply(new)
        step = float(np.max(np.abs(new - m)))
        m = new
        if step < tol * (1.0 + float(np.max(np.abs(m)))):
            break
    z = lifted.z(m) + d
    out = {"z": z, "rms_z": np.sqrt(np.mean(z ** 2, axis=0)), "trials": k + 1, "m": m}
    if inertia is not None:
        zdot = np.vstack([np.diff(z, axis=0) / step_size, np.zeros((1, z.shape[1]))])
        w = np.asarray(inertia) * (zdot + np.asarray(alpha) * z)
        out["w"] = w
        out["rms_w"] = np.sqrt(np.mean(w[1:] ** 2, axis=0))   # z[0] is set by the initial state
    return out


__all__ = ["GROUPS", "NOISES", "plant_linearization", "SampledLoop", "sampled_loop",
           "frequency_grid", "learning_map", "monotonic_bound_q", "noise_variances", "noise_floor",
           "bias_error", "disturbance_floor",
           "predicted_floor", "LiftedTrial", "converged_error"]
