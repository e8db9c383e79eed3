"""Dynamics of the SCARA, (29)-(30), with friction and the environment (6).

Joint space is task space (``J = I``, (5)): ``X = q = [z1, θ2, θ3]``,

    M(q) q̈ + V(q, q̇) + F_fric(q̇) = τ + f,

* ``m11 = m1 + m2 + m3``, ``m12 = m13 = 0``,
* ``m22 = (m2 + m3) a2² + m3 a3² + 2 m3 a2 a3 cos θ3``,
* ``m23 = m32 = m3 a3² + m3 a2 a3 cos θ3``, ``m33 = m3 a3²``,
* ``v1 = m11 g``, ``v2 = -m3 a2 a3 sin θ3 (θ̇3² + 2 θ̇2 θ̇3)``, ``v3 = m3 a2 a3 sin θ3 θ̇2²``,
* ``F_fric = b q̇ + F_c tanh(q̇ / v_c)`` per joint,
* ``f = [K_s (X_s - z1) - D_s ż1, 0, 0]`` while ``z1 < X_s`` (never pulling), else 0.

The functions below are the readable form (scalar Python: for three joints much faster than
numpy's per-call cost); :data:`ACCELERATION` is the same arithmetic as a template from which
:mod:`scara_plant.kernels` generates the integration code, in Python and in C.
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


# -- the same arithmetic as a template on scalars ----------------------------------------------
# :func:`accelerations` written out on scalars, the operations in the same order (so the results
# are identical), with the parameters folded into the constants of
# :func:`scara_plant.kernels.parameter_vector`. scara_plant.kernels pastes it into every stage of
# the integrators and generates from it both the Python and the C kernels. The placeholders are
# the names of the state (``z, ż1, θ3, θ̇2, θ̇3``) and of the result (``z̈1, θ̈2, θ̈3``); the torque
# is ``u1, u2, u3``. Only the syntax that scara_plant.kernels translates into C may appear.
CONTACT = """\
fz = 0.0
if ks != 0.0 and {z} < xs:
    f = ks * (xs - {z}) - ds * {zd}
    if f > 0.0:
        fz = f
"""
"""``f1`` of (6) into ``fz``: the plane pushes while ``z1 < X_s``, never pulls."""

ACCELERATION = CONTACT + """\
fr1 = b1 * {zd}
if c1 != 0.0:
    fr1 += c1 * tanh({zd} / vc)
fr2 = b2 * {t2d}
if c2 != 0.0:
    fr2 += c2 * tanh({t2d} / vc)
fr3 = b3 * {t3d}
if c3 != 0.0:
    fr3 += c3 * tanh({t3d} / vc)
c = m3a2a3 * cos({t3})
s = m3a2a3 * sin({t3})
m22 = m22_0 + 2.0 * c
m23 = m3a3 + c
r2 = u2 + s * ({t3d} * {t3d} + 2.0 * {t2d} * {t3d}) - fr2
r3 = u3 - s * {t2d} * {t2d} - fr3
det = m22 * m3a3 - m23 * m23
{az} = (u1 + fz - mzg - fr1) / mz
{a2} = (m3a3 * r2 - m23 * r3) / det
{a3} = (m22 * r3 - m23 * r2) / det
"""
"""``q̈`` of (29)-(30) with friction and ``f1`` of (6): ``M q̈ = τ + f - V - F_fric``, the 2x2
block of ``M`` for ``θ2, θ3`` solved by Cramer's rule (``m12 = m13 = 0``)."""
