"""Sensor models of a robot's joints: what the controller measures of the plant; numpy only.

A real robot does not hand the controller its exact state. Its encoders quantise the joint
positions, its velocity is estimated by differencing the encoder reading and filtering it,
and its force sensor is noisy, biased and low-pass filtered. This package models that chain
per joint, seeded per trial, for any plant core that has joint positions, velocities and
contact forces on a sample grid (the SCARA plant FMU, a URDF robot plant, the master's
in-process engine); with every part off the measured signals are the true ones, bit for bit.

* :mod:`sensor_models.parameters` -- the sensor parameters with units and their validation,
  encoder resolutions from pulses per revolution
* :mod:`sensor_models.quantization` -- encoder quantisation
* :mod:`sensor_models.lowpass`      -- the first-order low-pass of the velocity estimator and
  the force sensor
* :mod:`sensor_models.draws`        -- the seeded random draws of one trial
* :mod:`sensor_models.model`        -- the measurement chain of one trial, sample by sample
"""
from .parameters import SensorParameters, SensorParameterError, encoder_resolution, seiko_tt3000
from .model import SensorModel

__all__ = ["SensorParameters", "SensorParameterError", "encoder_resolution", "seiko_tt3000",
           "SensorModel"]
