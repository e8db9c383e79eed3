"""The SCARA plant stepped over one sample with the torque held (zero-order hold).

Integration is fixed-step RK4 with ``substeps`` sub-steps per sample. The contact force (6)
has a kink where the tool meets the plane; a sub-step that crosses ``X_s`` is split at the
crossing (found by bisection on the sub-step) so that RK4 never integrates across the kink.
With the default 8 sub-steps, halving the sub-step changes the trajectories by less than
1e-6 relative (``tests/test_plant.py``).

The arithmetic is scalar Python on six state variables (``z1, θ2, θ3`` and their rates) with
the parameters folded into :func:`~scara_plant.dynamics.acceleration_function`; it does the
same floating-point operations as :func:`~scara_plant.dynamics.accelerations` with RK4 on
3-vectors, so the results are identical. The acceleration at a communication point (the
output ``Ẍ``) is the first RK4 stage of the next sample and is computed once.
"""
from __future__ import annotations

from .dynamics import contact_force, integration_functions
from .parameters import EnvironmentParameters, ScaraParameters


class ScaraPlant:
    """SCARA state ``(q, q̇)`` with outputs ``X, Ẋ, Ẍ, F`` at the communication points.

    Parameters
    ----------
    robot : ScaraParameters
    environment : EnvironmentParameters
    initial_position : sequence of 3 float
        ``X(0)`` [m, rad, rad]; the robot starts at rest.
    """

    def __init__(self, robot: ScaraParameters, environment: EnvironmentParameters,
                 initial_position=(0.0, 2.017, 1.885)):
        self.robot = robot
        self.environment = environment
        self.reset(initial_position)

    def reset(self, initial_position) -> None:
        self._acc, _, self._integrate = integration_functions(self.robot, self.environment)
        self.q = [float(v) for v in initial_position]
        self.qd = [0.0, 0.0, 0.0]
        self.tau = [0.0, 0.0, 0.0]
        self._update_outputs()

    def _update_outputs(self) -> None:
        self.force = [contact_force(self.environment, self.q[0], self.qd[0]), 0.0, 0.0]
        self._qdd = None  # computed when asked for (or by the next step)

    def set_torque(self, tau) -> None:
        """Apply ``τ`` from now on (zero-order hold until the next call) [N, N m, N m]."""
        tau = [float(v) for v in tau]
        if tau != self.tau:
            self._qdd = None
        self.tau = tau

    @property
    def acceleration(self):
        """``Ẍ`` now, with the torque now applied (direct feedthrough of ``τ``)."""
        if self._qdd is None:
            q, qd, tau = self.q, self.qd, self.tau
            zdd, th2dd, th3dd, _ = self._acc(q[0], qd[0], q[2], qd[1], qd[2], tau[0], tau[1], tau[2])
            self._qdd = [zdd, th2dd, th3dd]
        return self._qdd

    @property
    def outputs(self):
        """``(X, Ẋ, Ẍ, F)`` at the current communication point."""
        return self.q, self.qd, self.acceleration, self.force

    def get_state(self) -> dict:
        """A JSON-ready snapshot: ``q, q̇`` [m, rad; m/s, rad/s], the held torque ``τ`` and
        the outputs at the current communication point."""
        return {"q": list(self.q), "qd": list(self.qd), "tau": list(self.tau),
                "force": list(self.force),
                "qdd": None if self._qdd is None else [float(v) for v in self._qdd]}

    def set_state(self, state: dict) -> None:
        """Restore a snapshot of :meth:`get_state`."""
        self.q = [float(v) for v in state["q"]]
        self.qd = [float(v) for v in state["qd"]]
        self.tau = [float(v) for v in state["tau"]]
        self.force = [float(v) for v in state["force"]]
        self._qdd = None if state["qdd"] is None else [float(v) for v in state["qdd"]]

    def step(self, step_size: float, tau=None) -> None:
        """Advance by ``step_size`` with the torque held (``tau``, if given, applied first)."""
        if tau is not None:
            self.set_torque(tau)
        n = self.robot.substeps
        u1, u2, u3 = self.tau
        z, t2, t3 = self.q
        zd, t2d, t3d = self.qd
        a1z, a12, a13 = self.acceleration
        z, t2, t3, zd, t2d, t3d = self._integrate(z, t2, t3, zd, t2d, t3d, u1, u2, u3,
                                                  a1z, a12, a13, step_size / n, n)
        self.q = [z, t2, t3]
        self.qd = [zd, t2d, t3d]
        self._update_outputs()

