"""A reference trajectory for any number of task axes: waypoints joined by quintic blends.

Each axis ``i`` has its own waypoints ``(t_{i,0}, x_{i,0}), (t_{i,1}, x_{i,1}), ...`` with
strictly increasing times. Between two waypoints the axis moves rest to rest along the
blend of (33),

    x(t) = x_k + (x_{k+1} - x_k) p(s),   s = (t - t_k) / (t_{k+1} - t_k),
    p(s) = 6 s^5 - 15 s^4 + 10 s^3,

which starts and ends with zero velocity and acceleration, so ``X_d, Ẋ_d, Ẍ_d`` are
continuous everywhere. Before its first waypoint an axis holds the first value, after its
last the last value. The paper's reference (33) is the case ``z1: (0, 0), (1500/f_s, -0.045),
(3000/f_s, 0)``, ``θ2: (0, 2.017), (3000/f_s, 2.617)``, ``θ3: (0, 1.885), (3000/f_s, 1.385)``
(:meth:`WaypointTrajectory.from_reference`).

Same interface as :class:`lic_controller.reference.ReferenceTrajectory`:
:meth:`~WaypointTrajectory.sample`, :meth:`~WaypointTrajectory.at` and
:meth:`~WaypointTrajectory.initial_position`. numpy only.
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from .parameters import ParameterError


def _blend_arrays(s, duration):
    """``p, dp/dt, d2p/dt2`` of the quintic blend at normalised times ``s`` in [0, 1]."""
    s2 = s * s
    p = s2 * s * (10.0 - 15.0 * s + 6.0 * s2)
    dp = 30.0 * s2 * (1.0 - s) ** 2 / duration
    ddp = 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s) / (duration * duration)
    return p, dp, ddp


def _finite(name, value):
    if isinstance(value, (bool, str, bytes)) or value is None:
        raise ParameterError(name, value, "a finite number")
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ParameterError(name, value, "a finite number") from None
    if not math.isfinite(value):
        raise ParameterError(name, value, "a finite number")
    return value


@dataclass(frozen=True)
class AxisWaypoints:
    """The waypoints of one axis.

    Parameters
    ----------
    times : tuple of float
        Waypoint times [s], strictly increasing, the first >= 0; at least one.
    values : tuple of float
        The axis' value at each waypoint [m or rad].
    name : str
        Used in error messages (``trajectory.waypoints[i]``).
    """

    times: tuple
    values: tuple
    name: str = "trajectory.waypoints"

    def __post_init__(self):
        times, values = self.times, self.values
        if isinstance(times, (str, bytes)) or not hasattr(times, "__len__") or \
                isinstance(values, (str, bytes)) or not hasattr(values, "__len__"):
            raise ParameterError(self.name, (times, values), "lists of waypoint times and values")
        if len(times) != len(values) or len(times) == 0:
            raise ParameterError(self.name, {"times": list(times), "values": list(values)},
                                 "as many times as values, at least one waypoint")
        t = tuple(_finite(f"{self.name}.times[{k + 1}]", v) for k, v in enumerate(times))
        x = tuple(_finite(f"{self.name}.values[{k + 1}]", v) for k, v in enumerate(values))
        if t[0] < 0.0:
            raise ParameterError(f"{self.name}.times[1]", t[0], ">= 0 s")
        for k in range(1, len(t)):
            if not t[k] > t[k - 1]:
                raise ParameterError(f"{self.name}.times[{k + 1}]", t[k],
                                     f"> the previous waypoint time {t[k - 1]:g} s "
                                     f"(strictly increasing)")
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "values", x)

    def sample(self, t: np.ndarray):
        """``x, ẋ, ẍ`` of this axis at the times ``t`` (1-D array)."""
        knots = np.asarray(self.times)
        vals = np.asarray(self.values)
        x = np.full(t.shape, vals[0])
        xd = np.zeros(t.shape)
        xdd = np.zeros(t.shape)
        if knots.size == 1:
            return x, xd, xdd
        seg = np.searchsorted(knots, t, side="right") - 1   # t_k <= t < t_{k+1}
        after = seg >= knots.size - 1
        x[after] = vals[-1]
        inside = (seg >= 0) & ~after
        k = seg[inside]
        duration = knots[k + 1] - knots[k]
        s = (t[inside] - knots[k]) / duration
        p, dp, ddp = _blend_arrays(s, duration)
        step = vals[k + 1] - vals[k]
        x[inside] = vals[k] + step * p
        xd[inside] = step * dp
        xdd[inside] = step * ddp
        return x, xd, xdd


@dataclass(frozen=True)
class WaypointTrajectory:
    """``X_d(t)`` of ``n`` axes, each through its waypoints with quintic blends.

    Parameters
    ----------
    axes : tuple of AxisWaypoints
        One per task axis, in the order of ``X``.
    """

    axes: tuple

    def __post_init__(self):
        axes = self.axes
        if isinstance(axes, (str, bytes)) or not hasattr(axes, "__len__") or len(axes) == 0 or \
                not all(isinstance(a, AxisWaypoints) for a in axes):
            raise ParameterError("trajectory.waypoints", axes, "one AxisWaypoints per task axis")
        object.__setattr__(self, "axes", tuple(axes))

    @classmethod
    def from_waypoints(cls, waypoints) -> "WaypointTrajectory":
        """From ``[[(t, x), (t, x), ...], ...]``: one list of ``(time [s], value)`` pairs per axis.

        Raises
        ------
        ParameterError
            Naming ``trajectory.waypoints[i]`` (axes numbered from 1).
        """
        if isinstance(waypoints, (str, bytes)) or not hasattr(waypoints, "__len__") or \
                len(waypoints) == 0:
            raise ParameterError("trajectory.waypoints", waypoints,
                                 "one list of [time, value] pairs per task axis")
        axes = []
        for i, axis in enumerate(waypoints):
            name = f"trajectory.waypoints[{i + 1}]"
            if isinstance(axis, (str, bytes)) or not hasattr(axis, "__len__") or \
                    not all(hasattr(pt, "__len__") and not isinstance(pt, (str, bytes))
                            and len(pt) == 2 for pt in axis):
                raise ParameterError(name, axis, "a list of [time, value] pairs")
            axes.append(AxisWaypoints(tuple(pt[0] for pt in axis), tuple(pt[1] for pt in axis),
                                      name))
        return cls(tuple(axes))

    @classmethod
    def from_reference(cls, ref) -> "WaypointTrajectory":
        """The paper's reference (33) (a :class:`~lic_controller.reference.ReferenceTrajectory`)
        as waypoints."""
        return cls.from_waypoints([
            [(0.0, ref.z_start), (ref.z_down_time, ref.z_start - ref.z_depth),
             (ref.z_up_time, ref.z_start)],
            [(0.0, ref.theta2_start), (ref.theta_move_time, ref.theta2_end)],
            [(0.0, ref.theta3_start), (ref.theta_move_time, ref.theta3_end)],
        ])

    @property
    def n(self) -> int:
        """Number of task axes."""
        return len(self.axes)

    def waypoints(self) -> list:
        """``[[[t, x], ...], ...]``: the waypoints as plain lists (for a scenario file)."""
        return [[[t, x] for t, x in zip(a.times, a.values)] for a in self.axes]

    def sample(self, times) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``X_d, Ẋ_d, Ẍ_d`` at the given times, each of shape ``(len(times), n)``."""
        t = np.asarray(times, dtype=float).ravel()
        out = [np.empty((t.size, self.n)) for _ in range(3)]
        for i, axis in enumerate(self.axes):
            for arr, col in zip(out, axis.sample(t)):
                arr[:, i] = col
        return tuple(out)

    def at(self, t: float) -> tuple[list[float], list[float], list[float]]:
        """``X_d(t), Ẋ_d(t), Ẍ_d(t)`` as lists of ``n`` floats."""
        x, xd, xdd = self.sample([float(t)])
        return x[0].tolist(), xd[0].tolist(), xdd[0].tolist()

    def initial_position(self) -> list[float]:
        """``X_d(0)``: where the robot starts each trial."""
        return self.at(0.0)[0]

    def end_time(self) -> float:
        """The last waypoint time of any axis [s]: from then on ``X_d`` holds."""
        return max(a.times[-1] for a in self.axes)
