"""Joint-space dynamics (1) of the URDF robot with friction and the contact plane (6).

    M̄(q) q̈ + V̄(q, q̇) + b q̇ + F_c tanh(q̇ / v_c) = τ + J_vᵀ f n,

* ``M̄`` (with the drives' ``armature`` on its diagonal) and ``V̄`` (Coriolis, centrifugal and
  gravity -- gravity is *not* compensated: the learning learns it) are pinocchio's, solved
  for ``q̈`` by its articulated-body algorithm (``aba``);
* ``J_v`` is the translational Jacobian of the tool point in world axes, ``n`` the plane's
  normal and ``f = max(0, K_s δ - D_s n·ṗ)`` the plane's push while the depth
  ``δ = height - n·p`` is positive (never a pull).

Integration is in joint space, where the equations have no singularity; the task-space
coordinates are used only at the communication points (:mod:`robot_plant.task_space`).
Fixed-step RK4 with ``substeps`` sub-steps per sample and the joint torque held; a sub-step
in which the tool crosses the plane's surface is split at the crossing (Illinois
regula falsi on the sub-step length) so that RK4 never integrates across the kink of (6).
"""
from __future__ import annotations

import numpy as np

from .model import RobotModel, require_pinocchio
from .parameters import PlaneParameters, RobotParameters


class Dynamics:
    """``q̈`` and the contact force of the robot and plane, and the RK4 integrator.

    Parameters
    ----------
    robot_model : RobotModel
    robot : RobotParameters
    plane : PlaneParameters
    """

    def __init__(self, robot_model: RobotModel, robot: RobotParameters, plane: PlaneParameters):
        pin = self.pin = require_pinocchio()
        self.model = model = robot_model.model
        self.data = data = model.createData()
        self.n = n = model.nv
        self.frame = frame = robot_model.frame
        self.plane = plane
        viscous, coulomb = robot_model.viscous, robot_model.coulomb
        vc = robot.coulomb_velocity
        normal = np.array(plane.normal)
        nx, ny, nz = plane.normal
        height, ks, ds = plane.height, plane.stiffness, plane.damping
        contact = ks > 0.0
        has_coulomb = bool(np.any(coulomb > 0.0))
        inv_vc = 1.0 / vc
        fk, place, fjac, aba = (pin.forwardKinematics, pin.updateFramePlacement,
                                pin.computeFrameJacobian, pin.aba)
        world = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        convention = pin.Convention.WORLD
        tanh = np.tanh

        def depth(q):
            """``δ = height - n·p(q)`` [m] (> 0: the tool is in the plane)."""
            fk(model, data, q)
            p = place(model, data, frame).translation
            return height - (nx * p[0] + ny * p[1] + nz * p[2])

        def push(q, v, d):
            """``(f, n·J_v)`` in contact at depth ``d > 0``: the push [N] and its joint direction."""
            jn = normal @ fjac(model, data, q, frame, world)[:3]     # n·J_v
            f = ks * d - ds * float(jn @ v)
            return (f, jn) if f > 0.0 else (0.0, jn)

        def acc(q, v, tau):
            """``(q̈, f, δ)`` at ``(q, q̇)`` with joint torque ``τ`` [rad/s², N, m].

            ABA in pinocchio's WORLD convention also places the joints, so the tool point
            (and the depth) comes from it without another forward-kinematics pass; in
            contact ABA runs again with the plane's push.
            """
            u = tau - viscous * v
            if has_coulomb:
                u = u - coulomb * tanh(v * inv_vc)
            a = aba(model, data, q, v, u, convention)
            p = place(model, data, frame).translation
            d = height - (nx * p[0] + ny * p[1] + nz * p[2])
            f = 0.0
            if contact and d > 0.0:
                f, jn = push(q, v, d)
                if f:
                    a = aba(model, data, q, v, u + f * jn, convention)   # + J_vᵀ (f n)
            return a, f, d

        def contact_state(q, v):
            """``(f, δ)`` at ``(q, q̇)``: the plane's push [N] and the depth [m]."""
            d = depth(q)
            if contact and d > 0.0:
                return push(q, v, d)[0], d
            return 0.0, d

        def contact_at(p, jv, v):
            """``(f, δ)`` from the tool point ``p`` and its Jacobian ``J_v`` (world axes) known."""
            d = height - (nx * p[0] + ny * p[1] + nz * p[2])
            if contact and d > 0.0:
                f = ks * d - ds * float((normal @ jv) @ v)
                return (f if f > 0.0 else 0.0), d
            return 0.0, d

        self.depth, self.acc, self.contact_state = depth, acc, contact_state
        self.contact_at = contact_at
        self.contact = contact
        self._friction = (viscous, coulomb, vc)

        def rk4(q, v, a1, tau, dt):
            """One classical RK4 step of ``dt`` from ``(q, q̇)`` whose first stage ``q̈ = a1``."""
            h2 = 0.5 * dt
            q2 = q + h2 * v
            v2 = v + h2 * a1
            a2 = acc(q2, v2, tau)[0]
            q3 = q + h2 * v2
            v3 = v + h2 * a2
            a3 = acc(q3, v3, tau)[0]
            q4 = q + dt * v3
            v4 = v + dt * a3
            a4 = acc(q4, v4, tau)[0]
            d6 = dt / 6.0
            return q + d6 * (v + 2.0 * (v2 + v3) + v4), v + d6 * (a1 + 2.0 * (a2 + a3) + a4)

        def split(q, v, a1, tau, dt, d0):
            """RK4 over a sub-step in which the tool crosses the surface: to the crossing, then on."""
            lo, hi, glo, ghi = 0.0, dt, d0, None
            qe, _ = rk4(q, v, a1, tau, dt)
            ghi = depth(qe)
            side = 0
            t = hi
            for _ in range(60):                          # Illinois: superlinear, bracketing
                t = (lo * ghi - hi * glo) / (ghi - glo)
                if not lo < t < hi:
                    t = 0.5 * (lo + hi)
                qt, _ = rk4(q, v, a1, tau, t)
                g = depth(qt)
                if g == 0.0 or hi - lo <= 1e-13 * dt:
                    break
                if (g > 0.0) == (glo > 0.0):
                    lo, glo = t, g
                    if side == -1:
                        ghi *= 0.5
                    side = -1
                else:
                    hi, ghi = t, g
                    if side == 1:
                        glo *= 0.5
                    side = 1
                if abs(g) <= 1e-15:
                    break
            qc, vc_ = rk4(q, v, a1, tau, t)
            ac = acc(qc, vc_, tau)[0]
            return rk4(qc, vc_, ac, tau, dt - t)

        def integrate(q, v, a1, tau, dt, substeps, d0):
            """``substeps`` RK4 sub-steps of ``dt`` with ``τ`` held; ``a1, d0``: ``q̈`` and depth now.

            Returns ``(q, q̇, crossings)``.
            """
            crossings = 0
            last = substeps - 1
            for i in range(substeps):
                qn, vn = rk4(q, v, a1, tau, dt)
                if i < last:
                    an, _, d1 = acc(qn, vn, tau)      # the next sub-step's first stage
                else:
                    an, d1 = None, (depth(qn) if contact else d0)
                if contact and (d1 > 0.0) != (d0 > 0.0):
                    qn, vn = split(q, v, a1, tau, dt, d0)
                    crossings += 1
                    if i < last:
                        an, _, d1 = acc(qn, vn, tau)
                    else:
                        d1 = depth(qn)
                q, v, a1, d0 = qn, vn, an, d1
            return q, v, crossings

        self.rk4, self.integrate = rk4, integrate

    def contact_force(self, q, v) -> float:
        """The plane's push ``f`` along its normal at ``(q, q̇)`` [N] (>= 0)."""
        return self.contact_state(np.asarray(q, dtype=float), np.asarray(v, dtype=float))[0]

    def accelerations(self, q, v, tau):
        """``(q̈, f)``: joint accelerations [rad/s²] and the plane's push [N] for torque ``τ``."""
        a, f, _ = self.acc(np.asarray(q, dtype=float), np.asarray(v, dtype=float),
                           np.asarray(tau, dtype=float))
        return a, f

    def friction(self, v) -> np.ndarray:
        """Joint friction ``b q̇ + F_c tanh(q̇ / v_c)`` [N m]."""
        viscous, coulomb, vc = self._friction
        v = np.asarray(v, dtype=float)
        return viscous * v + coulomb * np.tanh(v / vc)
