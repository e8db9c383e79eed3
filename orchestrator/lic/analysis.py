"""Linear-analysis checks of the learning impedance controller (python-control).

For a :class:`~lic.scenario.Scenario` every joint of the closed loop -- SCARA plant, law (13)
with the gains (22), compensator (16) -- is linearised about the reference and discretised
exactly as the FMUs run it:

* the controller samples ``X(t_j), Ẋ(t_j), F(t_j)`` and holds ``T_j = k1 z_j + m_k[j]`` over
  ``[t_j, t_{j+1})`` (zero-order hold; the Jacobi master delays the torque one more sample);
* the compensator is the core's exact ZOH step (:func:`lic_controller.law.compensator_discretization`);
* learning (14) uses the core's lead indices (:func:`lic_controller.learning.lead_indices`).

Per joint (the diagonal SISO loops, ``J = I``) and per mode (free motion; contact with the
scenario's ``K_s`` and with any further stiffness) the checks are:

1. compensator (16): positive-real (passivity) condition of its core ``1/(s+α)`` and of the
   whole feedback (13)+(16) seen from the velocity error;
2. indirect impedance error map (21): poles, stability, strict properness;
3. target impedance with the environment (28): ``ζ``, ``ω_n``, the ``γ`` bound of Remark 5;
4. closed-loop stability of a trial without learning: poles, gain/phase/stability margins;
5. learning convergence of the lifted trial-to-trial map ``z_{k+1} = G z_k``: spectral radius,
   2-norm, the long-trial bound ``sup_ω |1 + βk1 e^{jωhL} P(e^{jωh})|``, the transient growth
   ``max_k ||G^k||`` and a verdict;
6. the theorem's sufficient condition (23): ``l1, l2, l3`` for given or estimated bounds.

Besides the diagonal SISO loops: the coupled θ2-θ3 loop (2x2, the plant core's inertia
matrix with the diagonal controller; :func:`coupled_learning`), and on request a linear
time-varying lifted model along the reference (:func:`time_varying_model`,
:func:`time_varying_learning`) that keeps the change of ``M(θ3)``, of the Coulomb slope and
of the contact along the trial; its :meth:`~TimeVaryingLearning.predict` gives the next
trial's ``z``.

All functions return data (python-control systems, arrays, dicts); :func:`analyze` assembles
the whole report, :func:`format_table` and :func:`plot_loop_gain` present it.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
import math

import numpy as np
from scipy.sparse.linalg import LinearOperator, eigs

from lic_controller.law import compensator_discretization, compensator_gains
from lic_controller.learning import lead_indices
from scara_plant.dynamics import accelerations, bias_forces, contact_force, friction, inertia_matrix
from scara_plant.parameters import EnvironmentParameters

from .scenario import Scenario
from .lazy import lazy_import

ct = lazy_import("control")  # python-control loads on first use, not at every `lic` start-up

JOINTS = ("z1", "theta2", "theta3")
"""Joint names in the order of ``X = [z1, θ2, θ3]`` (31)."""

CONTACT_JOINT = 0
"""The environment (6) acts on the z axis only (34)."""

VERDICTS = ("monotonic", "converges after a transient", "does not converge")

_UNIT_TOL = 1e-9


# --------------------------------------------------------------------------------------
# modes and linearisation of the plant core
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Mode:
    """An operating mode of the analysis.

    Parameters
    ----------
    name : str
        ``"free"``, ``"contact"`` (the scenario's ``K_s``) or ``"contact@<K_s>"``.
    stiffness : float
        Environment stiffness ``K_s`` of (6) on the z axis [N/m]; 0 in free motion.
    """

    name: str
    stiffness: float


def analysis_modes(scenario: Scenario, stiffnesses=()) -> list[Mode]:
    """Free motion, contact with the scenario's ``K_s`` and contact with each of ``stiffnesses``.

    Parameters
    ----------
    scenario : Scenario
    stiffnesses : sequence of float
        Further environment stiffnesses ``K_s`` [N/m] (> 0) to analyse.
    """
    modes = [Mode("free", 0.0)]
    ks = scenario.environment.contact_stiffness
    if ks > 0.0:
        modes.append(Mode("contact", ks))
    for k in stiffnesses:
        k = float(k)
        if not math.isfinite(k) or k <= 0.0:
            from lic_controller.parameters import ParameterError
            raise ParameterError("stiffness", k, "a finite number of N/m > 0")
        if all(abs(m.stiffness - k) > 1e-12 * k for m in modes):
            modes.append(Mode(f"contact@{k:g}", k))
    return modes


def linearization_time(scenario: Scenario, at_time: float | None = None) -> float:
    """Reference instant ``t*`` of the linearisation [s]; default the middle of the trial.

    With the paper's reference (33) the middle of the trial is the bottom of the z stroke
    (in contact with the default plane) while θ2, θ3 are mid-way.
    """
    return 0.5 * scenario.grid.duration if at_time is None else float(at_time)


def _analysis_robot(scenario: Scenario, coulomb: str):
    if coulomb == "ignore":
        return replace(scenario.robot, coulomb_friction=(0.0, 0.0, 0.0))
    if coulomb == "slope":
        return scenario.robot
    raise ValueError(f"coulomb must be 'ignore' or 'slope', got {coulomb!r}")


def _mode_environment(scenario: Scenario, mode: Mode, z: float) -> EnvironmentParameters:
    """The plant core's environment for ``mode``: the plane 1 mm above ``z`` (in contact)."""
    if mode.stiffness == 0.0:
        return EnvironmentParameters(0.0, scenario.environment.contact_height, 0.0)
    return EnvironmentParameters(mode.stiffness, z + 1e-3, scenario.environment.contact_damping)


def joint_linearization(scenario: Scenario, mode: Mode, joint: int, at_time: float | None = None,
                        coulomb: str = "ignore") -> dict:
    """Diagonal SISO linearisation of the plant core about the reference.

    Central-difference Jacobians of :func:`scara_plant.dynamics.accelerations` and
    :func:`~scara_plant.dynamics.contact_force` at ``(X_d(t*), Ẋ_d(t*))`` with the torque that
    holds the z axis against gravity (0 on θ2, θ3; the cross-joint terms and the
    inverse-dynamics torque are in :func:`coupled_linearization`).

    Parameters
    ----------
    scenario : Scenario
    mode : Mode
    joint : int
        0 (z1), 1 (θ2) or 2 (θ3).
    at_time : float, optional
        Linearisation instant ``t*`` [s] (default :func:`linearization_time`).
    coulomb : {"ignore", "slope"}
        Smooth Coulomb friction ``F_c tanh(v/v_c)``: left out, or its slope at ``Ẋ_d(t*)``.

    Returns
    -------
    dict
        ``input_gain`` ``b = ∂q̈_i/∂τ_i`` [1/kg, 1/(kg m²)], ``position_gain`` ``∂q̈_i/∂q_i``
        [1/s²], ``velocity_gain`` ``∂q̈_i/∂q̇_i`` [1/s], ``force_position`` ``∂F_i/∂q_i`` and
        ``force_velocity`` ``∂F_i/∂q̇_i`` (the force the controller measures), ``time`` t*.
    """
    t = linearization_time(scenario, at_time)
    robot = _analysis_robot(scenario, coulomb)
    xd, xd_dot, _ = scenario.trajectory.at(t)
    env = _mode_environment(scenario, mode, xd[0])
    tau0 = [robot.z_mass * robot.gravity, 0.0, 0.0]

    def qdd(q, qd, tau):
        return accelerations(robot, env, q, qd, tau)[0][joint]

    def force(q, qd):
        return contact_force(env, q[0], qd[0]) if joint == CONTACT_JOINT else 0.0

    def bump(vec, d):
        out = list(vec)
        out[joint] += d
        return out

    dq, dv, dt = 1e-7, 1e-6, 1e-3
    b = (qdd(xd, xd_dot, bump(tau0, dt)) - qdd(xd, xd_dot, bump(tau0, -dt))) / (2 * dt)
    kq = (qdd(bump(xd, dq), xd_dot, tau0) - qdd(bump(xd, -dq), xd_dot, tau0)) / (2 * dq)
    kv = (qdd(xd, bump(xd_dot, dv), tau0) - qdd(xd, bump(xd_dot, -dv), tau0)) / (2 * dv)
    fq = (force(bump(xd, dq), xd_dot) - force(bump(xd, -dq), xd_dot)) / (2 * dq)
    fv = (force(xd, bump(xd_dot, dv)) - force(xd, bump(xd_dot, -dv))) / (2 * dv)
    return {"input_gain": b, "position_gain": kq, "velocity_gain": kv,
            "force_position": fq, "force_velocity": fv, "time": t}


# --------------------------------------------------------------------------------------
# systems
# --------------------------------------------------------------------------------------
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


# --------------------------------------------------------------------------------------
# checks 1-4
# --------------------------------------------------------------------------------------
def _omega_grid(step_size: float | None, points: int = 2000, low: float = 1e-3,
                high: float | None = None) -> np.ndarray:
    """Log-spaced frequencies [rad/s] up to Nyquist ``π/h`` (or ``high``)."""
    top = math.pi / step_size if high is None else high
    return np.concatenate([np.logspace(math.log10(low), math.log10(top), points)[:-1],
                           [top * (1 - 1e-9)]])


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
    w = _omega_grid(None, 800, 1e-3, 1e5)
    core = ct.ss([[-alpha]], [[1.0]], [[1.0]], [[0.0]])
    core_fr = ct.frequency_response(ct.tf(core), w).complex.ravel()
    index = float(np.min(core_fr.real / np.abs(core_fr) ** 2))
    phi, gamma = compensator_discretization(alpha, h)
    sampled = ct.ss([[float(phi)]], [[float(gamma)]], [[1.0]], [[0.0]], h)
    wd = _omega_grid(h, 800)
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


# --------------------------------------------------------------------------------------
# check 5: the lifted learning map
# --------------------------------------------------------------------------------------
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
    omega = _omega_grid(step_size) if omega is None else np.asarray(omega, dtype=float)
    # evaluated as a transfer function (python-control's ss2tf): ~30x faster than the
    # state-space evaluation on 2000 points, relative difference ~1e-9 for these low orders
    p = ct.frequency_response(ct.tf(loops["learning"]), omega).complex.ravel()
    mag = np.abs(1.0 + learning_gain * np.exp(1j * omega * step_size * lead) * p)
    i = int(np.argmax(mag))
    return {"omega": omega, "frequency_hz": omega / (2 * math.pi), "response": p,
            "magnitude": mag, "bound": float(mag[i]),
            "peak_frequency_hz": float(omega[i] / (2 * math.pi))}


def learning_convergence(scenario: Scenario, joint: int, loops: dict, trials: int = 10,
                         freq: dict | None = None) -> dict:
    """Check 5: convergence of learning (14) for the scenario's trial length.

    Parameters
    ----------
    scenario : Scenario
    joint : int
    loops : dict
        From :func:`closed_loop`.
    trials : int
        ``K``: the transient growth is ``max_{k<=K} ||G^k||``.
    freq : dict, optional
        A :func:`loop_gain_response` already computed.

    Returns
    -------
    dict
        ``spectral_radius``, ``spectral_radius_without_lead`` (the literal update, lead 0),
        ``lifted_norm``, ``monotonic_bound``, ``peak_frequency_hz``, ``transient_growth``
        (``max_k ||G^k||``), ``transient_peak_trial``, ``power_norms`` (list), ``verdict``,
        ``suggestion``.
    """
    gains = scenario.gains
    n = scenario.grid.samples
    lg = float(gains.learning_gain[joint])
    markov = markov_parameters(loops["learning"], n)
    lifted = LiftedLearning(markov, lg, gains.lead, loops["delay"])
    literal = LiftedLearning(markov, lg, 0, loops["delay"])
    rho = lifted.spectral_radius()
    norms = lifted.power_norms(max(1, int(trials)), stop_below_one=True)
    freq = freq or loop_gain_response(loops, lg, gains.lead, scenario.grid.step_size)
    peak = int(np.argmax(norms))
    verdict = _verdict(rho, norms[0])
    out = {"spectral_radius": rho, "spectral_radius_without_lead": literal.spectral_radius(),
           "lifted_norm": float(norms[0]), "monotonic_bound": freq["bound"],
           "peak_frequency_hz": freq["peak_frequency_hz"],
           "transient_growth": float(max(1.0, norms[peak])),
           "transient_peak_trial": int(peak + 1) if norms[peak] > 1.0 else 0,
           "power_norms": [float(v) for v in norms], "trials_analyzed": int(trials),
           "first_markov_parameter": float(markov[loops["delay"]]), "verdict": verdict}
    out["suggestion"] = _suggestion(scenario, joint, out, freq, loops)
    return out


def _verdict(rho: float, norm: float) -> str:
    if rho >= 1.0 - _UNIT_TOL:
        return VERDICTS[2]
    if norm < 1.0:
        return VERDICTS[0]
    return VERDICTS[1]


def _suggestion(scenario: Scenario, joint: int, res: dict, freq: dict, loops: dict) -> str:
    """What to change when learning is not monotonic (an empty string when it is)."""
    gains = scenario.gains
    if res["verdict"] == VERDICTS[0]:
        return ""
    if gains.lead < loops["delay"]:
        return (f"lead {gains.lead} < loop delay {loops['delay']}: the update cannot reach the "
                f"samples it should; set controller.lead = {loops['delay']}")
    if res["spectral_radius"] >= 1.0 - _UNIT_TOL:
        return "no convergence: reduce beta or change the lead"
    hints = []
    # smaller beta: largest scale s of βk1 with sup|1 + s βk1 e^{jωhL} P| < 1
    p = freq["response"] * np.exp(1j * freq["omega"] * scenario.grid.step_size * gains.lead)
    lg = float(gains.learning_gain[joint])
    for s in np.linspace(0.95, 0.05, 19):
        if np.max(np.abs(1.0 + s * lg * p)) < 1.0:
            hints.append(f"beta <= {s * gains.beta[joint]:.3g}")
            break
    # higher k1 (same β): rebuild the loop with k1 scaled
    for f in (1.5, 2.0, 3.0, 5.0):
        k1 = gains.k1.copy()
        k1[joint] *= f
        sc = scenario.with_overrides({"controller": {"k1": k1.tolist()}})
        lp = closed_loop(sc, loops["lin"], joint)
        lp["lin"] = loops["lin"]
        if loop_gain_response(lp, lg * f, gains.lead, scenario.grid.step_size)["bound"] < 1.0:
            hints.append(f"k1 >= {k1[joint]:.3g}")
            break
    # Q-filter: below the first frequency where |g| reaches 1 the update contracts
    above = freq["magnitude"] >= 1.0
    if above.any() and not above[0]:
        cut = freq["frequency_hz"][int(np.argmax(above))]
        hints.append(f"a Q-filter on the update with cut-off below {cut:.3g} Hz")
    return "; ".join(hints) if hints else "no simple fix found: lower beta and raise k1"


# --------------------------------------------------------------------------------------
# the coupled θ2-θ3 loop (time-invariant, MIMO) and the time-varying lifted model
# --------------------------------------------------------------------------------------
COUPLED_JOINTS = (1, 2)
"""θ2 and θ3: coupled through the inertia matrix ``M(q)`` of (29) (``m23 ≠ 0``); z1 is not
(``m12 = m13 = 0`` and ``v1`` does not depend on θ), so its SISO loop is exact."""

GROUPS = {"z1": (0,), "theta2+theta3": COUPLED_JOINTS}
"""Joint groups whose learning maps are independent in the plant core (29)-(30)."""


def reference_torque(robot, env: EnvironmentParameters, q, qd, qdd) -> np.ndarray:
    """Torque that makes the plant core accelerate as ``q̈`` at ``(q, q̇)``: inverse dynamics.

    ``τ = M(q) (q̈ - q̈(q, q̇, τ=0))`` from :func:`~scara_plant.dynamics.accelerations` (affine in
    ``τ``) and :func:`~scara_plant.dynamics.inertia_matrix`; shape (3,) [N, N m, N m].
    """
    free = np.array(accelerations(robot, env, list(q), list(qd), [0.0, 0.0, 0.0])[0])
    return np.array(inertia_matrix(robot, q[2])) @ (np.asarray(qdd, dtype=float) - free)


def plant_jacobian(robot, env: EnvironmentParameters, q, qd, qdd) -> dict:
    """Linearisation of the plant core (29)-(30) with (6) about ``(q, q̇)`` and its torque.

    Central differences of :func:`~scara_plant.dynamics.accelerations` at the torque of
    :func:`reference_torque` (the state moves along ``q̈``).

    Parameters
    ----------
    robot : ScaraParameters
    env : EnvironmentParameters
    q, qd, qdd : sequence of 3 float
        Linearisation point ``q, q̇`` [m, rad; m/s, rad/s] and acceleration ``q̈``.

    Returns
    -------
    dict
        ``state``: ``∂q̈/∂(q, q̇)``, shape (3, 6) [1/s², 1/s]; ``input``: ``∂q̈/∂τ = M(q)⁻¹``,
        shape (3, 3); ``force``: ``∂f1/∂(q, q̇)`` of the measured contact force, shape (6,).
    """
    tau = list(reference_torque(robot, env, q, qd, qdd))
    point = [float(v) for v in q] + [float(v) for v in qd]
    state = np.empty((3, 6))
    force = np.empty(6)
    for i in range(6):
        d = 1e-7 if i < 3 else 1e-6
        hi, lo = list(point), list(point)
        hi[i] += d
        lo[i] -= d
        ahi, fhi = accelerations(robot, env, hi[:3], hi[3:], tau)
        alo, flo = accelerations(robot, env, lo[:3], lo[3:], tau)
        state[:, i] = (np.array(ahi) - np.array(alo)) / (2 * d)
        force[i] = (fhi - flo) / (2 * d)
    return {"state": state, "input": np.linalg.inv(inertia_matrix(robot, q[2])), "force": force}


def coupled_linearization(scenario: Scenario, mode: Mode, joints=COUPLED_JOINTS,
                          at_time: float | None = None, coulomb: str = "ignore") -> dict:
    """Multivariable linearisation of the plant core for ``joints`` about the reference at t*.

    Unlike :func:`joint_linearization` it keeps the couplings between the joints: the
    off-diagonal entries of ``M(q)⁻¹`` and the Coriolis/centrifugal and ``∂M/∂θ3`` terms.

    Returns
    -------
    dict
        ``A`` (2n, 2n) and ``B`` (2n, n) of ``d/dt [δq, δq̇] = A [δq, δq̇] + B δτ``, ``force``
        (2n,) ``∂F/∂[δq, δq̇]`` of the measured force on the first joint of ``joints`` when it
        is z1 (else zeros), ``joints``, ``time`` t*.
    """
    t = linearization_time(scenario, at_time)
    robot = _analysis_robot(scenario, coulomb)
    xd, xd_dot, xd_ddot = scenario.trajectory.at(t)
    env = _mode_environment(scenario, mode, xd[0])
    jac = plant_jacobian(robot, env, xd, xd_dot, xd_ddot)
    idx = list(joints)
    cols = idx + [3 + i for i in idx]
    n = len(idx)
    a = np.zeros((2 * n, 2 * n))
    a[:n, n:] = np.eye(n)
    a[n:, :] = jac["state"][np.ix_(idx, cols)]
    b = np.vstack([np.zeros((n, n)), jac["input"][np.ix_(idx, idx)]])
    force = jac["force"][cols] if CONTACT_JOINT in idx else np.zeros(2 * n)
    return {"A": a, "B": b, "force": force, "joints": tuple(idx), "time": t}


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


def loop_gain_response_mimo(loops: dict, learning_gain, lead: int, step_size: float,
                            omega: np.ndarray | None = None) -> dict:
    """``σ_max(I + e^{jωhL} P(e^{jωh}) Λ)`` on a grid up to Nyquist: the long-trial bound.

    Returns
    -------
    dict
        As :func:`loop_gain_response` (``magnitude`` is the largest singular value).
    """
    omega = _omega_grid(step_size) if omega is None else np.asarray(omega, dtype=float)
    p = ct.frequency_response(loops["learning"], omega, squeeze=False).complex   # (p, m, F)
    p = np.moveaxis(p, -1, 0)
    lam = np.asarray(learning_gain, dtype=float)
    g = np.eye(p.shape[1])[None] + np.exp(1j * omega * step_size * lead)[:, None, None] * p * lam
    mag = np.linalg.svd(g, compute_uv=False)[:, 0]
    i = int(np.argmax(mag))
    return {"omega": omega, "frequency_hz": omega / (2 * math.pi), "magnitude": mag,
            "bound": float(mag[i]), "peak_frequency_hz": float(omega[i] / (2 * math.pi))}


def coupled_learning(scenario: Scenario, mode: Mode, joints=COUPLED_JOINTS, trials: int = 10,
                     at_time: float | None = None, coulomb: str = "ignore") -> dict:
    """Check 5 for the coupled loop of ``joints`` (default θ2-θ3), time-invariant about t*.

    Returns
    -------
    dict
        ``joints``, ``spectral_radius``, ``lifted_norm``, ``monotonic_bound`` (``sup_ω σ_max``),
        ``peak_frequency_hz``, ``transient_growth``, ``power_norms``, ``closed_loop_stable``,
        ``pole_radius``, ``verdict``, ``suggestion``.
    """
    lin = coupled_linearization(scenario, mode, joints, at_time, coulomb)
    loops = coupled_closed_loop(scenario, lin)
    poles = loops["learning"].poles()
    radius = float(np.max(np.abs(poles))) if poles.size else 0.0
    lg = scenario.gains.learning_gain[list(joints)]
    lifted = LiftedLearningMIMO(markov_blocks(loops["learning"], scenario.grid.samples), lg,
                                scenario.gains.lead, loops["delay"])
    freq = loop_gain_response_mimo(loops, lg, scenario.gains.lead, scenario.grid.step_size)
    return _learning_entry(scenario, lifted, trials, radius, freq, joints)


def _learning_entry(scenario, lifted, trials, radius, freq, joints, tol=1e-5, max_iter=60):
    rho = lifted.spectral_radius()
    norms = lifted.power_norms(max(1, int(trials)), tol, max_iter, stop_below_one=True)
    peak = int(np.argmax(norms))
    out = {"joints": [JOINTS[i] for i in joints], "spectral_radius": rho,
           "lifted_norm": float(norms[0]),
           "monotonic_bound": None if freq is None else freq["bound"],
           "peak_frequency_hz": None if freq is None else freq["peak_frequency_hz"],
           "transient_growth": float(max(1.0, norms[peak])),
           "transient_peak_trial": int(peak + 1) if norms[peak] > 1.0 else 0,
           "power_norms": [float(v) for v in norms], "trials_analyzed": int(trials),
           "closed_loop_stable": bool(radius < 1.0), "pole_radius": radius,
           "verdict": _verdict(rho, norms[0]) if radius < 1.0 else VERDICTS[2]}
    out["suggestion"] = ""
    if out["verdict"] != VERDICTS[0]:
        if radius >= 1.0:
            out["suggestion"] = "the feedback loop is unstable without learning: raise k1 or a"
        elif lifted.lead < lifted.delay:
            out["suggestion"] = f"set controller.lead = {lifted.delay}"
        elif freq is not None and freq["bound"] >= 1.0:
            out["suggestion"] = "lower beta on these joints or a Q-filter on the update"
    return out


# -- the linear time-varying lifted model along the reference ---------------------------
def time_varying_linearization(scenario: Scenario, mode: Mode, coulomb: str = "ignore",
                               stride: int = 1) -> dict:
    """The plant core linearised about the reference at every ``stride``-th sample, sampled.

    At the middle ``t_j + h/2`` of each sample (of every ``stride``-th; held in between) the
    plant core is linearised about ``X_d, Ẋ_d`` with the inverse-dynamics torque
    (:func:`plant_jacobian`; the real plane of the scenario, ``K_s`` of ``mode``, at its nominal
    height ``X_s``) and discretised exactly with the torque held over the sample
    (ZOH, ``expm`` of the augmented matrix).

    Returns
    -------
    dict
        ``Ad`` (N, 6, 6), ``Bd`` (N, 6, 3) of ``[δq, δq̇][j+1] = Ad_j [δq, δq̇][j] + Bd_j δτ_j``,
        ``force`` (N, 6) ``∂F/∂[δq, δq̇]`` at ``t_j``, ``stride``.
    """
    if isinstance(stride, bool) or not isinstance(stride, (int, np.integer)) or stride < 1:
        from lic_controller.parameters import ParameterError
        raise ParameterError("stride", stride, "an integer >= 1 (samples)")
    h, n = scenario.grid.step_size, scenario.grid.samples
    robot = _analysis_robot(scenario, coulomb)
    base = scenario.environment
    env = EnvironmentParameters(mode.stiffness, base.contact_height,
                                base.contact_damping if mode.stiffness else 0.0)
    points = np.arange(0, n, stride)
    xd, vd, ad = scenario.trajectory.sample((points + 0.5) * h)
    xs, vs, _ = scenario.trajectory.sample(points * h)
    aug = np.zeros((points.size, 9, 9))
    aug[:, :3, 3:6] = np.eye(3)
    force = np.zeros((points.size, 6))
    for k in range(points.size):
        jac = plant_jacobian(robot, env, xd[k], vd[k], ad[k])
        aug[k, 3:6, :6] = jac["state"]
        aug[k, 3:6, 6:] = jac["input"]
        if mode.stiffness:       # the force the controller measures at the sample instant t_j
            z, zd = float(xs[k, 0]), float(vs[k, 0])
            force[k, 0] = (contact_force(env, z + 1e-7, zd) - contact_force(env, z - 1e-7, zd)) / 2e-7
            force[k, 3] = (contact_force(env, z, zd + 1e-6) - contact_force(env, z, zd - 1e-6)) / 2e-6
    disc = _batched_expm(aug * h)
    rep = np.minimum(np.arange(n) // stride, points.size - 1)
    return {"Ad": disc[rep, :6, :6], "Bd": disc[rep, :6, 6:], "force": force[rep],
            "stride": int(stride)}


def _batched_expm(mats: np.ndarray) -> np.ndarray:
    """``exp`` of a stack of small matrices, shape (K, n, n): scaling and squaring with an
    order-14 Taylor polynomial (``||M / 2^s||_1 <= 0.5``: truncation below 1e-16), vectorised
    over the stack (scipy's ``expm`` costs ~1 ms per 9x9 call here)."""
    norm = float(np.max(np.abs(mats).sum(axis=1))) if mats.size else 0.0
    squarings = max(0, int(math.ceil(math.log2(norm / 0.5)))) if norm > 0.5 else 0
    scaled = mats / (2.0 ** squarings)
    eye = np.broadcast_to(np.eye(mats.shape[-1]), mats.shape)
    out = eye.copy()
    term = eye.copy()
    for k in range(1, 15):
        term = term @ scaled / k
        out = out + term
    for _ in range(squarings):
        out = out @ out
    return out


class TimeVaryingLearning(_LiftedMap):
    """The lifted learning map of the linear time-varying loop along the reference.

    State ``x = [δq, δq̇, y]`` (plus the held torque under the Jacobi master), per sample
    ``x[j+1] = A_j x[j] + B_j m[j]``, ``z[j] = C x[j]`` with the diagonal law (13) and
    compensator (16) closed around the sampled plant of :func:`time_varying_linearization`.
    ``P`` is applied by running that recursion (and its adjoint backwards): O(N) per product.

    Parameters
    ----------
    scenario : Scenario
    lin : dict
        From :func:`time_varying_linearization`.
    """

    def __init__(self, scenario: Scenario, lin: dict):
        g = scenario.gains
        h = scenario.grid.step_size
        self.samples, self.channels = scenario.grid.samples, 3
        jacobi = scenario.master == "jacobi"
        self._setup(g.learning_gain, g.lead, 2 if jacobi else 1)
        lp, lv, lr = compensator_gains(scenario.target, g)
        phi, gamma = compensator_discretization(g.alpha, h)
        nx = 12 if jacobi else 9
        c = np.zeros((3, nx))
        c[:, :3], c[:, 3:6], c[:, 6:9] = -np.diag(g.a), -np.eye(3), np.eye(3)
        ad, bd, fs = lin["Ad"], lin["Bd"], lin["force"]
        n = self.samples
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
        self.A, self.B, self.C = a, b, c
        self._at = np.ascontiguousarray(np.swapaxes(a, 1, 2))
        self._chunks = self._build_chunks(64)

    def _build_chunks(self, length: int) -> list:
        """Per chunk of ``length`` samples: ``z_c = O x_c + T u_c``, ``x_{c+1} = Φ x_c + R u_c``.

        Exact (the same recursion, grouped); a product with ``P`` then costs N/length
        small dense products instead of N Python steps.
        """
        a, b, c = self.A, self.B, self.C
        nx, p = a.shape[1], self.channels
        chunks = []
        for start in range(0, self.samples, length):
            n = min(length, self.samples - start)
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
        out = np.empty((self.samples, self.channels))
        x = np.zeros(self.A.shape[1])
        for start, n, obs, toe, phi, reach in self._chunks:
            uc = u[start:start + n].ravel()
            out[start:start + n] = (obs @ x + toe @ uc).reshape(n, self.channels)
            x = phi @ x + reach @ uc
        return out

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


def time_varying_learning(scenario: Scenario, mode: Mode, trials: int = 10,
                          coulomb: str = "ignore", stride: int = 1, model=None) -> dict:
    """Check 5 on the time-varying lifted model, per independent joint group (:data:`GROUPS`).

    ``ρ(G)`` exactly (block-diagonal), ``||G^k||`` by power iteration (tolerance 1e-4);
    ``monotonic_bound`` and ``peak_frequency_hz`` are None (no frequency response of a
    time-varying map).

    Returns
    -------
    dict
        group name -> entry (as :func:`coupled_learning`).
    """
    model = model or time_varying_model(scenario, mode, coulomb, stride)
    out = {}
    for name, joints in GROUPS.items():
        sub = model.restricted(joints)
        entry = _learning_entry(scenario, sub, trials, 0.0, None, joints, tol=1e-4, max_iter=40)
        del entry["closed_loop_stable"], entry["pole_radius"]
        entry["stride"] = int(stride)
        out[name] = entry
    return out


# --------------------------------------------------------------------------------------
# check 6: the theorem's sufficient condition (23)
# --------------------------------------------------------------------------------------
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
    robot = _analysis_robot(scenario, coulomb)
    times = np.linspace(0.0, scenario.grid.duration, points)
    xd, xdd, xddd = scenario.trajectory.sample(times)
    env = _mode_environment(scenario, mode, float(np.min(xd[:, 0])))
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


# --------------------------------------------------------------------------------------
# the whole report
# --------------------------------------------------------------------------------------
def analyze_joint(scenario: Scenario, joint: int, mode: Mode, trials: int = 10,
                  at_time: float | None = None, coulomb: str = "ignore",
                  with_response: bool = False) -> dict:
    """Checks 1-5 for one joint in one mode (see the module docstring).

    Returns
    -------
    dict
        ``linearization``, ``compensator``, ``impedance_error_map``, ``target_impedance``,
        ``feedback`` and the learning entries of :func:`learning_convergence` at top level
        (``spectral_radius``, ``lifted_norm``, ``monotonic_bound``, ``peak_frequency_hz``,
        ``closed_loop_stable``, ``verdict``, ...). With ``with_response`` the frequency
        response of ``|1 + βk1 e^{jωhL}P|`` is kept under ``_loop_gain`` (arrays, not JSON).
    """
    lin = joint_linearization(scenario, mode, joint, at_time, coulomb)
    loops = closed_loop(scenario, lin, joint)
    loops["lin"] = lin
    fb = feedback_stability(loops)
    freq = loop_gain_response(loops, float(scenario.gains.learning_gain[joint]),
                              scenario.gains.lead, scenario.grid.step_size)
    learn = learning_convergence(scenario, joint, loops, trials, freq)
    entry = {"joint": JOINTS[joint], "mode": mode.name, "environment_stiffness": mode.stiffness
             if joint == CONTACT_JOINT else 0.0,
             **learn, "closed_loop_stable": fb["closed_loop_stable"], "feedback": fb,
             "compensator": compensator_passivity(scenario, joint, mode),
             "impedance_error_map": impedance_error_map(scenario, joint),
             "target_impedance": target_impedance(scenario, joint, mode),
             "linearization": lin}
    if not fb["closed_loop_stable"]:
        entry["verdict"] = VERDICTS[2]
        entry["suggestion"] = "the feedback loop is unstable without learning: raise k1 or a"
    if with_response:
        entry["_loop_gain"] = freq
    return entry


def analyze(scenario: Scenario, stiffnesses=(), trials: int = 10, at_time: float | None = None,
            coulomb: str = "ignore", bounds: dict | None = None,
            with_response: bool = False, time_varying: bool = False, stride: int = 1) -> dict:
    """All checks for every joint and mode of ``scenario``.

    Parameters
    ----------
    scenario : Scenario
    stiffnesses : sequence of float
        Further environment stiffnesses ``K_s`` [N/m] to analyse in contact.
    trials : int
        ``K`` for the transient growth ``max_{k<=K} ||G^k||``.
    at_time : float, optional
        Linearisation instant on the reference [s] (default the middle of the trial).
    coulomb : {"ignore", "slope"}
        Treatment of the smooth Coulomb friction.
    bounds : dict, optional
        Bounds for (23) (any of :data:`BOUND_NAMES`); missing ones are estimated.
    with_response : bool
        Keep the loop-gain frequency responses (for :func:`plot_loop_gain`).
    time_varying : bool
        Also the lifted model linearised along the reference (:func:`time_varying_learning`;
        seconds per mode for the paper's 3600 samples).
    stride : int
        With ``time_varying``: linearise every ``stride``-th sample (>= 1).

    Returns
    -------
    dict
        A JSON-ready document (unless ``with_response``): ``scenario``, ``settings``,
        ``joints`` -> joint -> mode -> entry (see :func:`analyze_joint`), ``coupled`` -> mode
        -> the θ2-θ3 loop (:func:`coupled_learning`), ``time_varying`` -> mode -> group ->
        entry (only with ``time_varying``), and ``sufficient_condition`` -> joint -> mode.
    """
    modes = analysis_modes(scenario, stiffnesses)
    joints: dict = {name: {} for name in JOINTS}
    suff: dict = {name: {} for name in JOINTS}
    cache: dict = {}
    for mode in modes:
        est = estimate_bounds(scenario, mode, coulomb)
        use = {**est, **(bounds or {})}
        for j, name in enumerate(JOINTS):
            lin = joint_linearization(scenario, mode, j, at_time, coulomb)
            key = (j, tuple(round(v, 12) for v in lin.values()))
            if key not in cache:
                cache[key] = analyze_joint(scenario, j, mode, trials, at_time, coulomb, with_response)
            entry = dict(cache[key])
            entry["mode"] = mode.name
            joints[name][mode.name] = entry
            suff[name][mode.name] = sufficient_condition(scenario, j, mode, use)
    coupled: dict = {}
    for mode in modes:   # the plane acts on z only: the θ2-θ3 loop repeats unless it changes
        lin = coupled_linearization(scenario, mode, COUPLED_JOINTS, at_time, coulomb)
        key = ("coupled", np.round(np.concatenate([lin["A"].ravel(), lin["B"].ravel()]), 12).tobytes())
        if key not in cache:
            cache[key] = coupled_learning(scenario, mode, COUPLED_JOINTS, trials, at_time, coulomb)
        coupled[mode.name] = dict(cache[key])
    report_tv = None
    if time_varying:
        report_tv = {m.name: time_varying_learning(scenario, m, trials, coulomb, stride)
                     for m in modes}
    out = {"scenario": scenario.name,
            "settings": {"step_size": scenario.grid.step_size, "samples": scenario.grid.samples,
                         "lead": scenario.gains.lead, "master": scenario.master,
                         "trials_analyzed": int(trials), "coulomb_friction": coulomb,
                         "linearized_at_s": linearization_time(scenario, at_time),
                         "modes": {m.name: m.stiffness for m in modes},
                         "time_varying": bool(time_varying), "stride": int(stride)},
           "joints": joints, "coupled": coupled, "sufficient_condition": suff}
    if report_tv is not None:
        out["time_varying"] = report_tv
    return out


def _complex_list(values) -> list:
    return [[float(np.real(v)), float(np.imag(v))] for v in np.atleast_1d(values)]


def strip_responses(report: dict) -> dict:
    """A copy of ``report`` without the ``_loop_gain`` arrays (JSON-ready)."""
    out = dict(report)
    out["joints"] = {j: {m: {k: v for k, v in e.items() if k != "_loop_gain"}
                         for m, e in modes.items()} for j, modes in report["joints"].items()}
    return out


def format_table(report: dict) -> str:
    """The compact human table: one row per joint and mode, then the coupled θ2-θ3 loop
    (time-invariant, MIMO) and, if computed, the time-varying model (mode ``… LTV``)."""
    w = 13
    head = (f"{'joint':<{w}} {'mode':<19} {'CL':<3} {'PM°':>6} {'ζ(28)':>6} {'ρ(G)':>8} "
            f"{'||G||':>7} {'sup|g|':>7} {'f_pk Hz':>8} {'max||G^k||':>10} {'l1,l2,l3 ≥0':<12} verdict")
    rows = [head, "-" * len(head)]

    def num(v, fmt):
        return "-" if v is None else format(v, fmt)

    for joint, modes in report["joints"].items():
        for mode, e in modes.items():
            pm = e["feedback"]["phase_margin_deg"]
            sc = report["sufficient_condition"][joint][mode]
            growth = e["transient_growth"]
            rows.append(
                f"{joint:<{w}} {mode:<19} {'ok' if e['closed_loop_stable'] else 'NO':<3} "
                f"{num(pm, '.0f'):>6} "
                f"{e['target_impedance']['damping_ratio']:>6.2f} {e['spectral_radius']:>8.5f} "
                f"{e['lifted_norm']:>7.4f} {e['monotonic_bound']:>7.4f} "
                f"{e['peak_frequency_hz']:>8.3g} {growth:>10.3g} "
                f"{'yes' if sc['satisfied'] else 'no':<12} {e['verdict']}")
            if e.get("suggestion"):
                rows.append(f"{'':<{w + 20}}-> {e['suggestion']}")
    coupled = [("theta2+theta3", mode, e, e["closed_loop_stable"])
               for mode, e in report.get("coupled", {}).items()]
    varying = [(group, f"{mode} LTV", e, None)
               for mode, groups in report.get("time_varying", {}).items()
               for group, e in groups.items()]
    for group, mode, e, stable in coupled + varying:
        rows.append(
            f"{group:<{w}} {mode:<19} {'-' if stable is None else ('ok' if stable else 'NO'):<3} "
            f"{'-':>6} {'-':>6} {e['spectral_radius']:>8.5f} {e['lifted_norm']:>7.4f} "
            f"{num(e['monotonic_bound'], '.4f'):>7} {num(e['peak_frequency_hz'], '.3g'):>8} "
            f"{e['transient_growth']:>10.3g} {'-':<12} {e['verdict']}")
        if e.get("suggestion"):
            rows.append(f"{'':<{w + 20}}-> {e['suggestion']}")
    s = report["settings"]
    rows.append(f"h = {s['step_size']:.6g} s, N = {s['samples']}, lead = {s['lead']}, "
                f"master = {s['master']}, K = {s['trials_analyzed']} trials, Coulomb friction "
                f"{s['coulomb_friction']}d, linearised at t = {s['linearized_at_s']:.3g} s"
                + (f"; LTV: along the reference, every {s['stride']} sample(s)"
                   if s.get("time_varying") else ""))
    return "\n".join(rows)


def plot_loop_gain(report: dict, path: str) -> str:
    """Plot ``|1 + βk1 e^{jωhL} P(e^{jωh})|`` per joint and mode against frequency, with 1.

    ``report`` must come from :func:`analyze` with ``with_response=True``. Writes ``path``
    (any format matplotlib knows from the suffix) and returns it.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(report["joints"]), figsize=(13, 4), sharey=True)
    for ax, (joint, modes) in zip(np.atleast_1d(axes), report["joints"].items()):
        for mode, e in modes.items():
            g = e["_loop_gain"]
            ax.semilogx(g["frequency_hz"], g["magnitude"], label=f"{mode} (sup {g['bound']:.3f})")
        ax.axhline(1.0, color="k", lw=0.8, ls="--", label="1 (monotonic limit)")
        ax.set_title(joint)
        ax.set_xlabel("frequency [Hz]")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    np.atleast_1d(axes)[0].set_ylabel(r"$|1 + \beta k_1 e^{j\omega hL} P(e^{j\omega h})|$")
    fig.suptitle(f"learning loop gain, scenario {report['scenario']}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


__all__ = ["JOINTS", "Mode", "analysis_modes", "joint_linearization", "plant_system",
           "compensator_system", "closed_loop", "compensator_passivity", "impedance_error_map",
           "target_impedance", "feedback_stability", "markov_parameters", "LiftedLearning",
           "loop_gain_response", "learning_convergence", "estimate_bounds",
           "sufficient_condition", "analyze_joint", "analyze", "strip_responses",
           "format_table", "plot_loop_gain", "BOUND_NAMES", "VERDICTS", "COUPLED_JOINTS",
           "GROUPS", "reference_torque", "plant_jacobian", "coupled_linearization",
           "coupled_closed_loop", "markov_blocks", "LiftedLearningMIMO", "loop_gain_response_mimo",
           "coupled_learning", "time_varying_linearization", "TimeVaryingLearning",
           "time_varying_model", "time_varying_learning"]
