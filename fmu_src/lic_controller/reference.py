"""The reference trajectory (33) of the experiment: quintic blends in z1, θ2, θ3.

``p(s) = 6 s^5 - 15 s^4 + 10 s^3`` rises from 0 to 1 with zero velocity and acceleration at
both ends. With ``f_s = 244`` Hz the paper's segments are, in samples:

* ``z1``: down by 0.045 m over samples 0-1500, back up over 1500-3000, then hold;
* ``θ2``: 2.017 -> 2.617 rad over samples 0-3000, then hold;
* ``θ3``: 1.885 -> 1.385 rad over samples 0-3000, then hold.
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from .parameters import ParameterError

_SAMPLED: dict = {}  # (trajectory, times) -> (X_d, Ẋ_d, Ẍ_d) of ReferenceTrajectory.sample


def _blend(t: float, duration: float) -> tuple[float, float, float]:
    """``p, dp/dt, d2p/dt2`` of the quintic blend at time ``t`` over ``[0, duration]``."""
    if t <= 0.0:
        return 0.0, 0.0, 0.0
    if t >= duration:
        return 1.0, 0.0, 0.0
    s = t / duration
    s2 = s * s
    p = s2 * s * (10.0 - 15.0 * s + 6.0 * s2)
    dp = 30.0 * s2 * (1.0 - s) ** 2 / duration
    ddp = 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s) / (duration * duration)
    return p, dp, ddp


@dataclass(frozen=True)
class ReferenceTrajectory:
    """Reference (33) ``X_d(t) = [z1d, θ2d, θ3d]`` with its first two derivatives.

    Parameters
    ----------
    z_start : float
        Height of z1 at the start and end of the trial [m].
    z_depth : float
        How far z1 goes down [m] (the paper: 0.045).
    z_down_time : float
        End of the downward blend [s] (the paper: 1500 / 244).
    z_up_time : float
        End of the upward blend [s] (the paper: 3000 / 244); the upward blend starts at
        ``z_down_time``.
    theta2_start, theta2_end, theta3_start, theta3_end : float
        Start and end angles of θ2 and θ3 [rad].
    theta_move_time : float
        End of the blends of θ2 and θ3 [s] (the paper: 3000 / 244).
    """

    z_start: float = 0.0
    z_depth: float = 0.045
    z_down_time: float = 1500.0 / 244.0
    z_up_time: float = 3000.0 / 244.0
    theta2_start: float = 2.017
    theta2_end: float = 2.617
    theta3_start: float = 1.885
    theta3_end: float = 1.385
    theta_move_time: float = 3000.0 / 244.0

    def __post_init__(self):
        for name in ("z_start", "z_depth", "z_down_time", "z_up_time", "theta2_start",
                     "theta2_end", "theta3_start", "theta3_end", "theta_move_time"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating)) \
                    or not math.isfinite(value):
                raise ParameterError(f"trajectory.{name}", value, "a finite number")
            object.__setattr__(self, name, float(value))
        if self.z_down_time <= 0.0:
            raise ParameterError("trajectory.z_down_time", self.z_down_time, "> 0 s")
        if self.z_up_time <= self.z_down_time:
            raise ParameterError("trajectory.z_up_time", self.z_up_time,
                                 f"> z_down_time = {self.z_down_time:g} s")
        if self.theta_move_time <= 0.0:
            raise ParameterError("trajectory.theta_move_time", self.theta_move_time, "> 0 s")

    def at(self, t: float) -> tuple[list[float], list[float], list[float]]:
        """``X_d(t), Ẋ_d(t), Ẍ_d(t)`` as lists of 3 floats."""
        pd, dpd, ddpd = _blend(t, self.z_down_time)
        if t < self.z_down_time:
            z, dz, ddz = -self.z_depth * pd, -self.z_depth * dpd, -self.z_depth * ddpd
        else:
            pu, dpu, ddpu = _blend(t - self.z_down_time, self.z_up_time - self.z_down_time)
            z = -self.z_depth + self.z_depth * pu
            dz, ddz = self.z_depth * dpu, self.z_depth * ddpu
        p, dp, ddp = _blend(t, self.theta_move_time)
        d2 = self.theta2_end - self.theta2_start
        d3 = self.theta3_end - self.theta3_start
        return ([self.z_start + z, self.theta2_start + d2 * p, self.theta3_start + d3 * p],
                [dz, d2 * dp, d3 * dp],
                [ddz, d2 * ddp, d3 * ddp])

    def sample(self, times) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``X_d, Ẋ_d, Ẍ_d`` at the given times, each of shape ``(len(times), 3)``.

        The last few samplings are kept (an FMU rebuilds its controller at every
        ``fmi2Reset``, on the same grid): the caller gets fresh copies of the same values.
        """
        times = np.asarray(times, dtype=float)
        key = (self, times.shape, times.tobytes())
        cached = _SAMPLED.get(key)
        if cached is None:
            rows = [self.at(float(t)) for t in times.ravel()]
            cached = tuple(np.array([r[i] for r in rows], dtype=float).reshape(-1, 3)
                           for i in range(3))
            if len(_SAMPLED) >= 8:
                _SAMPLED.clear()
            _SAMPLED[key] = cached
        return tuple(a.copy() for a in cached)

    def initial_position(self) -> list[float]:
        """``X_d(0)``: where the robot starts each trial."""
        return self.at(0.0)[0]
