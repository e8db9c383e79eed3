"""Parameters of the sensor models, with units, and their validation.

Per joint ``i`` (task space = joint space, ``J = I``; the SCARA's ``X = [z1, θ2, θ3]``), the
controller measures

* position: ``X_m = q(X) + σ_p n_p`` -- ``q`` rounds to the encoder resolution ``r_i``
  [m for a linear axis, rad for a revolute one] (0: no quantisation);
* velocity: the true ``Ẋ``, or (``differentiate_position``) the backward difference of the
  measured position through a first-order low-pass of cut-off ``f_v,i`` [Hz] (0: the raw
  difference), ``v[j] = LP((X_m[j] - X_m[j-1]) / h)``; then ``+ σ_v n_v``;
* force, on the channels the force sensor has (``force_measured``; the SCARA's sensor
  reads ``f1`` only, (34)): ``F_m = LP_f(F + b + σ_s n_s) + σ_f n_f`` with bias ``b``,
  sensor noise ``σ_s`` before the sensor's low-pass of cut-off ``f_f`` [Hz] (0: none), and
  the additive noise ``σ_f``; channels without a sensor pass ``F`` through.

``σ_p, σ_v, σ_f`` are the scenario's ``[noise]`` keys ``position_std``, ``velocity_std``,
``force_std`` (seeded Gaussian noise added to the measurements), drawn exactly as before
this package existed. Everything defaults to off.

Every check raises :class:`SensorParameterError` naming the parameter and the allowed range.
"""
from __future__ import annotations

from dataclasses import dataclass, fields
import math

import numpy as np


class SensorParameterError(ValueError):
    """A sensor parameter is out of its allowed range."""

    def __init__(self, name: str, value, allowed: str):
        self.name, self.value, self.allowed = name, value, allowed
        super().__init__(f"parameter {name!r} = {value!r} is invalid; allowed: {allowed}")


def _vector(name, value, n, low=0.0, high=None, what="a number"):
    if isinstance(value, (str, bytes, bool)) or value is None:
        raise SensorParameterError(name, value, f"{what} or a list of {n}")
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise SensorParameterError(name, value, f"{what} or a list of {n}") from None
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise SensorParameterError(name, value, f"{what} or a list of {n}, finite")
    if (low is not None and np.any(arr < low)) or (high is not None and np.any(arr > high)):
        rng = f"[{'-inf' if low is None else format(low, 'g')}, {'inf' if high is None else format(high, 'g')}]"
        raise SensorParameterError(name, [float(v) for v in arr], f"every entry in {rng}")
    return tuple(float(v) for v in arr)


def _flags(name, value, n):
    if isinstance(value, (bool, np.bool_)):
        return (bool(value),) * n
    if not isinstance(value, (list, tuple)) or len(value) != n or \
            not all(isinstance(v, (bool, np.bool_)) for v in value):
        raise SensorParameterError(name, value, f"true/false or a list of {n} of them")
    return tuple(bool(v) for v in value)


@dataclass(frozen=True)
class SensorParameters:
    """What the sensors do to the plant's signals, per joint (all off by default).

    Parameters
    ----------
    joints : int
        Number of joints ``n`` (3 for the SCARA).
    position_resolution : float or sequence of n float
        Encoder resolution ``r_i`` [m or rad per count], in [0, 1]; 0 = exact position.
        For a revolute axis see :func:`encoder_resolution`.
    differentiate_position : bool
        Estimate the velocity from the measured position (backward difference and
        low-pass) instead of measuring it.
    velocity_cutoff : float or sequence of n float
        Cut-off ``f_v`` of the velocity estimator's first-order low-pass [Hz], >= 0 and
        below the Nyquist frequency ``1/(2h)``; 0 = the raw backward difference.
    force_measured : bool or sequence of n bool, optional
        Which channels of ``F`` the force sensor reads (the others pass ``F`` through);
        default the first (the SCARA's z axis, (34)).
    force_bias : float or sequence of n float
        Constant offset ``b`` of the force sensor [N or N m], |b| <= 1e6.
    force_noise_std : float or sequence of n float
        Standard deviation ``σ_s`` of the sensor's own noise, before its low-pass [N or N m],
        in [0, 1e3].
    force_cutoff : float or sequence of n float
        Cut-off ``f_f`` of the force sensor's first-order low-pass [Hz], >= 0 and below
        ``1/(2h)``; 0 = no filter.
    position_std, velocity_std, force_std : float or sequence of n float
        The ``[noise]`` section: Gaussian noise added to the measured position [m, rad],
        velocity [m/s, rad/s] and force [N] (force: on the measured channels), in [0, 1e3].
    """

    joints: int = 3
    position_resolution: tuple = 0.0
    differentiate_position: bool = False
    velocity_cutoff: tuple = 0.0
    force_measured: tuple | None = None
    force_bias: tuple = 0.0
    force_noise_std: tuple = 0.0
    force_cutoff: tuple = 0.0
    position_std: tuple = 0.0
    velocity_std: tuple = 0.0
    force_std: tuple = 0.0

    def __post_init__(self):
        n = self.joints
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 1 <= n <= 64:
            raise SensorParameterError("joints", n, "an integer in [1, 64]")
        put = lambda name, value: object.__setattr__(self, name, value)  # noqa: E731
        put("position_resolution", _vector("position_resolution", self.position_resolution,
                                           n, 0.0, 1.0, "a resolution in m or rad"))
        if not isinstance(self.differentiate_position, (bool, np.bool_)):
            raise SensorParameterError("differentiate_position", self.differentiate_position,
                                       "true or false")
        put("differentiate_position", bool(self.differentiate_position))
        put("velocity_cutoff", _vector("velocity_cutoff", self.velocity_cutoff, n, 0.0, None,
                                       "a cut-off in Hz"))
        measured = (True,) + (False,) * (n - 1) if self.force_measured is None else self.force_measured
        put("force_measured", _flags("force_measured", measured, n))
        put("force_bias", _vector("force_bias", self.force_bias, n, -1e6, 1e6))
        put("force_noise_std", _vector("force_noise_std", self.force_noise_std, n, 0.0, 1e3))
        put("force_cutoff", _vector("force_cutoff", self.force_cutoff, n, 0.0, None,
                                    "a cut-off in Hz"))
        for name in ("position_std", "velocity_std", "force_std"):
            put(name, _vector(name, getattr(self, name), n, 0.0, 1e3))

    # -- what is on --------------------------------------------------------------------------
    @property
    def quantizes(self) -> bool:
        return any(r > 0.0 for r in self.position_resolution)

    @property
    def has_force_sensor_model(self) -> bool:
        """Bias, sensor noise or low-pass on a measured force channel."""
        return any(m and (b != 0.0 or s > 0.0 or c > 0.0) for m, b, s, c in zip(
            self.force_measured, self.force_bias, self.force_noise_std, self.force_cutoff))

    @property
    def has_additive_noise(self) -> bool:
        """Any of the ``[noise]`` section's standard deviations is > 0."""
        return any(s > 0.0 for s in self.position_std + self.velocity_std + self.force_std)

    @property
    def active(self) -> bool:
        """Whether the measured signals can differ from the true ones at all."""
        return (self.quantizes or self.differentiate_position or self.has_force_sensor_model
                or self.has_additive_noise)

    def check_step_size(self, step_size: float) -> None:
        """Raise :class:`SensorParameterError` if a cut-off is not below ``1/(2h)``."""
        nyquist = 0.5 / float(step_size)
        for name in ("velocity_cutoff", "force_cutoff"):
            values = getattr(self, name)
            if any(v >= nyquist for v in values):
                raise SensorParameterError(name, list(values),
                                           f"every entry 0 (no filter) or a cut-off in Hz in "
                                           f"(0, {nyquist:g}) (below 1/(2h), h = {step_size:g} s)")

    @classmethod
    def from_noise(cls, noise: dict, joints: int = 3) -> "SensorParameters":
        """Only the ``[noise]`` section (``position_std``, ``velocity_std``, ``force_std``)."""
        return cls(joints=joints, **{k: noise.get(k, 0.0) for k in
                                     ("position_std", "velocity_std", "force_std")})

    def record(self) -> dict:
        """A JSON-ready dict of every parameter (for results and FMU documentation)."""
        return {f.name: (list(v) if isinstance(v, tuple) else v)
                for f in fields(self) for v in (getattr(self, f.name),)}


def encoder_resolution(pulses_per_revolution: float, quadrature: int = 4,
                       gear_ratio: float = 1.0) -> float:
    """Resolution of an incremental encoder on a revolute axis [rad per count].

    ``2π / (pulses · quadrature · gear_ratio)``: ``quadrature`` edges are counted per pulse
    (4 with both edges of both channels), and an encoder on the motor side of a gear of
    ``gear_ratio`` turns that many times per turn of the joint.
    """
    for name, value, low in (("pulses_per_revolution", pulses_per_revolution, 1.0),
                             ("gear_ratio", gear_ratio, 1e-6)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or \
                not math.isfinite(value) or value < low:
            raise SensorParameterError(name, value, f"a number >= {low:g}")
    if quadrature not in (1, 2, 4) or isinstance(quadrature, bool):
        raise SensorParameterError("quadrature", quadrature, "1, 2 or 4 (edges counted per pulse)")
    return 2.0 * math.pi / (pulses_per_revolution * quadrature * gear_ratio)


SEIKO_TT3000_PULSES = (600.0, 800.0)
"""Pulses per revolution of the encoders of joints two and three (Section IV-A)."""

SEIKO_TT3000_Z_RESOLUTION = 0.01044e-3
"""One pulse of the prismatic joint's encoder [m] (Section IV-A)."""


def seiko_tt3000(quadrature: int = 4, gear_ratio: float = 1.0) -> tuple:
    """The paper's encoder resolutions ``[z1 (m), θ2 (rad), θ3 (rad)]``.

    The paper gives 600 and 800 pulses per revolution on θ2 and θ3 and 0.01044 mm per pulse
    on z; it says neither how the pulses are counted nor whether the encoders sit before a
    gear. The default reads them as joint-side encoders counted in quadrature (x4):
    2π/2400 = 2.62 mrad and 2π/3200 = 1.96 mrad per count.
    """
    return (SEIKO_TT3000_Z_RESOLUTION,) + tuple(
        encoder_resolution(p, quadrature, gear_ratio) for p in SEIKO_TT3000_PULSES)


__all__ = ["SensorParameterError", "SensorParameters", "encoder_resolution", "seiko_tt3000",
           "SEIKO_TT3000_PULSES", "SEIKO_TT3000_Z_RESOLUTION"]
