"""Control law (13), intermediate error (15), compensator (16), impedance error (9).

All functions work per joint on vectors of shape ``(n,)`` (the gains are diagonal).
With the gains of (22) the law (13) is ``T = k1 z + m`` and the compensator gains are

* ``L_p = M_m^-1 K_m - a α I``,
* ``L_v = M_m^-1 C_m - a I - α I``,
* ``L_r = M_m^-1``,

chosen so that identity (18) holds: ``w = M_m (ż + α z)``.
"""
from __future__ import annotations


import numpy as np

from .parameters import LearningGains, TargetImpedance


def compensator_gains(target: TargetImpedance, gains: LearningGains):
    """``(L_p, L_v, L_r)`` of (22), each the diagonal, shape ``(n,)``."""
    lp = target.stiffness / target.inertia - gains.a * gains.alpha
    lv = target.damping / target.inertia - gains.a - gains.alpha
    lr = 1.0 / target.inertia
    return lp, lv, lr


def intermediate_error(a, e, e_dot, y):
    """``z = a e + ė + y`` (15), with ``e = X_d - X`` and ``ė = Ẋ_d - Ẋ``."""
    return a * e + e_dot + y


def control_law(k1, z, m):
    """``T = K_p e + K_v ė + K_y y + m = k1 z + m``, (13) with the gains (22)."""
    return k1 * z + m


def compensator_derivative(alpha, lp, lv, lr, y, e, e_dot, force):
    """``ẏ = -α y + L_p e + L_v ė + L_r F`` (16)."""
    return -alpha * y + lp * e + lv * e_dot + lr * force


def compensator_discretization(alpha, step_size: float):
    """Exact zero-order-hold discretization of (16) over one sample ``h``.

    Returns ``(Φ, Γ)`` with ``y[j+1] = Φ y[j] + Γ (L_p e[j] + L_v ė[j] + L_r F[j])``,
    ``Φ = exp(-α h)`` and ``Γ = (1 - exp(-α h)) / α``, per joint.
    """
    alpha = np.asarray(alpha, dtype=float)
    phi = np.exp(-alpha * step_size)
    gamma = -np.expm1(-alpha * step_size) / alpha
    return phi, gamma


def compensator_step(phi, gamma, lp, lv, lr, y, e, e_dot, force):
    """One sample of (16) with the inputs held: ``y[j+1]``."""
    return phi * y + gamma * (lp * e + lv * e_dot + lr * force)


def impedance_error(target: TargetImpedance, e, e_dot, e_ddot, force):
    """Impedance error (9)/(36): ``w = M_m ë + C_m ė + K_m e + F``.

    Works on vectors ``(n,)`` or on time series ``(N, n)``.
    """
    return target.inertia * e_ddot + target.damping * e_dot + target.stiffness * e + force


def impedance_error_over_hold(target: TargetImpedance, e, e_dot, force, step_size: float):
    """(36) at the samples with the acceleration over each hold instead of at its start.

    ``w_s[j] = M_m (ė[j+1] - ė[j]) / h + C_m ė[j] + K_m e[j] + F[j]`` for ``j = 0 .. N-2``:
    the impedance error that sampled measurements of ``Ẋ`` can show (a held torque makes the
    acceleration jump at every sample, so the plant's ``Ẍ(t_j)`` under the new torque differs
    from the mean over the sample by O(h)). Time series ``(N, n)`` in, ``(N - 1, n)`` out.
    """
    e, e_dot, force = (np.asarray(v, dtype=float) for v in (e, e_dot, force))
    e_ddot = np.diff(e_dot, axis=0) / step_size
    return impedance_error(target, e[:-1], e_dot[:-1], e_ddot, force[:-1])


def rms(values, axis=0):
    """Root mean square along ``axis``."""
    values = np.asarray(values, dtype=float)
    return np.sqrt(np.mean(values * values, axis=axis))


__all__ = ["compensator_gains", "intermediate_error", "control_law", "compensator_derivative",
           "compensator_discretization", "compensator_step", "impedance_error",
           "impedance_error_over_hold", "rms"]
