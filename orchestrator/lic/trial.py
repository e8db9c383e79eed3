"""What one trial records, and the measurement noise both masters add the same way."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

SIGNALS = ("X", "Xdot", "Xddot", "F", "T", "m", "z")
"""Recorded signals, each of shape ``(N, n)`` (``n`` task axes, 3 for the SCARA): plant
outputs at ``t_j`` (``Ẍ`` is the acceleration reached at ``t_j``), controller outputs of
sample ``j``."""


@dataclass
class TrialRecord:
    """Time series of one trial on the sample grid ``t_j = j h``, ``j = 0 .. N-1``."""

    trial: int
    time: np.ndarray
    X: np.ndarray
    Xdot: np.ndarray
    Xddot: np.ndarray
    F: np.ndarray
    T: np.ndarray
    m: np.ndarray
    z: np.ndarray
    contact_height: float
    wall_time_s: float = 0.0
    completed: bool = True
    extra: dict = field(default_factory=dict)

    @classmethod
    def empty(cls, trial: int, samples: int, step_size: float, contact_height: float,
              axes: int = 3):
        z = lambda: np.zeros((samples, axes))  # noqa: E731
        return cls(trial, np.arange(samples) * step_size, z(), z(), z(), z(), z(), z(), z(),
                   float(contact_height))

    def signals(self) -> dict:
        return {name: getattr(self, name) for name in SIGNALS}


class MeasurementNoise:
    """Seeded Gaussian noise on ``X, Ẋ, F`` as the controller measures them.

    Parameters
    ----------
    noise : dict
        ``position_std`` [m, rad], ``velocity_std`` [m/s, rad/s], ``force_std`` [N].
    seed : int
        Scenario seed; the trial index is mixed in so every trial has its own draw.
    trial : int
        Trial index.
    samples : int
        Samples per trial.
    axes : int
        Task axes ``n``.
    force_axes : tuple of int
        The axes the force sensor measures (the SCARA's f1 (34); a robot's position axes).
    """

    def __init__(self, noise: dict, seed: int, trial: int, samples: int, axes: int = 3,
                 force_axes: tuple = (0,)):
        stds = (noise.get("position_std", 0.0), noise.get("velocity_std", 0.0),
                noise.get("force_std", 0.0))
        self.active = any(s > 0.0 for s in stds)
        self.axes = axes
        if self.active:
            rng = np.random.default_rng([seed, trial, 7919])
            draw = rng.standard_normal((3, samples, axes))
            self.position = draw[0] * stds[0]
            self.velocity = draw[1] * stds[1]
            self.force = draw[2] * stds[2]
            unmeasured = [i for i in range(axes) if i not in force_axes]
            self.force[:, unmeasured] = 0.0  # the force sensor measures f1 only (34)

    @classmethod
    def of(cls, scenario, trial: int, samples: int) -> "MeasurementNoise":
        """The noise of ``trial`` of ``scenario`` (its axes and the force sensor's)."""
        return cls(scenario.noise, scenario.seed, trial, samples, scenario.n, scenario.contact_axes)

    def apply(self, j: int, x, x_dot, force):
        if not self.active:
            return x, x_dot, force
        n = self.axes
        return ([x[i] + self.position[j, i] for i in range(n)],
                [x_dot[i] + self.velocity[j, i] for i in range(n)],
                [force[i] + self.force[j, i] for i in range(n)])
