"""The proposed scenario keys of issue 16, read into the cores (a prototype for lic.scenario).

* ``[sensors]`` -> :class:`sensor_models.SensorParameters` (:func:`sensors_from_section`);
  the ``[noise]`` section's ``position_std``, ``velocity_std``, ``force_std`` go into the same
  object;
* ``controller.q_cutoff`` (a number or one per joint, Hz) and ``controller.q_order``
  -> :class:`lic_controller.parameters.LearningGains`.

Keys of ``[sensors]`` (all optional, all off by default)::

    position_resolution            m or rad per count, per joint (0 = exact)
    encoder_pulses_per_revolution  per joint, revolute joints (0 = use position_resolution)
    encoder_quadrature             1, 2 or 4 edges counted per pulse (default 4)
    encoder_gear_ratio             per joint, motor turns per joint turn (default 1)
    differentiate_position         true: velocity = low-passed backward difference of X_m
    velocity_cutoff                Hz, per joint (0 = the raw difference)
    force_bias, force_noise_std    N, on the measured force channels (default f1 only)
    force_cutoff                   Hz (0 = no filter)
    force_measured                 true/false per joint
"""
from __future__ import annotations

import tomllib

import numpy as np

from sensor_models import SensorParameterError, SensorParameters, encoder_resolution

SENSOR_KEYS = ("position_resolution", "encoder_pulses_per_revolution", "encoder_quadrature",
               "encoder_gear_ratio", "differentiate_position", "velocity_cutoff", "force_bias",
               "force_noise_std", "force_cutoff", "force_measured")


def _per_joint(name, value, n):
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return [float(value)] * n
    if not isinstance(value, list) or len(value) != n:
        raise SensorParameterError(f"sensors.{name}", value, f"a number or a list of {n}")
    return value


def sensors_from_section(section: dict, noise: dict | None = None, joints: int = 3) -> SensorParameters:
    """``[sensors]`` (and ``[noise]``) of a scenario as :class:`SensorParameters`."""
    unknown = set(section) - set(SENSOR_KEYS)
    if unknown:
        raise SensorParameterError(f"sensors.{sorted(unknown)[0]}", section[sorted(unknown)[0]],
                                   "one of " + ", ".join(SENSOR_KEYS))
    res = _per_joint("position_resolution", section.get("position_resolution", 0.0), joints)
    pulses = _per_joint("encoder_pulses_per_revolution", section.get("encoder_pulses_per_revolution", 0.0), joints)
    gear = _per_joint("encoder_gear_ratio", section.get("encoder_gear_ratio", 1.0), joints)
    quad = section.get("encoder_quadrature", 4)
    resolution = [encoder_resolution(p, quad, g) if p > 0 else r for r, p, g in zip(res, pulses, gear)]
    kw = {k: section[k] for k in ("differentiate_position", "velocity_cutoff", "force_bias",
                                   "force_noise_std", "force_cutoff", "force_measured") if k in section}
    measured = kw.get("force_measured")
    for k in ("force_bias", "force_noise_std", "force_cutoff"):
        if k in kw and isinstance(kw[k], (int, float)) and not isinstance(kw[k], bool):
            mask = measured if isinstance(measured, list) else [True] + [False] * (joints - 1)
            kw[k] = [float(kw[k]) if m else 0.0 for m in mask]
    noise = noise or {}
    return SensorParameters(joints=joints, position_resolution=resolution, **kw,
                            **{k: noise.get(k, 0.0) for k in ("position_std", "velocity_std", "force_std")})


def read_scenario_file(path: str) -> dict:
    with open(path, "rb") as fh:
        return tomllib.load(fh)


def paper_hardware(path: str = None):
    """``(SensorParameters, q_cutoff, q_order)`` of examples/paper-hardware.toml."""
    import os
    path = path or os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                                "examples", "paper-hardware.toml")
    doc = read_scenario_file(path)
    c = doc.get("controller", {})
    q = c.get("q_cutoff", 0.0)
    q = [float(q)] * 3 if isinstance(q, (int, float)) else [float(v) for v in q]
    return sensors_from_section(doc.get("sensors", {}), doc.get("noise")), q, int(c.get("q_order", 2))


if __name__ == "__main__":
    from hardware import DEFAULT_Q, GEAR_RATIO, hardware_sensors
    sens, q, order = paper_hardware()
    assert sens == hardware_sensors(gear_ratio=GEAR_RATIO), (sens, hardware_sensors(gear_ratio=GEAR_RATIO))
    assert (q, order) == tuple(DEFAULT_Q)
    print("examples/paper-hardware.toml == research/hardware.py:", sens.record(), q, order)
