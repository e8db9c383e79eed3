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
(the output ``Ẍ``) is the first stage of the next sample and is computed once: by
:attr:`ScaraPlant.acceleration` when it is asked for before the step, else by the step
itself (:attr:`ScaraPlant.acceleration_at_start` afterwards) -- one kernel call a sample.

The state, torque and outputs live in the kernels' buffer (:data:`scara_plant.kernels.LAYOUT`),
which the plant FMU shares with its FMI layer (``buffer``); ``q``, ``qd``, ``force``, ``tau``
read it.
"""
from __future__ import annotations

import array

from .kernels import BUFFER_SIZE, LAYOUT, parameter_vector
from .native import Kernels, default_kernels
from .parameters import EnvironmentParameters, ScaraParameters

_Q, _QD, _F1, _QDD, _TAU, _N, _H, _TOL, _STALE, _PAR = (
    LAYOUT[k] for k in ("q", "qd", "f1", "qdd", "tau", "n", "h", "tol", "stale", "par"))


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
    buffer : array.array, optional
        The kernels' buffer to use (``array.array("d")`` of
        :data:`~scara_plant.kernels.BUFFER_SIZE` entries; the plant FMU shares it with its
        FMI layer); default: one of its own. :meth:`reset` fills it.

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
                 initial_position=(0.0, 2.017, 1.885), kernels: Kernels | None = None,
                 buffer=None):
        self.robot = robot
        self.environment = environment
        self.kernels = default_kernels() if kernels is None else kernels
        if buffer is not None and (getattr(buffer, "typecode", None) != "d"
                                   or len(buffer) != BUFFER_SIZE):
            raise ValueError(f"buffer must be an array.array('d') of {BUFFER_SIZE} entries")
        self._given = buffer
        self.reset(initial_position)

    def reset(self, initial_position) -> None:
        """Back to rest at ``initial_position`` with no torque."""
        k = self.kernels
        if self._given is None:
            self._buf, self._arg = buf, _ = k.buffer(BUFFER_SIZE)
        else:
            buf = self._buf = self._given
            buf[:] = array.array("d", bytes(8 * BUFFER_SIZE))   # zeros
            self._arg = k.argument(buf)
        for i, v in enumerate(parameter_vector(self.robot, self.environment)):
            buf[_PAR + i] = v
        for i, v in enumerate(initial_position):
            buf[_Q + i] = float(v)
        buf[_N] = self.robot.substeps
        buf[_TOL] = self.robot.tolerance
        self._h = 0.0
        self._acc = k.acc
        self._step = k.steps[self.robot.integrator]
        self._acc(self._arg)  # f1, and q̈ with τ = 0

    @property
    def buffer(self):
        """The kernels' buffer (state, torque, outputs at :data:`~scara_plant.kernels.LAYOUT`)."""
        return self._buf

    @property
    def q(self) -> list:
        return self._buf[_Q:_Q + 3].tolist()

    @property
    def qd(self) -> list:
        return self._buf[_QD:_QD + 3].tolist()

    @property
    def force(self) -> list:
        return [self._buf[_F1], 0.0, 0.0]

    @property
    def tau(self) -> list:
        return self._buf[_TAU:_TAU + 3].tolist()

    def set_torque(self, tau) -> None:
        """Apply ``τ`` from now on (zero-order hold until the next call) [N, N m, N m]."""
        t1, t2, t3 = float(tau[0]), float(tau[1]), float(tau[2])
        buf = self._buf
        if not (buf[_TAU] == t1 and buf[_TAU + 1] == t2 and buf[_TAU + 2] == t3):
            buf[_TAU], buf[_TAU + 1], buf[_TAU + 2] = t1, t2, t3
            buf[_STALE] = 1.0

    @property
    def acceleration(self):
        """``Ẍ`` now, with the torque now applied (direct feedthrough of ``τ``)."""
        if self._buf[_STALE] != 0.0:
            self._acc(self._arg)
        return self._buf[_QDD:_QDD + 3].tolist()

    @property
    def acceleration_at_start(self):
        """``Ẍ`` at the start of the last :meth:`step`, with the torque it held: the step's
        first stage (what :attr:`acceleration` gave just before the step)."""
        return self._buf[_QDD:_QDD + 3].tolist()

    @property
    def outputs(self):
        """``(X, Ẋ, Ẍ, F)`` at the current communication point."""
        return self.q, self.qd, self.acceleration, self.force

    def get_state(self) -> dict:
        """A JSON-ready snapshot: ``q, q̇`` [m, rad; m/s, rad/s], the held torque ``τ`` and
        the outputs at the current communication point."""
        buf = self._buf
        return {"q": self.q, "qd": self.qd, "tau": self.tau, "force": self.force,
                "qdd": buf[_QDD:_QDD + 3].tolist() if buf[_STALE] == 0.0 else None}

    def set_state(self, state: dict) -> None:
        """Restore a snapshot of :meth:`get_state`."""
        buf = self._buf
        for i in range(3):
            buf[_Q + i] = float(state["q"][i])
            buf[_QD + i] = float(state["qd"][i])
            buf[_TAU + i] = float(state["tau"][i])
        buf[_F1] = float(state["force"][0])
        if state["qdd"] is None:
            buf[_STALE] = 1.0
        else:
            for i in range(3):
                buf[_QDD + i] = float(state["qdd"][i])
            buf[_STALE] = 0.0

    def step(self, step_size: float, tau=None) -> None:
        """Advance by ``step_size`` with the torque held (``tau``, if given, applied first).

        Raises
        ------
        PlantStateError
            The step would leave the range of floating point numbers (a torque far out of
            any physical range); the plant stays at the state before the step.
        """
        if tau is not None:
            self.set_torque(tau)
        if step_size != self._h:
            self._buf[_H] = self._h = float(step_size)
        try:
            failed = self._step(self._arg)
        except (ValueError, OverflowError):  # the Python kernels' math on inf: cos(inf)
            failed = True
        if failed:
            raise PlantStateError(
                f"the plant's state is not finite after a step of {step_size!r} s with the "
                f"torque {self.tau} held from q = {self.q}, q̇ = {self.qd}: the torque drove "
                f"the model out of range (the plant stays at that state)")
