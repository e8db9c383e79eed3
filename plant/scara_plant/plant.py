"""The SCARA plant stepped over one sample with the torque held (zero-order hold).

Each sample is ``substeps`` sub-steps of the explicit Runge-Kutta method ``integrator``
(:mod:`scara_plant.integrators`). The contact force (6) has a kink where the tool meets the
plane; a sub-step that crosses ``X_s`` is split at the crossing (found by bisection on the
sub-step) so that no stage integrates across the kink. ``docs/plant-integrator.md`` gives
the error of each method against a reference solution and its cost.

The arithmetic runs in the kernels generated from one template
(:data:`~scara_plant.dynamics.ACCELERATION`, :mod:`scara_plant.kernels`): compiled C loaded
with ctypes where ``lic build`` built the library (:mod:`scara_plant.native`), else the same
kernels as Python; the two give identical results. The acceleration at a communication point
(the output ``Ẍ``) is the first stage of the next sample and is computed once.
"""
from __future__ import annotations

import struct

from .kernels import BUFFER_SIZE, LAYOUT, parameter_vector
from .native import Kernels, default_kernels
from .parameters import EnvironmentParameters, ScaraParameters

_Q, _QD, _F1, _QDD, _TAU, _N, _H, _TOL, _PAR = (
    LAYOUT[k] for k in ("q", "qd", "f1", "qdd", "tau", "n", "h", "tol", "par"))
_OUTPUTS = struct.Struct("7d").unpack_from   # q, q̇, f1 (LAYOUT: indices 0 .. 6)
_QDD_AT = struct.Struct("3d").unpack_from
assert (_Q, _QD, _F1) == (0, 3, 6)


class PlantStateError(ArithmeticError):
    """The state left the range of floating point numbers (inf or NaN) in a step."""


class ScaraPlant:
    """SCARA state ``(q, q̇)`` with outputs ``X, Ẋ, Ẍ, F`` at the communication points.

    Parameters
    ----------
    robot : ScaraParameters
    environment : EnvironmentParameters
    initial_position : sequence of 3 float
        ``X(0)`` [m, rad, rad]; the robot starts at rest.
    kernels : Kernels, optional
        Where the arithmetic runs (default :func:`~scara_plant.native.default_kernels`:
        the compiled library if built, else Python).

    Attributes
    ----------
    q, qd : list of 3 float
        ``X = q`` [m, rad, rad] and ``Ẋ = q̇`` [m/s, rad/s, rad/s] now.
    force : list of 3 float
        ``F = [f1, 0, 0]`` of (6) now [N].
    tau : list of 3 float
        The torque held [N, N m, N m].
    """

    def __init__(self, robot: ScaraParameters, environment: EnvironmentParameters,
                 initial_position=(0.0, 2.017, 1.885), kernels: Kernels | None = None):
        self.robot = robot
        self.environment = environment
        self.kernels = default_kernels() if kernels is None else kernels
        self.reset(initial_position)

    def reset(self, initial_position) -> None:
        """Back to rest at ``initial_position`` with no torque."""
        k = self.kernels
        self._buf, self._arg = buf, _ = k.buffer(BUFFER_SIZE)
        for i, v in enumerate(parameter_vector(self.robot, self.environment)):
            buf[_PAR + i] = v
        for i, v in enumerate(initial_position):
            buf[_Q + i] = float(v)
        buf[_N] = self.robot.substeps
        buf[_TOL] = self.robot.tolerance
        self._h = 0.0
        self._acc = k.acc
        self._step = k.steps[self.robot.integrator]
        self.tau = [0.0, 0.0, 0.0]
        self._acc(self._arg)  # f1, and q̈ with τ = 0
        self._fresh = True    # q̈ in the buffer belongs to (q, q̇, τ)
        self._publish()

    def _publish(self) -> None:
        z, t2, t3, zd, t2d, t3d, f1 = _OUTPUTS(self._buf)
        self.q = [z, t2, t3]
        self.qd = [zd, t2d, t3d]
        self.force = [f1, 0.0, 0.0]

    def set_torque(self, tau) -> None:
        """Apply ``τ`` from now on (zero-order hold until the next call) [N, N m, N m]."""
        tau = [float(tau[0]), float(tau[1]), float(tau[2])]
        if tau != self.tau:
            buf = self._buf
            buf[_TAU], buf[_TAU + 1], buf[_TAU + 2] = tau
            self.tau = tau
            self._fresh = False

    @property
    def acceleration(self):
        """``Ẍ`` now, with the torque now applied (direct feedthrough of ``τ``)."""
        if not self._fresh:
            self._acc(self._arg)
            self._fresh = True
        return list(_QDD_AT(self._buf, 8 * _QDD))

    @property
    def outputs(self):
        """``(X, Ẋ, Ẍ, F)`` at the current communication point."""
        return self.q, self.qd, self.acceleration, self.force

    def get_state(self) -> dict:
        """A JSON-ready snapshot: ``q, q̇`` [m, rad; m/s, rad/s], the held torque ``τ`` and
        the outputs at the current communication point."""
        return {"q": list(self.q), "qd": list(self.qd), "tau": list(self.tau),
                "force": list(self.force),
                "qdd": list(_QDD_AT(self._buf, 8 * _QDD)) if self._fresh else None}

    def set_state(self, state: dict) -> None:
        """Restore a snapshot of :meth:`get_state`."""
        buf = self._buf
        for i in range(3):
            buf[_Q + i] = float(state["q"][i])
            buf[_QD + i] = float(state["qd"][i])
        buf[_F1] = float(state["force"][0])
        self.tau = []
        self.set_torque(state["tau"])
        self._fresh = state["qdd"] is not None
        if self._fresh:
            for i in range(3):
                buf[_QDD + i] = float(state["qdd"][i])
        self._publish()

    def step(self, step_size: float, tau=None) -> None:
        """Advance by ``step_size`` with the torque held (``tau``, if given, applied first).

        Raises
        ------
        PlantStateError
            The state is no longer finite (a torque far out of any physical range); the
            plant must be reset.
        """
        if tau is not None:
            self.set_torque(tau)
        if not self._fresh:
            self._acc(self._arg)
        if step_size != self._h:
            self._buf[_H] = self._h = float(step_size)
        try:
            failed = self._step(self._arg)
        except (ValueError, OverflowError):  # the Python kernels' math on inf: cos(inf)
            failed = True
        self._fresh = False
        if failed:
            raise PlantStateError(
                f"the plant's state is not finite after a step of {step_size!r} s with the "
                f"torque {self.tau} held (q = {list(self._buf[_Q:_Q + 3])}, "
                f"q̇ = {list(self._buf[_QD:_QD + 3])}): the torque drove the model out of range")
        z, t2, t3, zd, t2d, t3d, f1 = _OUTPUTS(self._buf)
        self.q = [z, t2, t3]
        self.qd = [zd, t2d, t3d]
        self.force = [f1, 0.0, 0.0]
