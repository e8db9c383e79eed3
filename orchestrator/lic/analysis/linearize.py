"""Operating modes and the linearisation of the plant core (29)-(30) with the environment (6).

The analysis linearises the numpy plant core (:mod:`scara_plant.dynamics`, the same code the
plant FMU runs) by central differences about the reference (33):

* :class:`Mode`, :func:`analysis_modes` -- free motion, contact with the scenario's ``K_s``
  and with further stiffnesses; :func:`linearization_time` -- the instant ``t*``;
* :func:`joint_linearization` -- the diagonal SISO loop of one joint at ``t*``;
* :func:`coupled_linearization` -- the θ2-θ3 loop with its couplings through ``M(q)`` (29)
  (:data:`COUPLED_JOINTS`, :data:`GROUPS`), from :func:`plant_jacobian` at the torque of
  :func:`reference_torque` (inverse dynamics);
* :func:`time_varying_linearization` -- the plant linearised along the reference at every
  sample and discretised with the torque held (ZOH, batched matrix exponentials).
"""
from __future__ import annotations

from dataclasses import dataclass, replace
import math

import numpy as np

from scara_plant.dynamics import accelerations, contact_force, inertia_matrix
from scara_plant.parameters import EnvironmentParameters

from ..scenario import Scenario

JOINTS = ("z1", "theta2", "theta3")
"""Joint names in the order of ``X = [z1, θ2, θ3]`` (31)."""

CONTACT_JOINT = 0
"""The environment (6) acts on the z axis only (34)."""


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
    return contact_modes(scenario.environment.contact_stiffness, stiffnesses)


def contact_modes(contact_stiffness: float, stiffnesses=()) -> list[Mode]:
    """Free motion, contact with ``contact_stiffness`` (the scenario's ``K_s`` [N/m]; none
    where it is 0) and with each of ``stiffnesses`` [N/m] not already among them: the modes of
    the SCARA's and a robot's analysis alike."""
    modes = [Mode("free", 0.0)]
    if contact_stiffness > 0.0:
        modes.append(Mode("contact", contact_stiffness))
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


def analysis_robot(scenario: Scenario, coulomb: str):
    """The scenario's robot as linearised: smooth Coulomb friction left out (``"ignore"``) or
    kept, so that its slope enters (``"slope"``)."""
    if coulomb == "ignore":
        return replace(scenario.robot, coulomb_friction=(0.0, 0.0, 0.0))
    if coulomb == "slope":
        return scenario.robot
    raise ValueError(f"coulomb must be 'ignore' or 'slope', got {coulomb!r}")


def mode_environment(scenario: Scenario, mode: Mode, z: float) -> EnvironmentParameters:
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
    robot = analysis_robot(scenario, coulomb)
    xd, xd_dot, _ = scenario.trajectory.at(t)
    env = mode_environment(scenario, mode, xd[0])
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
    robot = analysis_robot(scenario, coulomb)
    xd, xd_dot, xd_ddot = scenario.trajectory.at(t)
    env = mode_environment(scenario, mode, xd[0])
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
    robot = analysis_robot(scenario, coulomb)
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


def mode_at(scenario: Scenario, t: float) -> Mode:
    """The mode of the reference at ``t``: in contact (the scenario's ``K_s``) while
    ``X_d,1(t)`` is below the plane's nominal height ``X_s``, else free motion."""
    ks = scenario.environment.contact_stiffness
    xd, _, _ = scenario.trajectory.at(float(t))
    touching = ks > 0.0 and xd[0] < scenario.environment.contact_height
    return Mode("contact", ks) if touching else Mode("free", 0.0)


def contact_height_sensitivity(scenario: Scenario, mode: Mode, joints, at_time: float | None = None,
                               coulomb: str = "ignore") -> dict:
    """How a change of the plane's height ``X_s`` moves the plant core at the linearisation
    point of :func:`coupled_linearization` (central differences).

    Returns
    -------
    dict
        ``acceleration``: ``∂q̈/∂X_s`` of ``joints`` [1/s²], shape (p,); ``force``:
        ``∂F_1/∂X_s`` of the measured contact force [N/m] (``K_s`` in contact, 0 in free motion).
    """
    t = linearization_time(scenario, at_time)
    robot = analysis_robot(scenario, coulomb)
    xd, xd_dot, xd_ddot = scenario.trajectory.at(t)
    env = mode_environment(scenario, mode, xd[0])
    tau = list(reference_torque(robot, env, xd, xd_dot, xd_ddot))
    d = 1e-7
    out = []
    for sign in (1.0, -1.0):
        shifted = replace(env, contact_height=env.contact_height + sign * d)
        out.append(accelerations(robot, shifted, list(xd), list(xd_dot), tau))
    (ahi, fhi), (alo, flo) = out
    acc = (np.array(ahi) - np.array(alo)) / (2 * d)
    return {"acceleration": acc[list(joints)], "force": float((fhi - flo) / (2 * d))}
