"""Dynamics of the SCARA, (29)-(30), with friction and the environment (6).

Joint space is task space (``J = I``, (5)): ``X = q = [z1, θ2, θ3]``,

    M(q) q̈ + V(q, q̇) + F_fric(q̇) = τ + f,

* ``m11 = m1 + m2 + m3``, ``m12 = m13 = 0``,
* ``m22 = (m2 + m3) a2² + m3 a3² + 2 m3 a2 a3 cos θ3``,
* ``m23 = m32 = m3 a3² + m3 a2 a3 cos θ3``, ``m33 = m3 a3²``,
* ``v1 = m11 g``, ``v2 = -m3 a2 a3 sin θ3 (θ̇3² + 2 θ̇2 θ̇3)``, ``v3 = m3 a2 a3 sin θ3 θ̇2²``,
* ``F_fric = b q̇ + F_c tanh(q̇ / v_c)`` per joint,
* ``f = [K_s (X_s - z1) - D_s ż1, 0, 0]`` while ``z1 < X_s`` (never pulling), else 0.

Scalar Python arithmetic: for three joints it is much faster than numpy's per-call cost.
"""
from __future__ import annotations

import math

from .parameters import EnvironmentParameters, ScaraParameters


def inertia_matrix(p: ScaraParameters, theta3: float):
    """``M(q)`` of (29) as a 3x3 nested list [kg, kg m, kg m²]."""
    m3a3 = p.m3 * p.a3 * p.a3
    c = p.m3 * p.a2 * p.a3 * math.cos(theta3)
    m22 = (p.m2 + p.m3) * p.a2 * p.a2 + m3a3 + 2.0 * c
    m23 = m3a3 + c
    return [[p.z_mass, 0.0, 0.0], [0.0, m22, m23], [0.0, m23, m3a3]]


def bias_forces(p: ScaraParameters, theta3: float, theta2_dot: float, theta3_dot: float):
    """``V(q, q̇)`` of (30): gravity on z1, Coriolis and centrifugal terms on θ2, θ3."""
    s = p.m3 * p.a2 * p.a3 * math.sin(theta3)
    return [p.z_mass * p.gravity,
            -s * (theta3_dot * theta3_dot + 2.0 * theta2_dot * theta3_dot),
            s * theta2_dot * theta2_dot]


def contact_force(env: EnvironmentParameters, z: float, z_dot: float) -> float:
    """``f1`` of (6): the plane pushes up while the tool is below ``X_s``, never pulls [N]."""
    depth = env.contact_height - z
    if depth <= 0.0 or env.contact_stiffness == 0.0:
        return 0.0
    f = env.contact_stiffness * depth - env.contact_damping * z_dot
    return f if f > 0.0 else 0.0


def friction(p: ScaraParameters, joint: int, velocity: float) -> float:
    """Viscous plus smooth Coulomb friction of one joint [N, N m]."""
    f = p.viscous_friction[joint] * velocity
    fc = p.coulomb_friction[joint]
    if fc != 0.0:
        f += fc * math.tanh(velocity / p.coulomb_velocity)
    return f


def accelerations(p: ScaraParameters, env: EnvironmentParameters, q, qd, tau):
    """``q̈`` and the contact force ``f1`` for state ``(q, q̇)`` and torque ``τ``.

    Returns
    -------
    (list of 3 float, float)
        ``[z̈1, θ̈2, θ̈3]`` [m/s², rad/s²] and ``f1`` [N].
    """
    z, th3 = q[0], q[2]
    zd, th2d, th3d = qd
    f1 = contact_force(env, z, zd)
    mz = p.z_mass
    zdd = (tau[0] + f1 - mz * p.gravity - friction(p, 0, zd)) / mz
    m3a3 = p.m3 * p.a3 * p.a3
    c = p.m3 * p.a2 * p.a3 * math.cos(th3)
    s = p.m3 * p.a2 * p.a3 * math.sin(th3)
    m22 = (p.m2 + p.m3) * p.a2 * p.a2 + m3a3 + 2.0 * c
    m23 = m3a3 + c
    r2 = tau[1] + s * (th3d * th3d + 2.0 * th2d * th3d) - friction(p, 1, th2d)
    r3 = tau[2] - s * th2d * th2d - friction(p, 2, th3d)
    det = m22 * m3a3 - m23 * m23
    return [zdd, (m3a3 * r2 - m23 * r3) / det, (m22 * r3 - m23 * r2) / det], f1


# -- the integration arithmetic on scalars -------------------------------------------------
# One template of the acceleration arithmetic of :func:`accelerations` (same operations in the
# same order, so the results are identical), pasted into every RK4 stage of a generated
# integrator. The code is specialised on which terms exist (contact plane, Coulomb friction
# per joint) and compiled once per combination.
_ACC = """\
{ind}fz = 0.0
{ind}if {z} < xs:
{ind}    f = ks * (xs - {z}) - ds * {zd}
{ind}    if f > 0.0:
{ind}        fz = f
{ind}fr1 = b1 * {zd}{c1}
{ind}fr2 = b2 * {t2d}{c2}
{ind}fr3 = b3 * {t3d}{c3}
{ind}c = m3a2a3 * cos({t3})
{ind}s = m3a2a3 * sin({t3})
{ind}m22 = m22_0 + 2.0 * c
{ind}m23 = m3a3 + c
{ind}r2 = u2 + s * ({t3d} * {t3d} + 2.0 * {t2d} * {t3d}) - fr2
{ind}r3 = u3 - s * {t2d} * {t2d} - fr3
{ind}det = m22 * m3a3 - m23 * m23
{ind}{az} = (u1 + fz - mzg - fr1) / mz
{ind}{a2} = (m3a3 * r2 - m23 * r3) / det
{ind}{a3} = (m22 * r3 - m23 * r2) / det
"""

_RK4_STAGES = """\
{ind}h2 = 0.5 * dt
{ind}v2z = zd + h2 * a1z
{ind}v22 = t2d + h2 * a12
{ind}v23 = t3d + h2 * a13
{ind}qz = z + h2 * zd
{ind}q3 = t3 + h2 * t3d
{acc2}{ind}v3z = zd + h2 * a2z
{ind}v32 = t2d + h2 * a22
{ind}v33 = t3d + h2 * a23
{ind}qz = z + h2 * v2z
{ind}q3 = t3 + h2 * v23
{acc3}{ind}v4z = zd + dt * a3z
{ind}v42 = t2d + dt * a32
{ind}v43 = t3d + dt * a33
{ind}qz = z + dt * v3z
{ind}q3 = t3 + dt * v33
{acc4}{ind}d6 = dt / 6.0
"""

_RK4_RESULT = ("z + d6 * (zd + 2.0 * v2z + 2.0 * v3z + v4z)",
               "t2 + d6 * (t2d + 2.0 * v22 + 2.0 * v32 + v42)",
               "t3 + d6 * (t3d + 2.0 * v23 + 2.0 * v33 + v43)",
               "zd + d6 * (a1z + 2.0 * a2z + 2.0 * a3z + a4z)",
               "t2d + d6 * (a12 + 2.0 * a22 + 2.0 * a32 + a42)",
               "t3d + d6 * (a13 + 2.0 * a23 + 2.0 * a33 + a43)")

_FACTORY = """\
def make(mz, mzg, m3a3, m3a2a3, m22_0, b1, b2, b3, c1, c2, c3, vc, ks, xs, ds):
    # the constants are bound as keyword-only defaults: local variables, the fastest lookup
    def acc(z, zd, t3, t2d, t3d, u1, u2, u3, *, {constants}):
{acc}        return az, a2, a3, fz

    def rk4(z, t2, t3, zd, t2d, t3d, u1, u2, u3, a1z, a12, a13, dt, *, {constants}):
{stages}        return ({result})

    def split(z, t2, t3, zd, t2d, t3d, u1, u2, u3, a1z, a12, a13, dt, *, xs=xs, rk4=rk4, acc=acc):
        # the sub-step crosses X_s: the crossing by bisection (40 halvings), RK4 up to it
        # with z1 = X_s there, then RK4 over the rest of the sub-step
        lo, hi = 0.0, dt
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            zm = rk4(z, t2, t3, zd, t2d, t3d, u1, u2, u3, a1z, a12, a13, mid)[0]
            if (z - xs) * (zm - xs) > 0.0:
                lo = mid
            else:
                hi = mid
        _, t2c, t3c, zdc, t2dc, t3dc = rk4(z, t2, t3, zd, t2d, t3d, u1, u2, u3,
                                           a1z, a12, a13, hi)
        b1z, b12, b13, _ = acc(xs, zdc, t3c, t2dc, t3dc, u1, u2, u3)
        return rk4(xs, t2c, t3c, zdc, t2dc, t3dc, u1, u2, u3, b1z, b12, b13, dt - hi)

    def integrate(z, t2, t3, zd, t2d, t3d, u1, u2, u3, a1z, a12, a13, dt, n, *, split=split,
                  {constants}):
        for i in range(n):
            if i:
{acc1}{stages_loop}            z1 = {r0}
            if {crossing}:
                z1, t2, t3, zd, t2d, t3d = split(z, t2, t3, zd, t2d, t3d, u1, u2, u3,
                                                 a1z, a12, a13, dt)
                z = z1
                continue
            z, t2, t3, zd, t2d, t3d = (z1, {r1}, {r2}, {r3}, {r4}, {r5})
        return z, t2, t3, zd, t2d, t3d

    return acc, rk4, integrate
"""

_CONSTANTS = ", ".join(f"{name}={name}" for name in (
    "mz", "mzg", "m3a3", "m3a2a3", "m22_0", "b1", "b2", "b3", "c1", "c2", "c3", "vc", "ks", "xs",
    "ds", "cos", "sin", "tanh"))

_COMPILED: dict = {}


def _acc_code(ind, names, contact, coulomb):
    code = _ACC.format(ind=ind, **names, **{
        f"c{i + 1}": (f"\n{ind}fr{i + 1} += c{i + 1} * tanh({names[v]} / vc)"
                      if coulomb[i] else "")
        for i, v in enumerate(("zd", "t2d", "t3d"))})
    if not contact:  # no plane: f1 = 0 without the test
        lines = code.splitlines(keepends=True)
        code = lines[0] + "".join(lines[5:])
    return code


def _factory(contact: bool, coulomb: tuple):
    key = (contact, coulomb)
    if key not in _COMPILED:
        def stage(ind, k, z, zd, t3, t2d, t3d):
            return _acc_code(ind, dict(z=z, zd=zd, t3=t3, t2d=t2d, t3d=t3d, az=f"a{k}z",
                                       a2=f"a{k}2", a3=f"a{k}3"), contact, coulomb)

        def stages(ind):
            return _RK4_STAGES.format(ind=ind, acc2=stage(ind, 2, "qz", "v2z", "q3", "v22", "v23"),
                                      acc3=stage(ind, 3, "qz", "v3z", "q3", "v32", "v33"),
                                      acc4=stage(ind, 4, "qz", "v4z", "q3", "v42", "v43"))

        acc = _acc_code(" " * 8, dict(z="z", zd="zd", t3="t3", t2d="t2d", t3d="t3d", az="az",
                                      a2="a2", a3="a3"), contact, coulomb)
        acc1 = _acc_code(" " * 16, dict(z="z", zd="zd", t3="t3", t2d="t2d", t3d="t3d", az="a1z",
                                        a2="a12", a3="a13"), contact, coulomb)
        crossing = "not (z - xs) * (z1 - xs) >= 0.0" if contact else "False"
        source = _FACTORY.format(constants=_CONSTANTS, acc=acc, stages=stages(" " * 8),
                                 result=", ".join(_RK4_RESULT),
                                 acc1=acc1, stages_loop=stages(" " * 12), crossing=crossing,
                                 r0=_RK4_RESULT[0], r1=_RK4_RESULT[1], r2=_RK4_RESULT[2],
                                 r3=_RK4_RESULT[3], r4=_RK4_RESULT[4], r5=_RK4_RESULT[5])
        namespace = {"cos": math.cos, "sin": math.sin, "tanh": math.tanh}
        exec(compile(source, f"<scara_plant.dynamics integrator {key}>", "exec"), namespace)
        _COMPILED[key] = namespace["make"]
    return _COMPILED[key]


def integration_functions(p: ScaraParameters, env: EnvironmentParameters):
    """The accelerations and the RK4 integrator on scalars, with the parameters folded in.

    Returns
    -------
    acc : callable
        ``acc(z, ż, θ3, θ̇2, θ̇3, τ1, τ2, τ3)`` -> ``(z̈1, θ̈2, θ̈3, f1)`` [m/s², rad/s², rad/s², N]:
        :func:`accelerations` on scalars (``θ2`` does not enter (29)-(30)).
    rk4 : callable
        ``rk4(z, θ2, θ3, ż, θ̇2, θ̇3, τ1, τ2, τ3, z̈, θ̈2, θ̈3, dt)`` -> the state after one classical
        RK4 step of ``dt`` whose first stage ``q̈`` is given.
    integrate : callable
        ``integrate(z, θ2, θ3, ż, θ̇2, θ̇3, τ1, τ2, τ3, z̈, θ̈2, θ̈3, dt, n)`` -> the state after
        ``n`` RK4 sub-steps of ``dt`` with the torque held; a sub-step that crosses the
        surface ``X_s`` is split at the crossing (bisection), so RK4 never integrates across
        the kink of (6).

    Notes
    -----
    All three do the floating-point operations of :func:`accelerations` and of RK4 on
    3-vectors in the same order, so the results are identical to that formulation; the
    constant products are computed once and the code is specialised on which terms exist.
    """
    coulomb = tuple(c != 0.0 for c in p.coulomb_friction)
    contact = env.contact_stiffness != 0.0
    make = _factory(contact, coulomb)
    mz = p.z_mass
    m3a3 = p.m3 * p.a3 * p.a3
    return make(mz, mz * p.gravity, m3a3, p.m3 * p.a2 * p.a3,
                (p.m2 + p.m3) * p.a2 * p.a2 + m3a3,
                *p.viscous_friction, *p.coulomb_friction, p.coulomb_velocity,
                env.contact_stiffness, env.contact_height, env.contact_damping)


def acceleration_function(p: ScaraParameters, env: EnvironmentParameters):
    """``acc`` of :func:`integration_functions`."""
    return integration_functions(p, env)[0]
