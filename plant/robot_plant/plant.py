"""The URDF robot plant stepped over one sample with the torque held (zero-order hold).

The controller's output is the task-space force ``T`` of (4)/(13). At the communication
point ``t_j`` the plant maps it to joint torques with the Jacobian there,
``τ_j = J_X(q_j)ᵀ T_j`` (as a digital robot controller does), and holds ``τ_j`` over
``[t_j, t_{j+1})``. Power is preserved at ``t_j``: ``q̇ᵀτ = Ẋᵀ T``.

Outputs at a communication point (the SCARA plant's conventions):

* ``X = h(q)``, ``Ẋ = J_X q̇`` (:mod:`robot_plant.task_space`);
* ``Ẍ = J_X q̈ + J̇_X q̇`` with the torque now applied (direct feedthrough of ``T``): the
  first RK4 stage of the next sample, computed once;
* ``F``: the plane's push in task space, ``F = [f n, 0, 0, 0]`` (the ``F`` of (7)/(9)).

A communication point where ``J_X`` is near-singular is never reached: :meth:`RobotPlant.step`
raises :class:`~robot_plant.task_space.SingularityError` and leaves the plant at the last
good communication point (nothing is half-updated, no NaN is ever output).
"""
from __future__ import annotations

import math

import numpy as np

from .dynamics import Dynamics
from .model import RobotModel, load_model
from .parameters import ParameterError, PlaneParameters, RobotParameters
from .task_space import SingularityError, TaskSpace

_MODELS: dict = {}


def cached_model(robot: RobotParameters) -> RobotModel:
    """:func:`~robot_plant.model.load_model`, once per parameter set in a process.

    An FMU rebuilds its plant at every ``fmi2Reset``; the URDF is parsed once.
    """
    model = _MODELS.get(robot)
    if model is None:
        model = load_model(robot)
        if len(_MODELS) >= 8:
            _MODELS.clear()
        _MODELS[robot] = model
    return model


class PlantInputError(ValueError):
    """The task-space force ``T`` is not ``n`` finite numbers."""


class RobotPlant:
    """Joint state ``(q, q̇)`` with task-space outputs ``X, Ẋ, Ẍ, F`` at the communication points.

    Parameters
    ----------
    robot : RobotParameters
    plane : PlaneParameters
    initial_position : sequence of float, optional
        ``X(0)`` [m, rad]: the robot starts there at rest (inverse kinematics from
        ``robot.initial_configuration``); default: at ``robot.initial_configuration``.
    """

    def __init__(self, robot: RobotParameters, plane: PlaneParameters, initial_position=None):
        self.robot, self.plane = robot, plane
        self.robot_model = cached_model(robot)
        self.task = TaskSpace(self.robot_model, robot)
        self.dynamics = Dynamics(self.robot_model, robot, plane)
        self.n = self.task.n
        self._normal = np.array(plane.normal)
        self.crossings = 0
        self._checked_step = None
        self.reset(initial_position)

    # -- state ----------------------------------------------------------------------------
    def reset(self, initial_position=None) -> None:
        """Back to rest at ``initial_position`` (or the initial configuration), ``T = 0``."""
        q0 = self.robot_model.q0
        if initial_position is None:
            q = q0.copy()
        else:
            q = self.task.inverse(initial_position, q0)
        self.q = q
        self.qd = np.zeros(self.n)
        self.T = [0.0] * self.n
        self._publish(*self._outputs_at(self.q, self.qd))
        self.tau = np.zeros(self.n)

    def _outputs_at(self, q, qd):
        """``(X, J_X, Ẋ, f, δ)`` at ``(q, q̇)``; raises :class:`SingularityError`."""
        x, jac, xd = self.task.kinematics(q, qd)
        f, d = self.dynamics.contact_at(x, jac[:3], qd)
        return x, jac, xd, f, d

    def _publish(self, x, jac, xd, f, d) -> None:
        self._jac = jac
        self._x = x
        self._depth = d
        self.X = x.tolist()
        self.Xdot = xd.tolist()
        force = [0.0] * self.n
        if f:
            force[0], force[1], force[2] = (f * self._normal).tolist()
        self.force = force
        self._qdd = None

    @property
    def F(self):
        """Task-space contact force ``F`` [N, N m] (alias of :attr:`force`)."""
        return self.force

    def set_torque(self, T) -> None:
        """Apply the task-space force ``T`` from now on: ``τ = J_X(q_j)ᵀ T`` held until the next step.

        Raises
        ------
        PlantInputError
            ``T`` is not ``n`` finite numbers.
        """
        T = [float(v) for v in T]
        if len(T) != self.n or not math.isfinite(sum(T)):
            raise PlantInputError(f"T must be {self.n} finite numbers [N, N m], got {T}")
        if T != self.T:
            self._qdd = None
        self.T = T
        self.tau = self._jac.T @ np.array(T)

    @property
    def joint_torque(self) -> np.ndarray:
        """``τ = J_Xᵀ T`` now applied [N m]."""
        return self.tau.copy()

    def _joint_acceleration(self):
        if self._qdd is None:
            self._qdd = self.dynamics.acc(self.q, self.qd, self.tau)[0]
        return self._qdd

    @property
    def acceleration(self):
        """``Ẍ`` now, with the torque now applied (direct feedthrough of ``T``)."""
        return self.task.acceleration(self.q, self.qd, self._joint_acceleration(), self._x).tolist()

    @property
    def outputs(self):
        """``(X, Ẋ, Ẍ, F)`` at the current communication point."""
        return self.X, self.Xdot, self.acceleration, self.force

    # -- stepping -------------------------------------------------------------------------
    def step(self, step_size: float, T=None) -> None:
        """Advance by ``step_size`` with ``τ`` held (``T``, if given, applied first).

        Raises
        ------
        SingularityError
            ``J_X`` at the end of the step is near-singular; the plant stays where it was.
        """
        if T is not None:
            self.set_torque(T)
        if not (isinstance(step_size, (int, float)) and step_size > 0.0 and math.isfinite(step_size)):
            raise ParameterError("step_size", step_size, "a finite number of seconds > 0")
        n = self.robot.substeps
        if step_size != self._checked_step:
            self._check_substeps(step_size)
        a1 = self._joint_acceleration()
        q, qd, crossings = self.dynamics.integrate(self.q, self.qd, a1, self.tau,
                                                   step_size / n, n, self._depth)
        outputs = self._outputs_at(q, qd)          # raises before anything is changed
        if not math.isfinite(float(outputs[2] @ outputs[2])):   # Ẋ (a NaN q already failed J_X)
            raise SingularityError(f"the joint state is not finite after the step (q = {q.tolist()}, "
                                   f"q̇ = {qd.tolist()}): the torque {self.tau.tolist()} is too large")
        self.q, self.qd = q, qd
        self.crossings += crossings
        self._publish(*outputs)
        self.tau = self._jac.T @ np.array(self.T)  # T held, mapped with J_X(q_{j+1})

    RK4_LIMIT = 2.5
    """Largest ``λ h_sub`` accepted for the fastest mode (RK4 is stable to about 2.8)."""

    def fastest_mode(self) -> float:
        """Estimate of the plant's fastest rate at the current configuration [1/s].

        The larger of the friction's fastest decay rate (the largest generalised eigenvalue
        of ``(diag(b + F_c / v_c), M̄)``, the smooth Coulomb model's slope at rest) and the
        contact's frequency ``sqrt(K_s · n J_v M̄⁻¹ J_vᵀ n)``.
        """
        pin = self.task.pin
        model = self.robot_model.model
        data = model.createData()
        mass = pin.crba(model, data, self.q)
        mass = np.triu(mass) + np.triu(mass, 1).T
        rm = self.robot_model
        damping = rm.viscous + rm.coulomb / self.robot.coulomb_velocity
        chol = np.linalg.cholesky(mass)
        inv = np.linalg.inv(chol)
        rate = float(np.max(np.linalg.eigvalsh(inv @ np.diag(damping) @ inv.T)))
        if self.plane.stiffness > 0.0:
            jn = self._normal @ self._jac[:3]
            rate = max(rate, math.sqrt(self.plane.stiffness * float(jn @ np.linalg.solve(mass, jn))))
        return rate

    def _check_substeps(self, step_size: float) -> None:
        """Refuse a sub-step too long for RK4 on the fastest mode (a NaN would follow)."""
        rate = self.fastest_mode()
        n = self.robot.substeps
        if rate * step_size / n > self.RK4_LIMIT:
            need = math.ceil(rate * step_size / self.RK4_LIMIT)
            raise ParameterError("robot.substeps", n,
                                 f"at least {need} for a step of {step_size:g} s: the plant's "
                                 f"fastest mode is {rate:.4g} 1/s (friction b + F_c/v_c on the "
                                 f"joint inertia, or the plane's stiffness), RK4 needs "
                                 f"rate x sub-step <= {self.RK4_LIMIT}")
        self._checked_step = step_size

    # -- snapshots ------------------------------------------------------------------------
    def get_state(self) -> dict:
        """A JSON-ready snapshot: ``q, q̇`` [rad, rad/s], the applied ``T`` and joint torque ``τ``."""
        return {"q": self.q.tolist(), "qd": self.qd.tolist(), "T": list(self.T),
                "tau": self.tau.tolist()}

    def set_state(self, state: dict) -> None:
        """Restore a snapshot of :meth:`get_state` (the outputs are recomputed from it)."""
        q = np.array(state["q"], dtype=float).reshape(self.n)
        qd = np.array(state["qd"], dtype=float).reshape(self.n)
        outputs = self._outputs_at(q, qd)
        self.q, self.qd = q, qd
        self._publish(*outputs)
        self.T = [float(v) for v in state["T"]]
        self.tau = np.array(state["tau"], dtype=float).reshape(self.n)
