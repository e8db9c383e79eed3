"""What one trial records: the plant's true signals, what its sensors measured, the controller's."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

SIGNALS = ("X", "Xdot", "Xddot", "F", "T", "m", "z")
"""Recorded signals, each of shape ``(N, n)`` (``n`` task axes, 3 for the SCARA): plant
outputs at ``t_j`` (``Ẍ`` is the acceleration reached at ``t_j``), controller outputs of
sample ``j``."""

MEASURED_SIGNALS = ("X_meas", "Xdot_meas", "F_meas")
"""``X, Ẋ, F`` as the sensors measured them at ``t_j`` (the controller's inputs), each
``(N, n)``; the true signals themselves when no sensor model is on."""


@dataclass
class TrialRecord:
    """Time series of one trial on the sample grid ``t_j = j h``, ``j = 0 .. N-1``.

    ``X_meas, Xdot_meas, F_meas`` (:data:`MEASURED_SIGNALS`) are what the controller got:
    the same arrays as ``X, Xdot, F`` unless :meth:`set_measured` gave others.
    """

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
    X_meas: np.ndarray | None = None
    Xdot_meas: np.ndarray | None = None
    F_meas: np.ndarray | None = None

    def __post_init__(self):
        if self.X_meas is None:
            self.X_meas, self.Xdot_meas, self.F_meas = self.X, self.Xdot, self.F

    @classmethod
    def empty(cls, trial: int, samples: int, step_size: float, contact_height: float,
              axes: int = 3):
        z = lambda: np.zeros((samples, axes))  # noqa: E731
        return cls(trial, np.arange(samples) * step_size, z(), z(), z(), z(), z(), z(), z(),
                   float(contact_height))

    @property
    def sensed(self) -> bool:
        """Whether the measured signals are other arrays than the true ones (a sensor model was on)."""
        return self.X_meas is not self.X

    def set_measured(self, x, x_dot, force) -> None:
        """The signals as the sensors measured them, each ``(N, n)``."""
        self.X_meas, self.Xdot_meas, self.F_meas = x, x_dot, force

    def signals(self) -> dict:
        return {name: getattr(self, name) for name in SIGNALS}


class MeasurementNoise:
    """The ``[noise]`` section alone, sample by sample: :class:`sensor_models.SensorModel`
    with only ``position_std, velocity_std, force_std``.

    The masters no longer use it (the plant FMU's sensor models and the in-process engine's
    :class:`~sensor_models.SensorModel` measure); it stays for code written against it, such
    as a benchmark's baseline master of an earlier revision.
    """

    def __init__(self, noise: dict, seed: int, trial: int, samples: int,
                 step_size: float = 1.0 / 244.0):
        from sensor_models import SensorModel, SensorParameters

        self.model = SensorModel(SensorParameters.from_noise(noise), step_size, seed, trial, samples)
        self.active = self.model.active

    def apply(self, j: int, x, x_dot, force):
        if not self.active:
            return x, x_dot, force
        self.model.sample = j          # the noise alone keeps no state between samples
        return self.model.measure(j, x, x_dot, force)
