"""The scenario's ``[sensors]`` and ``[noise]`` sections as the sensor models' parameters.

A scenario describes the sensors the way a data sheet does (encoder pulses per revolution,
quadrature, a gear); the sensor models (:mod:`sensor_models`, numpy only, run by the plant
FMU and by the in-process engine) take one resolution per joint. This module maps the one
onto the other, with every error naming the scenario key and its allowed range, and gives
the plant FMU's ``sensor_*`` parameters of a trial.

Keys of ``[sensors]`` (all off by default; a per-joint value is a number or ``[z1, θ2, θ3]``)::

    position_resolution            m or rad per count (0: exact position)
    encoder_pulses_per_revolution  revolute joints: pulses per revolution (0: position_resolution)
    encoder_quadrature             edges counted per pulse: 1, 2 or 4
    encoder_gear_ratio             motor revolutions per joint revolution (encoder before a gear)
    differentiate_position         true: velocity = low-passed backward difference of the reading
    velocity_cutoff                Hz, the velocity estimator's first-order low-pass (0: none)
    force_measured                 true/false per joint: the channels the force sensor reads
    force_bias                     N or N m, on the measured channels
    force_noise_std                N or N m, the sensor's own noise, before its low-pass
    force_cutoff                   Hz, the force sensor's first-order low-pass (0: none)

``[noise]`` (``position_std``, ``velocity_std``, ``force_std``) is the Gaussian noise added
to the measurements, drawn as it always was.
"""
from __future__ import annotations

from lic_controller.parameters import ParameterError
from sensor_models import SensorParameterError, SensorParameters, encoder_resolution

JOINT_KINDS = ("prismatic", "revolute", "revolute")
"""The SCARA's joints in the order of ``X = [z1, θ2, θ3]``: encoder pulses per revolution
apply to the revolute ones."""

FMU_SEED_MAX = 2**31 - 1
"""The plant FMU's ``sensor_seed`` is an FMI Integer (32 bits)."""

DEFAULT_SENSORS = {
    "position_resolution": 0.0,
    "encoder_pulses_per_revolution": 0.0,
    "encoder_quadrature": 4,
    "encoder_gear_ratio": 1.0,
    "differentiate_position": False,
    "velocity_cutoff": 0.0,
    "force_measured": [True, False, False],
    "force_bias": 0.0,
    "force_noise_std": 0.0,
    "force_cutoff": 0.0,
}
"""The ``[sensors]`` section of the default scenario: every sensor model off."""

_FORCE_KEYS = ("force_bias", "force_noise_std", "force_cutoff")


def _per_joint(name: str, value, n: int) -> list:
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return [float(value)] * n
    if not isinstance(value, list) or len(value) != n or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        raise ParameterError(f"sensors.{name}", value,
                             f"a number or a list of {n} numbers (z1, θ2, θ3)")
    return [float(v) for v in value]


def _flags(name: str, value, n: int) -> list:
    if isinstance(value, bool):
        return [value] * n
    if not isinstance(value, list) or len(value) != n or not all(isinstance(v, bool) for v in value):
        raise ParameterError(f"sensors.{name}", value,
                             f"true/false or a list of {n} of them (z1, θ2, θ3)")
    return list(value)


def resolutions(section: dict, n: int = 3) -> list:
    """Encoder resolution per joint [m or rad per count] from ``[sensors]``.

    ``position_resolution``, except on the revolute joints with
    ``encoder_pulses_per_revolution > 0``: ``2π / (pulses · quadrature · gear_ratio)``
    (:func:`sensor_models.encoder_resolution`).
    """
    res = _per_joint("position_resolution", section["position_resolution"], n)
    pulses = _per_joint("encoder_pulses_per_revolution", section["encoder_pulses_per_revolution"], n)
    gear = _per_joint("encoder_gear_ratio", section["encoder_gear_ratio"], n)
    quad = section["encoder_quadrature"]
    if isinstance(quad, bool) or quad not in (1, 2, 4):
        raise ParameterError("sensors.encoder_quadrature", quad, "1, 2 or 4 (edges counted per pulse)")
    out = []
    for i, (r, p, g) in enumerate(zip(res, pulses, gear)):
        if p == 0.0:
            out.append(r)
            continue
        if JOINT_KINDS[i] != "revolute":
            raise ParameterError("sensors.encoder_pulses_per_revolution", pulses,
                                 f"0 on the {JOINT_KINDS[i]} joint {i + 1} (give its "
                                 f"position_resolution in m per count)")
        if r != 0.0:
            raise ParameterError("sensors.position_resolution", res,
                                 f"0 on joint {i + 1}, whose resolution is given by "
                                 f"encoder_pulses_per_revolution")
        try:
            out.append(encoder_resolution(p, int(quad), g))
        except SensorParameterError as exc:
            key = {"pulses_per_revolution": "encoder_pulses_per_revolution",
                   "gear_ratio": "encoder_gear_ratio"}.get(exc.name, exc.name)
            raise ParameterError(f"sensors.{key}", exc.value, exc.allowed) from None
    return out


def sensor_parameters(section: dict, noise: dict, step_size: float, n: int = 3) -> SensorParameters:
    """The sensor models' parameters of a scenario's ``[sensors]`` and ``[noise]`` sections.

    A number for ``force_bias``, ``force_noise_std`` or ``force_cutoff`` applies to the
    channels the force sensor reads (``force_measured``); the others pass ``F`` through.
    Raises :class:`ParameterError` naming the scenario key (``sensors.velocity_cutoff``,
    ``noise.force_std``) and its allowed range.
    """
    measured = _flags("force_measured", section["force_measured"], n)
    kw = {"position_resolution": resolutions(section, n),
          "differentiate_position": section["differentiate_position"],
          "velocity_cutoff": _per_joint("velocity_cutoff", section["velocity_cutoff"], n),
          "force_measured": measured}
    for key in _FORCE_KEYS:
        value = section[key]
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            value = [float(value) if m else 0.0 for m in measured]
        kw[key] = _per_joint(key, value, n)
    names = {k: f"sensors.{k}" for k in kw}
    for key in ("position_std", "velocity_std", "force_std"):
        kw[key] = noise.get(key, 0.0)
        names[key] = f"noise.{key}"
    try:
        params = SensorParameters(joints=n, **kw)
        params.check_step_size(step_size)
    except SensorParameterError as exc:
        raise ParameterError(names.get(exc.name, f"sensors.{exc.name}"), exc.value,
                             exc.allowed) from None
    return params


def plant_sensor_parameters(sensors: SensorParameters, seed: int, trial: int,
                            samples: int) -> dict:
    """The plant FMU's ``sensor_*`` parameters: the sensor models of trial ``trial``.

    Parameters
    ----------
    sensors : SensorParameters
    seed : int
        The scenario's seed, in [0, :data:`FMU_SEED_MAX`].
    trial : int
        Trial index (every trial has its own draws); -1: the plant FMU counts its own
        initialisations (for a host that resets it between trials).
    samples : int
        Samples per trial: the draws come in blocks of this many.
    """
    p = {"sensor_differentiate_position": sensors.differentiate_position,
         "sensor_seed": int(seed), "sensor_trial": int(trial), "sensor_samples": int(samples)}
    for name in ("position_resolution", "velocity_cutoff", "force_bias", "force_noise_std",
                 "force_cutoff", "position_std", "velocity_std", "force_std", "force_measured"):
        for i, value in enumerate(getattr(sensors, name)):
            p[f"sensor_{name}[{i + 1}]"] = value
    return p


__all__ = ["DEFAULT_SENSORS", "JOINT_KINDS", "FMU_SEED_MAX", "resolutions", "sensor_parameters",
           "plant_sensor_parameters"]
