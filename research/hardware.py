"""The sensors of examples/paper-hardware.toml: the paper's encoders and a plausible force sensor.

* encoders (Section IV-A): 0.01044 mm per count on z; 600 and 800 pulses per revolution on
  θ2, θ3 counted in quadrature, on the motor side of a 1:50 reduction (:data:`GEAR_RATIO`;
  the paper gives none): 52 and 39 µrad per count. ``gear_ratio=1`` reads them as joint-side
  encoders (2.62 and 1.96 mrad per count), with which the position loops limit-cycle between
  counts;
* velocity: backward difference of the encoder reading through a first-order low-pass
  (the paper's "differentiator");
* force: a strain-gauge sensor (the paper's is made by Lord) on the z axis with 0.5 N bias,
  0.2 N noise and a 50 Hz first-order low-pass.

``research/scenario_keys.py`` checks that examples/paper-hardware.toml says the same.
"""
from sensor_models import SensorParameters, seiko_tt3000

VELOCITY_CUTOFF_HZ = 20.0
FORCE = dict(force_bias=0.5, force_noise_std=0.2, force_cutoff=50.0)


def hardware_sensors(velocity_cutoff=VELOCITY_CUTOFF_HZ, quadrature=4, gear_ratio=1.0, **force):
    f = dict(FORCE)
    f.update(force)
    return SensorParameters(position_resolution=seiko_tt3000(quadrature, gear_ratio),
                            differentiate_position=True, velocity_cutoff=velocity_cutoff,
                            force_bias=[f["force_bias"], 0.0, 0.0],
                            force_noise_std=[f["force_noise_std"], 0.0, 0.0],
                            force_cutoff=[f["force_cutoff"], 0.0, 0.0])

GEAR_RATIO = 50.0
"""Motor revolutions per joint revolution assumed for the θ encoders (not in the paper)."""

DEFAULT_Q = ([5.0, 1.0, 1.0], 1)
"""``q_cutoff`` [Hz] for (z1, θ2, θ3) and ``q_order`` of examples/paper-hardware.toml."""
