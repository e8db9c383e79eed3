"""The SCARA plant stepped over one sample with the torque held (zero-order hold).

Integration is fixed-step RK4 with ``substeps`` sub-steps per sample. The contact force (6)
has a kink where the tool meets the plane; a sub-step that crosses ``X_s`` is split at the
crossing (found by bisection on the sub-step) so that RK4 never integrates across the kink.
With the default 8 sub-steps, halving the sub-step changes the trajectories by less than
1e-6 relative (``tests/test_plant.py``).
"""
from __future__ import annotations

from .dynamics import accelerations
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
        self.q = [float(v) for v in initial_position]
        self.qd = [0.0, 0.0, 0.0]
        self.tau = [0.0, 0.0, 0.0]
        self._update_outputs()

    def _update_outputs(self) -> None:
        self._qdd, f1 = accelerations(self.robot, self.environment, self.q, self.qd, self.tau)
        self.force = [f1, 0.0, 0.0]

    def set_torque(self, tau) -> None:
        """Apply ``τ`` from now on (zero-order hold until the next call) [N, N m, N m]."""
        self.tau = [float(v) for v in tau]
        self._qdd = None

    @property
    def acceleration(self):
        """``Ẍ`` now, with the torque now applied (direct feedthrough of ``τ``)."""
        if self._qdd is None:
            self._qdd, _ = accelerations(self.robot, self.environment, self.q, self.qd, self.tau)
        return self._qdd

    @property
    def outputs(self):
        """``(X, Ẋ, Ẍ, F)`` at the current communication point."""
        return self.q, self.qd, self.acceleration, self.force

    def step(self, step_size: float, tau=None) -> None:
        """Advance by ``step_size`` with the torque held (``tau``, if given, applied first)."""
        if tau is not None:
            self.set_torque(tau)
        n = self.robot.substeps
        dt = step_size / n
        q, qd = self.q, self.qd
        for _ in range(n):
            q, qd = self._substep(q, qd, dt)
        self.q, self.qd = q, qd
        self._update_outputs()

    def _substep(self, q, qd, dt):
        q1, qd1 = _rk4(self.robot, self.environment, q, qd, self.tau, dt)
        xs = self.environment.contact_height
        if self.environment.contact_stiffness == 0.0 or (q[0] - xs) * (q1[0] - xs) >= 0.0:
            return q1, qd1
        # the sub-step crosses the surface: find the crossing and integrate up to it, then on
        lo, hi = 0.0, dt
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            qm, _ = _rk4(self.robot, self.environment, q, qd, self.tau, mid)
            if (q[0] - xs) * (qm[0] - xs) > 0.0:
                lo = mid
            else:
                hi = mid
        qc, qdc = _rk4(self.robot, self.environment, q, qd, self.tau, hi)
        qc[0] = xs
        return _rk4(self.robot, self.environment, qc, qdc, self.tau, dt - hi)


def _rk4(p, env, q, qd, tau, dt):
    a1, _ = accelerations(p, env, q, qd, tau)
    h2 = 0.5 * dt
    q2 = [q[i] + h2 * qd[i] for i in range(3)]
    v2 = [qd[i] + h2 * a1[i] for i in range(3)]
    a2, _ = accelerations(p, env, q2, v2, tau)
    q3 = [q[i] + h2 * v2[i] for i in range(3)]
    v3 = [qd[i] + h2 * a2[i] for i in range(3)]
    a3, _ = accelerations(p, env, q3, v3, tau)
    q4 = [q[i] + dt * v3[i] for i in range(3)]
    v4 = [qd[i] + dt * a3[i] for i in range(3)]
    a4, _ = accelerations(p, env, q4, v4, tau)
    d6 = dt / 6.0
    qn = [q[i] + d6 * (qd[i] + 2.0 * v2[i] + 2.0 * v3[i] + v4[i]) for i in range(3)]
    vn = [qd[i] + d6 * (a1[i] + 2.0 * a2[i] + 2.0 * a3[i] + a4[i]) for i in range(3)]
    return qn, vn
