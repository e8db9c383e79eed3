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

from .dynamics import acceleration_function, contact_force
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
        self._acc = acceleration_function(self.robot, self.environment)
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

    def step(self, step_size: float, tau=None) -> None:
        """Advance by ``step_size`` with the torque held (``tau``, if given, applied first)."""
        if tau is not None:
            self.set_torque(tau)
        n = self.robot.substeps
        dt = step_size / n
        acc = self._acc
        env = self.environment
        contact, xs = env.contact_stiffness != 0.0, env.contact_height
        u1, u2, u3 = self.tau
        z, t2, t3 = self.q
        zd, t2d, t3d = self.qd
        a1z, a12, a13 = self.acceleration
        for i in range(n):
            if i:
                a1z, a12, a13, _ = acc(z, zd, t3, t2d, t3d, u1, u2, u3)
            z1, t21, t31, zd1, t2d1, t3d1 = _rk4(acc, z, t2, t3, zd, t2d, t3d, u1, u2, u3,
                                                  a1z, a12, a13, dt)
            if contact and not (z - xs) * (z1 - xs) >= 0.0:
                # the sub-step crosses the surface: integrate up to the crossing, then on
                z1, t21, t31, zd1, t2d1, t3d1 = _split(acc, xs, z, t2, t3, zd, t2d, t3d,
                                                        u1, u2, u3, a1z, a12, a13, dt)
            z, t2, t3, zd, t2d, t3d = z1, t21, t31, zd1, t2d1, t3d1
        self.q = [z, t2, t3]
        self.qd = [zd, t2d, t3d]
        self._update_outputs()


def _rk4(acc, z, t2, t3, zd, t2d, t3d, u1, u2, u3, a1z, a12, a13, dt):
    """One classical RK4 step of ``dt`` from ``(q, q̇)`` whose first stage ``q̈`` is given."""
    h2 = 0.5 * dt
    v2z = zd + h2 * a1z
    v22 = t2d + h2 * a12
    v23 = t3d + h2 * a13
    a2z, a22, a23, _ = acc(z + h2 * zd, v2z, t3 + h2 * t3d, v22, v23, u1, u2, u3)
    v3z = zd + h2 * a2z
    v32 = t2d + h2 * a22
    v33 = t3d + h2 * a23
    a3z, a32, a33, _ = acc(z + h2 * v2z, v3z, t3 + h2 * v23, v32, v33, u1, u2, u3)
    v4z = zd + dt * a3z
    v42 = t2d + dt * a32
    v43 = t3d + dt * a33
    a4z, a42, a43, _ = acc(z + dt * v3z, v4z, t3 + dt * v33, v42, v43, u1, u2, u3)
    d6 = dt / 6.0
    return (z + d6 * (zd + 2.0 * v2z + 2.0 * v3z + v4z),
            t2 + d6 * (t2d + 2.0 * v22 + 2.0 * v32 + v42),
            t3 + d6 * (t3d + 2.0 * v23 + 2.0 * v33 + v43),
            zd + d6 * (a1z + 2.0 * a2z + 2.0 * a3z + a4z),
            t2d + d6 * (a12 + 2.0 * a22 + 2.0 * a32 + a42),
            t3d + d6 * (a13 + 2.0 * a23 + 2.0 * a33 + a43))


def _split(acc, xs, z, t2, t3, zd, t2d, t3d, u1, u2, u3, a1z, a12, a13, dt):
    """A sub-step that crosses ``X_s``: the crossing time by bisection (40 halvings), RK4 up
    to it with ``z1 = X_s`` there, then RK4 over the rest of the sub-step."""
    lo, hi = 0.0, dt
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        zm = _rk4(acc, z, t2, t3, zd, t2d, t3d, u1, u2, u3, a1z, a12, a13, mid)[0]
        if (z - xs) * (zm - xs) > 0.0:
            lo = mid
        else:
            hi = mid
    _, t2c, t3c, zdc, t2dc, t3dc = _rk4(acc, z, t2, t3, zd, t2d, t3d, u1, u2, u3,
                                        a1z, a12, a13, hi)
    b1z, b12, b13, _ = acc(xs, zdc, t3c, t2dc, t3dc, u1, u2, u3)
    return _rk4(acc, xs, t2c, t3c, zdc, t2dc, t3dc, u1, u2, u3, b1z, b12, b13, dt - hi)
