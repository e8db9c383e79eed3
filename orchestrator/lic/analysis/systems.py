"""The sampled closed loops as python-control systems, as the FMUs run them.

* :func:`plant_system` -- one joint's plant ``ẍ = b τ + k_q x + k_v ẋ``, zero-order hold;
* :func:`compensator_system` -- the intermediate error (15) with the compensator (16),
  ``(e, ė, F) -> z``, continuous or with the core's exact ZOH step;
* :func:`closed_loop` -- one joint's loop with the law (13)/(22): the learning map ``P``
  from the feedforward ``m`` to ``z`` and the loop transfer ``L`` (Gauss-Seidel, or the
  Jacobi master's one-sample exchange delay);
* :func:`coupled_closed_loop` -- the same for the coupled θ2-θ3 loop (MIMO);
* :func:`sampled_loop` -- a joint group's loop with the scenario's sensor chain in it (the
  velocity estimator, the force sensor's low-pass) and the measurement noises and a change
  of the plane's height as inputs, as a numpy state space (:class:`SampledLoop`), for the
  analysis with the Q-filter and noise (:mod:`~lic.analysis.noise`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lic_controller.law import compensator_discretization, compensator_gains

from ..lazy import lazy_import
from ..scenario import Scenario
from .linearize import CONTACT_JOINT, JOINTS

ct = lazy_import("control")  # python-control loads on first use, not at every `lic` start-up


def plant_system(lin: dict, step_size: float) -> ct.StateSpace:
    """Sampled joint plant: ZOH of ``ẍ = b τ + k_q x + k_v ẋ`` (deviations from the reference).

    Parameters
    ----------
    lin : dict
        From :func:`joint_linearization`.
    step_size : float
        Sample period ``h`` [s].

    Returns
    -------
    control.StateSpace
        Discrete, input ``tau`` [N, N m], outputs ``x`` [m, rad], ``v`` [m/s, rad/s], ``F`` [N].
    """
    a = [[0.0, 1.0], [lin["position_gain"], lin["velocity_gain"]]]
    c = [[1.0, 0.0], [0.0, 1.0], [lin["force_position"], lin["force_velocity"]]]
    cont = ct.ss(a, [[0.0], [lin["input_gain"]]], c, np.zeros((3, 1)),
                 inputs=["tau"], outputs=["x", "v", "F"])
    return ct.c2d(cont, step_size, "zoh", inputs=["tau"], outputs=["x", "v", "F"], name="plant")


def compensator_system(scenario: Scenario, joint: int, discrete: bool = True) -> ct.StateSpace:
    """Intermediate error (15) with compensator (16): ``(e, ė, F) -> z``, state ``y``.

    Continuous: ``ẏ = -α y + L_p e + L_v ė + L_r F``, ``z = a e + ė + y``. Discrete: the
    core's exact ZOH step ``y[j+1] = Φ y[j] + Γ (L_p e + L_v ė + L_r F)``.

    Parameters
    ----------
    scenario : Scenario
    joint : int
    discrete : bool
        Sampled at the scenario's ``h`` (as the FMU runs it) or continuous.
    """
    lp, lv, lr = (g[joint] for g in compensator_gains(scenario.target, scenario.gains))
    a, alpha = scenario.gains.a[joint], scenario.gains.alpha[joint]
    io = dict(inputs=["e", "edot", "F"], outputs=["z"], name="compensator")
    if not discrete:
        return ct.ss([[-alpha]], [[lp, lv, lr]], [[1.0]], [[a, 1.0, 0.0]], **io)
    phi, gamma = compensator_discretization(alpha, scenario.grid.step_size)
    return ct.ss([[float(phi)]], [[gamma * lp, gamma * lv, gamma * lr]], [[1.0]],
                 [[a, 1.0, 0.0]], scenario.grid.step_size, **io)


def closed_loop(scenario: Scenario, lin: dict, joint: int) -> dict:
    """The sampled loop of one joint, as the FMUs run it.

    Deviations from the reference: ``e = -x``, ``ė = -v``; the controller measures the
    plant's force output ``F``; ``T = k1 z + m`` (13) is held over the sample (Gauss-Seidel)
    or reaches the plant one sample later (Jacobi).

    Parameters
    ----------
    scenario : Scenario
    lin : dict
        From :func:`joint_linearization`.
    joint : int

    Returns
    -------
    dict
        ``learning``: the map ``P`` from the feedforward ``m`` [N, N m] to ``z`` (feedback
        closed); ``loop``: the loop transfer ``L`` broken at the torque (closed loop
        ``1/(1+L)``); ``delay``: samples from ``m[j]`` to the first ``z`` it moves
        (1 Gauss-Seidel, 2 Jacobi).
    """
    h = scenario.grid.step_size
    jacobi = scenario.master == "jacobi"
    plant = plant_system(lin, h)
    comp = compensator_system(scenario, joint)
    k1 = float(scenario.gains.k1[joint])
    neg = ct.ss([], [], [], -np.eye(2), h, inputs=["x", "v"], outputs=["e", "edot"], name="neg")
    gain = ct.ss([], [], [], [[k1]], h, inputs=["z"], outputs=["fb"], name="k1")
    sign = ct.ss([], [], [], [[-1.0]], h, inputs=["fb"], outputs=["L"], name="sign")
    parts = [plant, comp, neg, gain]
    if jacobi:   # both FMUs step on the previous exchange: the plant holds T_{j-1}
        parts.append(ct.ss([[0.0]], [[1.0]], [[1.0]], [[0.0]], h, inputs=["T"],
                           outputs=["tau"], name="exchange"))
    drive = "T" if jacobi else "tau"
    law = ct.summing_junction(["m", "fb"], drive, dt=h, name="law")          # (13), (22)
    learning = ct.interconnect(parts + [law], inplist=["m"], outlist=["z"], inputs=["m"],
                               outputs=["z"], name="P", check_unused=False)
    loop = ct.interconnect(parts + [sign], inplist=[drive], outlist=["L"], inputs=["u"],
                           outputs=["L"], name="L", check_unused=False)
    return {"learning": learning, "loop": loop, "delay": 2 if jacobi else 1}


def coupled_closed_loop(scenario: Scenario, lin: dict) -> dict:
    """The sampled multivariable loop of ``lin["joints"]`` (diagonal controller), as the FMUs run it.

    python-control systems: the ZOH-sampled plant ``(A, B)`` with outputs ``x_i, v_i`` and the
    force, one compensator (16) per joint (:func:`compensator_system`), ``T_i = k1_i z_i + m_i``.

    Returns
    -------
    dict
        ``learning``: ``P`` from ``m`` (n inputs) to ``z`` (n outputs); ``delay`` as in
        :func:`closed_loop`; ``joints``.
    """
    h = scenario.grid.step_size
    idx = lin["joints"]
    n = len(idx)
    jacobi = scenario.master == "jacobi"
    names = [JOINTS[i] for i in idx]
    c = np.vstack([np.eye(2 * n), lin["force"][None, :]])
    outs = [f"x_{s}" for s in names] + [f"v_{s}" for s in names] + ["F"]
    plant = ct.c2d(ct.ss(lin["A"], lin["B"], c, np.zeros((2 * n + 1, n))), h, "zoh")
    plant = ct.ss(plant.A, plant.B, plant.C, plant.D, h, inputs=[f"tau_{s}" for s in names],
                  outputs=outs, name="plant")
    parts = [plant]
    for i, s in zip(idx, names):
        comp = compensator_system(scenario, i)
        force = "F" if i == CONTACT_JOINT else f"F0_{s}"
        parts.append(ct.ss(comp.A, comp.B, comp.C, comp.D, h, inputs=[f"e_{s}", f"edot_{s}", force],
                           outputs=[f"z_{s}"], name=f"comp_{s}"))
        parts.append(ct.ss([], [], [], -np.eye(2), h, inputs=[f"x_{s}", f"v_{s}"],
                           outputs=[f"e_{s}", f"edot_{s}"], name=f"neg_{s}"))
        drive = f"T_{s}" if jacobi else f"tau_{s}"
        parts.append(ct.ss([], [], [], [[float(scenario.gains.k1[i]), 1.0]], h,
                           inputs=[f"z_{s}", f"m_{s}"], outputs=[drive], name=f"law_{s}"))
        if jacobi:
            parts.append(ct.ss([[0.0]], [[1.0]], [[1.0]], [[0.0]], h, inputs=[f"T_{s}"],
                               outputs=[f"tau_{s}"], name=f"exchange_{s}"))
        if i != CONTACT_JOINT:
            parts.append(ct.ss([], [], [], np.zeros((1, 1)), h, inputs=[f"unused_{s}"],
                               outputs=[f"F0_{s}"], name=f"noforce_{s}"))
    learning = ct.interconnect(parts, inplist=[f"m_{s}" for s in names],
                               outlist=[f"z_{s}" for s in names], inputs=[f"m_{s}" for s in names],
                               outputs=[f"z_{s}" for s in names], name="P", check_unused=False)
    return {"learning": learning, "delay": 2 if jacobi else 1, "joints": tuple(idx)}


# -- the loop with the sensor chain (numpy state space) -----------------------------------
NOISES = ("n_x", "n_v", "n_s", "n_f")
"""The measurement noises entering :class:`SampledLoop`: position (with the encoder's
quantisation), velocity, the force sensor's own noise (before its low-pass) and the force's."""


@dataclass
class SampledLoop:
    """``s[j+1] = A s[j] + B u[j]``, ``y[j] = C s[j] + D u[j]``: a joint group's sampled loop.

    Inputs (blocks of :attr:`p` entries unless said): ``m`` (the feedforward (14) [N, N m]),
    the noises of :data:`NOISES`, and ``x_s`` (1 entry: a change of the plane's height
    ``X_s`` [m]); outputs ``z`` (15) and ``w``, the true impedance error (36) at the samples
    (with the plant's acceleration at ``t_j`` under the torque of sample ``j``).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    p: int
    step_size: float
    delay: int
    joints: tuple = ()

    _INPUTS = ("m",) + NOISES + ("x_s",)

    def block(self, kind: str, name: str) -> slice:
        """The rows (``kind = "out"``: ``z``, ``w``) or columns (``"in"``) of a signal."""
        if kind == "out":
            i = ("z", "w").index(name)
            return slice(i * self.p, (i + 1) * self.p)
        i = self._INPUTS.index(name)
        return slice(i * self.p, i * self.p + (1 if name == "x_s" else self.p))

    def response(self, omega, outputs: str, inputs: str) -> np.ndarray:
        """Transfer-matrix block ``outputs`` / ``inputs`` at ``e^{jωh}``, shape (F, p, ·)."""
        return self.resolvent(omega)[:, self.block("out", outputs), self.block("in", inputs)]

    def resolvent(self, omega) -> np.ndarray:
        """``C (e^{jωh} I - A)⁻¹ B + D`` for every input and output, (F, 2p, inputs); cached."""
        cached = self.__dict__.get("_cache")
        if cached is not None and (omega is cached[0] or np.array_equal(omega, cached[0])):
            return cached[1]
        omega = np.asarray(omega, dtype=float)
        key = omega
        if True:
            zs = np.exp(1j * omega * self.step_size)
            n = self.A.shape[0]
            lhs = zs[:, None, None] * np.eye(n)[None] - self.A[None]
            h = self.C[None] @ np.linalg.solve(lhs, np.broadcast_to(self.B, (zs.size,) + self.B.shape))
            self._cache = cached = (key, h + self.D[None])
        return cached[1]

    def markov(self, samples: int, outputs: str, inputs: str) -> np.ndarray:
        """Unit-pulse response blocks ``[D, CB, CAB, ...]``, shape (samples, p, ·)."""
        bi, bo = self.block("in", inputs), self.block("out", outputs)
        x = self.B[:, bi].copy()
        out = np.empty((samples, self.p, x.shape[1]))
        out[0] = self.D[bo, bi]
        for k in range(1, samples):
            out[k] = self.C[bo] @ x
            x = self.A @ x
        return out


def sampled_loop(scenario: Scenario, lin: dict, sensors=None, contact_height: dict | None = None
                 ) -> SampledLoop:
    """The loop of ``lin["joints"]`` as the FMUs run it, with the sensor chain of ``sensors``.

    Per sample: the sensors measure ``X̃ = X + n_x``, the velocity ``Ṽ`` (the true one, or the
    low-passed backward difference of ``X̃``, :mod:`sensor_models`) ``+ n_v`` and, on the
    force sensor's channels, ``F̃ = LP_f(F + n_s) + n_f``; the controller forms ``e = -X̃,
    ė = -Ṽ`` (deviations from the reference), ``z = a e + ė + y`` (15), ``T = k1 z + m`` (13),
    ``y ← Φ y + Γ (L_p e + L_v ė + L_r F̃)`` (16); the plant holds ``T`` over the sample (the
    Jacobi master: one sample later); ``w = -M_m δẍ(t_j) - C_m δv - K_m δx + δF`` (36).

    Parameters
    ----------
    scenario : Scenario
    lin : dict
        From :func:`~lic.analysis.linearize.coupled_linearization` (any joint group).
    sensors : SensorParameters, optional
        Default: the scenario's.
    contact_height : dict, optional
        From :func:`~lic.analysis.linearize.contact_height_sensitivity`: how a change of
        ``X_s`` moves the plant's acceleration and the force (the input ``x_s``).
    """
    from sensor_models.lowpass import lowpass_coefficient

    from .linearize import CONTACT_JOINT, _batched_expm

    sensors = scenario.sensors if sensors is None else sensors
    idx = list(lin["joints"])
    p = len(idx)
    h = scenario.grid.step_size
    g, tgt = scenario.gains, scenario.target
    lp, lv, lr = (v[idx] for v in compensator_gains(tgt, g))
    phi, gam = (np.asarray(v)[idx] for v in compensator_discretization(g.alpha, h))
    a, k1 = g.a[idx], g.k1[idx]
    mm, cm, km = tgt.inertia[idx], tgt.damping[idx], tgt.stiffness[idx]
    jacobi = scenario.master == "jacobi"
    aug = np.zeros((1, 3 * p + 1, 3 * p + 1))
    aug[0, :2 * p, :2 * p] = lin["A"]
    aug[0, :2 * p, 2 * p:3 * p] = lin["B"]
    xs_acc = np.zeros(p) if contact_height is None else np.asarray(contact_height["acceleration"])
    aug[0, p:2 * p, 3 * p] = xs_acc
    disc = _batched_expm(aug * h)[0]
    ad, bd, bs = disc[:2 * p, :2 * p], disc[:2 * p, 2 * p:3 * p], disc[:2 * p, 3 * p]
    acc_state, acc_input = lin["A"][p:], lin["B"][p:]
    fmat = np.zeros((p, 2 * p))
    fs = np.zeros(p)
    if CONTACT_JOINT in idx:
        fmat[idx.index(CONTACT_JOINT)] = lin["force"]
        if contact_height is not None:
            fs[idx.index(CONTACT_JOINT)] = contact_height["force"]
    diff = sensors.differentiate_position
    cv = np.array([lowpass_coefficient(sensors.velocity_cutoff[i], h) for i in idx])
    measured = np.array([sensors.force_measured[i] for i in idx], dtype=float)
    cf = np.array([lowpass_coefficient(sensors.force_cutoff[i], h) if measured[k] else 1.0
                   for k, i in enumerate(idx)])
    filt_force = bool(np.any(cf < 1.0))
    sl, n = {}, 0         # state: x, v, y, [x_prev, v_f], [f], [T_prev]
    for name, on in (("x", True), ("v", True), ("y", True), ("xp", diff), ("vf", diff),
                     ("f", filt_force), ("Tp", jacobi)):
        if on:
            sl[name], n = slice(n, n + p), n + p
    nu = 5 * p + 1

    def step(s, u):
        x, v, y = s[sl["x"]], s[sl["v"]], s[sl["y"]]
        m, nx, nv, ns, nf = (u[i * p:(i + 1) * p] for i in range(5))
        xs = u[5 * p]
        force = fmat @ np.concatenate([x, v]) + fs * xs
        xm = x + nx
        nxt = np.zeros(n)
        if diff:
            vf = s[sl["vf"]] + cv * ((xm - s[sl["xp"]]) / h - s[sl["vf"]])
            nxt[sl["xp"]], nxt[sl["vf"]] = xm, vf
            vm = vf + nv
        else:
            vm = v + nv
        sensed = force + ns * measured
        if filt_force:
            f = s[sl["f"]] + cf * (sensed - s[sl["f"]])
            nxt[sl["f"]] = f
        else:
            f = sensed
        fm = f + nf * measured
        e, ed = -xm, -vm
        z = a * e + ed + y
        T = k1 * z + m
        nxt[sl["y"]] = phi * y + gam * (lp * e + lv * ed + lr * fm)
        held = s[sl["Tp"]] if jacobi else T
        state = np.concatenate([x, v])
        plant = ad @ state + bd @ held + bs * xs
        nxt[sl["x"]], nxt[sl["v"]] = plant[:p], plant[p:]
        if jacobi:
            nxt[sl["Tp"]] = T
        acc = acc_state @ state + acc_input @ held + xs_acc * xs
        return nxt, np.concatenate([z, -mm * acc - cm * v - km * x + force])

    A, C = np.zeros((n, n)), np.zeros((2 * p, n))
    B, D = np.zeros((n, nu)), np.zeros((2 * p, nu))
    for i in range(n):          # the loop is linear: its matrices from unit states and inputs
        A[:, i], C[:, i] = step(np.eye(n)[i], np.zeros(nu))
    for i in range(nu):
        B[:, i], D[:, i] = step(np.zeros(n), np.eye(nu)[i])
    return SampledLoop(A, B, C, D, p, h, 2 if jacobi else 1, tuple(idx))
