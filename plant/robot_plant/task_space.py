"""The task space (2)-(3) of a URDF robot: tool position and orientation.

Coordinates (``n = nv`` of them; 6 for the UR5)::

    X = [p, φ, q_t],   p = position of the end-effector frame's origin in the world frame [m],
                       φ = log(R_0ᵀ R(q))  (rotation vector, [rad]),
                       q_t = angles of RobotParameters.task_joints (none for a 6-joint arm).

``R(q)`` is the end-effector frame's orientation in the world, ``R_0`` a fixed reference
orientation (by default the one at the start configuration), so ``φ`` measures the rotation
from the start pose, in the axes of ``R_0`` (the start pose's tool axes). The rotation vector
is smooth and one-to-one for ``|φ| < π``; with small rotations about the start pose it is
far from that limit (``RobotParameters.rotation_bound``).

The task Jacobian ``J_X`` with ``Ẋ = J_X q̇`` (3) is built from pinocchio's frame Jacobian in the
frame's own axes (``LOCAL``, rows ``[v; ω]``)::

    J_X = [ R J_v ;  Jlog3(R_0ᵀR) J_ω ;  E_t ]

(``R J_v``: the origin's velocity in world axes; ``Jlog3``: the derivative of ``log`` on
SO(3) for a perturbation in the local axes, ``d/dt log(R_0ᵀR) = Jlog3 ω_local``; ``E_t`` the
rows selecting the task joints). The accelerations (3) are
``p̈`` = the frame's classical acceleration in world axes and
``φ̈ = Jlog3 ω̇ + (d/dt Jlog3) ω`` (:func:`rotation_vector_acceleration`; pinocchio 4.1's
``Hlog3`` returns NaN at the identity, where the task starts).

Because the first three rows of ``J_X`` are the translational Jacobian of the tool point, a
pure force ``f`` at the tool point is the task-space force ``F = J_X⁻ᵀ J_vᵀRᵀ f = [f, 0, 0, 0]``:
the contact of a frictionless plane acts on the position coordinates only (as (34)).
"""
from __future__ import annotations

import math

import numpy as np

from .model import RobotModel, require_pinocchio
from .parameters import ParameterError, RobotParameters


def task_axes(robot_model: RobotModel, robot: RobotParameters) -> tuple[tuple, tuple]:
    """``(names, units)`` of the coordinates of ``X``: ``x, y, z`` [m], ``phi_x, phi_y, phi_z``
    [rad], then the task joints by name (their unit: ``"rad"`` or ``"m"``)."""
    from .model import describe_joints

    joints = describe_joints(robot_model)
    names = ["x", "y", "z", "phi_x", "phi_y", "phi_z"]
    units = ["m"] * 3 + ["rad"] * 3
    for index in robot_model.task_joint_indices:
        names.append(joints[index]["name"])
        units.append(joints[index]["unit"])
    return tuple(names), tuple(units)


class SingularityError(ValueError):
    """The task-space coordinates are singular (or about to be) at this configuration.

    Raised when the condition number of ``J_X`` exceeds ``RobotParameters.condition_bound``
    or the rotation from ``R_0`` exceeds ``RobotParameters.rotation_bound``; the task-space
    force ``T`` cannot be mapped to joint torques there, and the plant refuses the step.
    """


def _log_coefficients(theta: float):
    """``c(θ)`` of ``Jlog3 = I + ½[φ]× + c [φ]×²`` and ``c'(θ)/θ`` (series below 0.05 rad)."""
    if theta < 0.05:
        t2 = theta * theta
        return (1.0 / 12.0 + t2 * (1.0 / 720.0 + t2 * (1.0 / 30240.0 + t2 / 1209600.0)),
                1.0 / 360.0 + t2 * (1.0 / 7560.0 + t2 / 201600.0))
    half = 0.5 * theta
    cot = math.cos(half) / math.sin(half)
    s2 = math.sin(half) ** 2
    c = 1.0 / (theta * theta) - cot / (2.0 * theta)
    dc = -2.0 / theta ** 3 + cot / (2.0 * theta * theta) + 1.0 / (4.0 * theta * s2)
    return c, dc / theta


def _cross(a0, a1, a2, b0, b1, b2):
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


def rotation_vector_acceleration(phi, w, w_dot):
    """``φ̈`` of ``φ = log(R)`` from the local angular velocity ``ω`` and acceleration ``ω̇``.

    With ``Jlog3(φ) = I + ½[φ]× + c(θ)[φ]×²`` (``θ = |φ|``) and ``φ̇ = Jlog3 ω``:
    ``φ̈ = Jlog3 ω̇ + ½ φ̇×ω + (c'(θ)/θ)(φ·φ̇) φ×(φ×ω) + c (φ̇×(φ×ω) + φ×(φ̇×ω))``.
    Scalar arithmetic (cheaper than numpy for 3-vectors); exact at ``θ = 0``.

    Parameters
    ----------
    phi, w, w_dot : sequence of 3 float
        ``φ`` [rad], ``ω`` [rad/s], ``ω̇`` [rad/s²], ``ω`` and ``ω̇`` in the local axes.

    Returns
    -------
    (φ̇, φ̈) : tuple of two lists of 3 float
    """
    p0, p1, p2 = float(phi[0]), float(phi[1]), float(phi[2])
    w0, w1, w2 = float(w[0]), float(w[1]), float(w[2])
    a0, a1, a2 = float(w_dot[0]), float(w_dot[1]), float(w_dot[2])
    c, c1 = _log_coefficients(math.sqrt(p0 * p0 + p1 * p1 + p2 * p2))

    def jinv(v0, v1, v2):
        x0, x1, x2 = _cross(p0, p1, p2, v0, v1, v2)
        y0, y1, y2 = _cross(p0, p1, p2, x0, x1, x2)
        return v0 + 0.5 * x0 + c * y0, v1 + 0.5 * x1 + c * y1, v2 + 0.5 * x2 + c * y2

    d0, d1, d2 = jinv(w0, w1, w2)                               # φ̇
    j0, j1, j2 = jinv(a0, a1, a2)                               # Jlog3 ω̇
    h0, h1, h2 = _cross(d0, d1, d2, w0, w1, w2)                 # φ̇ × ω
    x0, x1, x2 = _cross(p0, p1, p2, w0, w1, w2)                 # φ × ω
    y0, y1, y2 = _cross(p0, p1, p2, x0, x1, x2)                 # φ × (φ × ω)
    u0, u1, u2 = _cross(d0, d1, d2, x0, x1, x2)                 # φ̇ × (φ × ω)
    v0, v1, v2 = _cross(p0, p1, p2, h0, h1, h2)                 # φ × (φ̇ × ω)
    k = c1 * (p0 * d0 + p1 * d1 + p2 * d2)
    return ([d0, d1, d2],
            [j0 + 0.5 * h0 + k * y0 + c * (u0 + v0), j1 + 0.5 * h1 + k * y1 + c * (u1 + v1),
             j2 + 0.5 * h2 + k * y2 + c * (u2 + v2)])


class ConditionMonitor:
    """Is ``cond(J_X) <= bound``? An exact SVD only when a cheap, rigorous bound cannot tell.

    By Weyl's inequality ``|σ_i(J) - σ_i(J_r)| <= ||J - J_r||_2 <= ||J - J_r||_F``, so with the
    singular values of the last exactly checked ``J_r``,
    ``cond(J) <= (σ_max(J_r) + δ) / (σ_min(J_r) - δ)``, ``δ = ||J - J_r||_F``. While that bound is
    within ``bound`` no SVD is needed (a slowly moving robot: one SVD in hundreds of samples).
    """

    def __init__(self, bound: float):
        self.bound = bound
        self._ref = None
        self._smax = self._smin = 0.0
        self.exact_checks = 0

    def condition(self, jac) -> float:
        """The exact condition number (``inf`` if singular or not finite); resets the reference."""
        self.exact_checks += 1
        if not np.all(np.isfinite(jac)):
            self._ref = None
            return math.inf
        s = np.linalg.svd(jac, compute_uv=False)
        if not s[-1] > 0.0:
            self._ref = None
            return math.inf
        self._ref, self._smax, self._smin = jac.copy(), float(s[0]), float(s[-1])
        return float(s[0] / s[-1])

    def within(self, jac):
        """``(ok, cond)``: ``ok`` is True if ``cond(J) <= bound`` (``cond`` exact, or None if
        the bound sufficed)."""
        ref = self._ref
        if ref is not None:
            d = (jac - ref).ravel()
            delta = math.sqrt(float(d @ d))
            lo = self._smin - delta
            if lo > 0.0 and (self._smax + delta) <= self.bound * lo:
                return True, None
        cond = self.condition(jac)
        return cond <= self.bound, cond


class TaskSpace:
    """``X = h(q)``, ``J_X(q)``, ``Ẋ`` and ``Ẍ`` of a loaded robot, and the inverse kinematics.

    Parameters
    ----------
    robot_model : RobotModel
        From :func:`robot_plant.model.load_model`.
    robot : RobotParameters
        For ``orientation_reference``, ``condition_bound`` and ``rotation_bound``.
    """

    def __init__(self, robot_model: RobotModel, robot: RobotParameters):
        self.pin = pin = require_pinocchio()
        self.robot_model = robot_model
        self.model = robot_model.model
        self.data = self.model.createData()
        self.frame = robot_model.frame
        self.n = self.model.nv
        self.task_joints = list(robot_model.task_joint_indices)
        self.condition_bound = robot.condition_bound
        self.rotation_bound = robot.rotation_bound
        self.monitor = ConditionMonitor(robot.condition_bound)
        self._jlog3, self._log3 = pin.Jlog3, pin.log3
        self._fk, self._place, self._fjac = (pin.forwardKinematics, pin.updateFramePlacement,
                                             pin.computeFrameJacobian)
        if robot.orientation_reference is None:
            pin.framesForwardKinematics(self.model, self.data, robot_model.q0)
            r0 = self.data.oMf[self.frame].rotation.copy()
        else:
            r0 = pin.exp3(np.array(robot.orientation_reference))
        self.R0 = r0
        self._r0t = np.ascontiguousarray(r0.T)
        self._local = pin.ReferenceFrame.LOCAL
        self._world = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

    # -- coordinates ---------------------------------------------------------------------
    def position(self, q) -> np.ndarray:
        """``X = h(q)`` (2), shape (n,) [m, rad]."""
        q = np.asarray(q, dtype=float)
        self._fk(self.model, self.data, q)
        placement = self._place(self.model, self.data, self.frame)
        return np.concatenate([placement.translation, self._log3(self._r0t @ placement.rotation),
                               q[self.task_joints]])

    def kinematics(self, q, qd=None, check: bool = True):
        """``X``, ``J_X`` and ``Ẋ = J_X q̇`` at ``(q, q̇)``.

        Parameters
        ----------
        q, qd : array_like, shape (n,)
            Joint angles [rad] and rates [rad/s] (``qd`` None: ``Ẋ`` is None).
        check : bool
            Raise :class:`SingularityError` where the coordinates are (near) singular.

        Returns
        -------
        (X, J_X, Ẋ) : ndarray (n,), ndarray (n, n), ndarray (n,) or None
        """
        model, data, frame = self.model, self.data, self.frame
        q = np.asarray(q, dtype=float)
        # computeFrameJacobian does not update data.oMi: the placement comes from forwardKinematics
        self._fk(model, data, q)
        placement = self._place(model, data, frame)
        jl = self._fjac(model, data, q, frame, self._local)
        rot = placement.rotation
        rel = self._r0t @ rot
        x = np.empty(self.n)
        x[:3] = placement.translation
        x[3:6] = self._log3(rel)
        jac = np.empty((self.n, self.n))
        jac[:3] = rot @ jl[:3]
        jac[3:6] = self._jlog3(rel) @ jl[3:]
        if self.task_joints:
            x[6:] = q[self.task_joints]
            jac[6:] = 0.0
            jac[np.arange(6, self.n), self.task_joints] = 1.0
        if check:
            self.check(x, jac)
        xd = None if qd is None else jac @ np.asarray(qd, dtype=float)
        return x, jac, xd

    def jacobian(self, q, check: bool = True) -> np.ndarray:
        """``J_X(q)`` of (3), shape (n, n)."""
        return self.kinematics(q, None, check)[1]

    def condition(self, jac) -> float:
        """Condition number of ``J_X`` (2-norm; ``inf`` for a singular or non-finite one)."""
        if not np.all(np.isfinite(jac)):
            return math.inf
        s = np.linalg.svd(jac, compute_uv=False)
        return math.inf if s[-1] <= 0.0 else float(s[0] / s[-1])

    def check(self, x, jac) -> None:
        """Raise :class:`SingularityError` if ``J_X`` is ill-conditioned or ``|φ|`` too large."""
        angle = math.sqrt(float(x[3] * x[3] + x[4] * x[4] + x[5] * x[5]))
        if not angle <= self.rotation_bound:
            raise SingularityError(
                f"the tool is rotated by {angle:.4g} rad from the reference orientation R_0, "
                f"beyond robot.rotation_bound = {self.rotation_bound:.4g} rad: the rotation-vector "
                f"coordinates of X are not used there")
        ok, cond = self.monitor.within(jac)
        if not ok:
            raise SingularityError(
                f"the task Jacobian J_X is near-singular: condition number {cond:.4g} > "
                f"robot.condition_bound = {self.condition_bound:.4g} at X = "
                f"{[round(float(v), 6) for v in x]}; T cannot be mapped to joint torques")

    def acceleration(self, q, qd, qdd, x=None) -> np.ndarray:
        """``Ẍ = J_X q̈ + J̇_X q̇`` (3) at ``(q, q̇, q̈)``, shape (n,) [m/s², rad/s²].

        ``x``: ``X`` at ``q`` if known (saves the logarithm).
        """
        pin = self.pin
        q = np.asarray(q, dtype=float)
        qd = np.asarray(qd, dtype=float)
        qdd = np.asarray(qdd, dtype=float)
        model, data, f = self.model, self.data, self.frame
        pin.forwardKinematics(model, data, q, qd, qdd)
        out = np.empty(self.n)
        out[:3] = pin.getFrameClassicalAcceleration(model, data, f, self._world).linear
        w = pin.getFrameVelocity(model, data, f, self._local).angular
        w_dot = pin.getFrameAcceleration(model, data, f, self._local).angular
        if x is None:
            pin.updateFramePlacement(model, data, f)
            phi = self._log3(self._r0t @ data.oMf[f].rotation)
        else:
            phi = x[3:6]
        out[3:6] = rotation_vector_acceleration(phi, w, w_dot)[1]
        if self.task_joints:
            out[6:] = qdd[self.task_joints]
        return out

    # -- inverse kinematics ---------------------------------------------------------------
    def inverse(self, x, seed=None, tol: float = 1e-12, max_iter: int = 100,
                name: str = "initial_position") -> np.ndarray:
        """Joint angles ``q`` with ``h(q) = X``: Newton's method from ``seed``.

        Parameters
        ----------
        x : array_like, shape (n,)
            Task-space position [m, rad].
        seed : array_like, shape (n,), optional
            Start of the iteration (default: the initial configuration); the solution is the
            branch (elbow, wrist) of the seed.
        tol : float
            Convergence on ``max |X - h(q)|`` [m, rad].
        name : str
            The parameter named in the error.

        Raises
        ------
        ParameterError
            No solution near the seed (or only through a singular configuration).
        """
        target = np.asarray(x, dtype=float)
        if target.shape != (self.n,) or not np.all(np.isfinite(target)):
            raise ParameterError(name, np.asarray(x).tolist(), f"{self.n} finite numbers")
        q = np.array(self.robot_model.q0 if seed is None else seed, dtype=float)
        for _ in range(max_iter):
            xq, jac, _ = self.kinematics(q, None, check=False)
            err = target - xq
            if float(np.max(np.abs(err))) <= tol:
                try:
                    self.check(xq, jac)
                except SingularityError as exc:
                    raise ParameterError(name, target.tolist(), f"a pose the task space can "
                                                                f"represent ({exc})") from None
                return q
            if not self.condition(jac) <= self.condition_bound:
                break
            step = np.linalg.solve(jac, err)
            scale = min(1.0, 0.5 / max(1e-300, float(np.max(np.abs(step)))))  # <= 0.5 rad a step
            q = q + scale * step
        raise ParameterError(name, target.tolist(),
                             "a pose the robot reaches from its initial configuration without "
                             "passing a singularity (inverse kinematics did not converge)")
