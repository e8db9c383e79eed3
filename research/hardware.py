"""The sensors of examples/paper-hardware.toml: the paper's encoders and a plausible force sensor.

* encoders (Section IV-A): 0.01044 mm per count on z; 600 and 800 pulses per revolution on
  θ2, θ3, read as joint-side encoders counted in quadrature (2400 and 3200 counts per turn:
  2.62 and 1.96 mrad per count);
* velocity: backward difference of the encoder reading through a first-order low-pass
  (the paper's "differentiator");
* force: a strain-gauge sensor (the paper's is made by Lord) on the z axis with 0.5 N bias,
  0.2 N noise and a 50 Hz first-order low-pass.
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
