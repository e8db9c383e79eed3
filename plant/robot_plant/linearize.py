"""The robot plant linearised along a task-space reference and sampled as it runs.

For the lifted learning maps of the analysis (``z_{k+1} = G z_k``): at every sample ``j`` the
plant is linearised about the reference ``X_d, Ẋ_d, Ẍ_d`` (inverse kinematics, the joint
rates and accelerations of (3), and the inverse-dynamics torque that makes the robot follow
it, the plane at its nominal height pushing where the reference is inside it), and
discretised exactly with the joint torque held over the sample, as :class:`~robot_plant.plant.RobotPlant`
runs it (``τ_j = J_X(q_j)ᵀ T_j`` at the sample instant).

Derivatives: the rigid-body part is pinocchio's analytical ``computeABADerivatives``
(``∂q̈/∂q``, ``∂q̈/∂q̇``, ``M̄⁻¹``); friction is differentiated analytically; the contact
torque ``J_vᵀ n f`` and the task Jacobian's change with ``q`` (second-order kinematics) by
central differences of pinocchio's frame Jacobian.

The result is in task-space deviations ``s = [δX, δẊ]`` (``δX = J δq``,
``δẊ = J δq̇ + ∂(J q̇_d)/∂q δq``), so that the controller's ``e = -δX``, ``ė = -δẊ`` are fixed
rows: ``s[j+1] = A_j s[j] + B_j δT_j``, ``δF_j = K_j s[j]``.
"""
from __future__ import annotations

import numpy as np

from .model import require_pinocchio
from .plant import RobotPlant


def _expm_batch(mats: np.ndarray) -> np.ndarray:
    """``exp`` of a stack of small matrices: scaling and squaring, order-14 Taylor."""
    norm = float(np.max(np.abs(mats).sum(axis=1))) if mats.size else 0.0
    squarings = max(0, int(np.ceil(np.log2(norm / 0.5)))) if norm > 0.5 else 0
    scaled = mats / (2.0 ** squarings)
    out = np.broadcast_to(np.eye(mats.shape[-1]), mats.shape).copy()
    term = out.copy()
    for k in range(1, 15):
        term = term @ scaled / k
        out = out + term
    for _ in range(squarings):
        out = out @ out
    return out


def reference_joint_states(plant: RobotPlant, xd, xd_dot, xd_ddot, seed=None):
    """Joint trajectory of a task-space reference: ``q`` by inverse kinematics (warm-started
    along the samples), ``q̇ = J⁻¹ Ẋ_d``, ``q̈ = J⁻¹ (Ẍ_d - J̇ q̇)``.

    Returns
    -------
    (q, qd, qdd) : ndarray, each (N, n)
    """
    task = plant.task
    n = plant.n
    q = np.zeros((len(xd), n))
    qd = np.zeros_like(q)
    qdd = np.zeros_like(q)
    guess = plant.robot_model.q0 if seed is None else np.asarray(seed, dtype=float)
    for j in range(len(xd)):
        guess = task.inverse(xd[j], guess, name=f"reference sample {j}")
        _, jac, _ = task.kinematics(guess, None, check=False)
        q[j] = guess
        qd[j] = np.linalg.solve(jac, xd_dot[j])
        drift = task.acceleration(guess, qd[j], np.zeros(n))          # J̇ q̇
        qdd[j] = np.linalg.solve(jac, xd_ddot[j] - drift)
    return q, qd, qdd


class Linearization:
    """Jacobians of the plant core at one point ``(q, q̇, q̈)`` of the reference.

    Parameters
    ----------
    plant : RobotPlant
        Its model, friction and plane (``plane.height`` nominal) are used.
    """

    def __init__(self, plant: RobotPlant):
        self.pin = require_pinocchio()
        self.plant = plant
        self.model = plant.robot_model.model
        self.data = self.model.createData()
        self.n = plant.n
        rm = plant.robot_model
        self.viscous, self.coulomb = rm.viscous, rm.coulomb
        self.vc = plant.robot.coulomb_velocity
        self.plane = plant.plane
        self.normal = np.array(plant.plane.normal)

    def _jv(self, q):
        pin = self.pin
        return pin.computeFrameJacobian(self.model, self.data, q, self.plant.robot_model.frame,
                                        pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:3]

    def contact(self, q, qd):
        """``(f, ∂f/∂q, ∂f/∂q̇, n·J_v)`` of the plane's push at ``(q, q̇)`` (zeros out of contact)."""
        n = self.n
        depth = self.plant.dynamics.depth(q)
        jn = self.normal @ self._jv(q)
        f = self.plane.stiffness * depth - self.plane.damping * float(jn @ qd)
        if self.plane.stiffness == 0.0 or depth <= 0.0 or f <= 0.0:
            return 0.0, np.zeros(n), np.zeros(n), jn
        eps = 1e-7
        djn_v = np.empty(n)                            # ∂(n·J_v q̇)/∂q
        for i in range(n):
            dq = np.zeros(n)
            dq[i] = eps
            djn_v[i] = float((self.normal @ (self._jv(q + dq) - self._jv(q - dq))) @ qd) / (2 * eps)
        return (f, -self.plane.stiffness * jn - self.plane.damping * djn_v,
                -self.plane.damping * jn, jn)

    def inverse_dynamics(self, q, qd, qdd):
        """The joint torque that makes the plant core accelerate as ``q̈`` at ``(q, q̇)``."""
        pin = self.pin
        tau = pin.rnea(self.model, self.data, q, qd, qdd)    # with the armature (pinocchio >= 3)
        tau = tau + self.viscous * qd + self.coulomb * np.tanh(qd / self.vc)
        f, _, _, jn = self.contact(q, qd)
        return tau - f * jn

    def joint_jacobians(self, q, qd, tau):
        """``(∂q̈/∂q, ∂q̈/∂q̇, ∂q̈/∂τ)`` of the plant core at ``(q, q̇)`` with torque ``τ``.

        ``q̈ = M̄⁻¹(τ - V̄ - friction(q̇) + J_vᵀ n f)``; the contact torque's derivative includes
        ``∂J_v/∂q`` (central differences).
        """
        pin = self.pin
        n = self.n
        f, dfdq, dfdv, jn = self.contact(q, qd)
        sech2 = 1.0 - np.tanh(qd / self.vc) ** 2
        u = tau - self.viscous * qd - self.coulomb * np.tanh(qd / self.vc) + f * jn
        ddq_dq, ddq_dv, minv = pin.computeABADerivatives(self.model, self.data, q, qd, u)
        minv = np.triu(minv) + np.triu(minv, 1).T
        dfric = np.diag(self.viscous + self.coulomb * sech2 / self.vc)
        dcq = np.outer(jn, dfdq)                        # ∂(J_vᵀ n f)/∂q
        if f:
            eps = 1e-7
            for i in range(n):
                dq = np.zeros(n)
                dq[i] = eps
                dcq[:, i] += f * (self.normal @ (self._jv(q + dq) - self._jv(q - dq))) / (2 * eps)
        dcv = np.outer(jn, dfdv)
        return (np.array(ddq_dq) + minv @ dcq, np.array(ddq_dv) + minv @ (dcv - dfric), minv)

    def task_jacobians(self, q, qd, torque):
        """At ``(q, q̇)``: ``J_X``, ``∂(J_X q̇)/∂q`` and ``∂(J_X(q)ᵀ T)/∂q`` for the task force ``T``."""
        task = self.plant.task
        n = self.n
        jac = task.jacobian(q, check=False)
        eps = 1e-7
        jd = np.empty((n, n))
        g = np.empty((n, n))
        for i in range(n):
            dq = np.zeros(n)
            dq[i] = eps
            jp = task.jacobian(q + dq, check=False)
            jm = task.jacobian(q - dq, check=False)
            jd[:, i] = (jp - jm) @ qd / (2 * eps)
            g[:, i] = (jp - jm).T @ torque / (2 * eps)
        return jac, jd, g


def sampled_model(plant: RobotPlant, reference, times, step_size: float):
    """The plant linearised along ``reference`` and sampled with the joint torque held.

    Parameters
    ----------
    plant : RobotPlant
    reference : object with ``sample(times) -> (X_d, Ẋ_d, Ẍ_d)``
    times : ndarray, shape (N,)
        Sample instants ``t_j``.
    step_size : float
        ``h`` [s].

    Returns
    -------
    dict
        ``A`` (N, 2n, 2n), ``B`` (N, 2n, n): ``s[j+1] = A_j s[j] + B_j δT_j`` with
        ``s = [δX, δẊ]`` (task-space deviations from the reference at the sample instants);
        ``force`` (N, n, 2n): ``δF_j = force_j s[j]``; ``q``, ``qd`` (N, n) the reference's
        joint states; ``torque`` (N, n) the reference's task-space force ``T_d = J_X⁻ᵀ τ_d``.

    Notes
    -----
    The continuous Jacobians are taken at the middle of each sample (as the SCARA analysis
    does) and held over it; the outputs and the torque map ``J_X(q_j)ᵀ`` at ``t_j``; ``s`` at
    ``t_j + h`` in the coordinates of the reference there (so ``times`` need not be the
    whole grid: a stride reuses ``A_j`` for the samples after ``t_j``).
    """
    lin = Linearization(plant)
    n = plant.n
    h = float(step_size)
    times = np.asarray(times, dtype=float)
    q, qd, qdd = reference_joint_states(plant, *reference.sample(times))
    qm, qdm, qddm = reference_joint_states(plant, *reference.sample(times + 0.5 * h), seed=q[0])
    qn, qdn, _ = reference_joint_states(plant, *reference.sample(times + h), seed=q[0])
    N = times.size
    aug = np.zeros((N, 3 * n, 3 * n))
    aug[:, :n, n:2 * n] = np.eye(n)
    trans = np.zeros((N, 2 * n, 2 * n))        # s = trans @ [δq, δq̇] at t_j
    nxt = np.zeros((N, 2 * n, 2 * n))          # ... at t_j + h
    held = np.zeros((N, n, n))                 # ∂(J_X(q_j)ᵀ T_d,j)/∂q_j
    jt = np.zeros((N, n, n))                   # J_X(q_j)ᵀ
    force = np.zeros((N, n, 2 * n))
    torque = np.zeros((N, n))
    for j in range(N):
        tau_m = lin.inverse_dynamics(qm[j], qdm[j], qddm[j])
        dq, dv, minv = lin.joint_jacobians(qm[j], qdm[j], tau_m)
        aug[j, n:2 * n, :n] = dq
        aug[j, n:2 * n, n:2 * n] = dv
        aug[j, n:2 * n, 2 * n:] = minv
        tau = lin.inverse_dynamics(q[j], qd[j], qdd[j])
        jac0 = plant.task.jacobian(q[j], check=False)
        torque[j] = np.linalg.solve(jac0.T, tau)
        jac, jd, g = lin.task_jacobians(q[j], qd[j], torque[j])
        trans[j, :n, :n] = jac
        trans[j, n:, :n] = jd
        trans[j, n:, n:] = jac
        held[j] = g
        jt[j] = jac.T
        jac1, jd1, _ = lin.task_jacobians(qn[j], qdn[j], torque[j])
        nxt[j, :n, :n] = jac1
        nxt[j, n:, :n] = jd1
        nxt[j, n:, n:] = jac1
        f, dfdq, dfdv, _ = lin.contact(q[j], qd[j])
        if f:
            joint_force = np.hstack([dfdq, dfdv])          # ∂f/∂[δq, δq̇]
            force[j, :3] = np.outer(lin.normal, joint_force)
    disc = _expm_batch(aug * h)
    phi, gam = disc[:, :2 * n, :2 * n], disc[:, :2 * n, 2 * n:]
    inv = np.linalg.inv(trans)
    # joint form: x[j+1] = Φ x[j] + Γ (J_jᵀ δT + G_j δq_j)
    a_joint = phi.copy()
    a_joint[:, :, :n] += gam @ held
    A = nxt @ a_joint @ inv
    B = nxt @ gam @ jt
    return {"A": A, "B": B, "force": force @ inv, "q": q, "qd": qd, "torque": torque}
