"""The seeded random draws of one trial.

Every trial has its own draws, from ``numpy.random.default_rng([seed, trial, stream])``:

* stream 7919: the ``[noise]`` section, ``standard_normal((3, N, n))`` for position,
  velocity and force -- the draw the masters made before the sensor models existed, so a
  scenario with only ``[noise]`` measures exactly what it measured then;
* stream 7937: the force sensor's own noise, ``standard_normal((N, n))``.

A draw is made only when its standard deviations are not all zero. A run longer than ``N``
samples draws further blocks of ``N`` from ``[seed, trial, stream, block]``.
"""
from __future__ import annotations

import numpy as np

NOISE_STREAM = 7919
FORCE_SENSOR_STREAM = 7937


def _rng(seed: int, trial: int, stream: int, block: int):
    key = [seed, trial, stream] if block == 0 else [seed, trial, stream, block]
    return np.random.default_rng(key)


def additive_noise(seed: int, trial: int, samples: int, joints: int, block: int = 0):
    """``(n_p, n_v, n_f)`` of samples ``block·N .. (block+1)·N - 1``, each (N, n), standard normal."""
    draw = _rng(seed, trial, NOISE_STREAM, block).standard_normal((3, samples, joints))
    return draw[0], draw[1], draw[2]


def force_sensor_noise(seed: int, trial: int, samples: int, joints: int, block: int = 0) -> np.ndarray:
    """``n_s`` of samples ``block·N .. (block+1)·N - 1``, shape (N, n), standard normal."""
    return _rng(seed, trial, FORCE_SENSOR_STREAM, block).standard_normal((samples, joints))


__all__ = ["NOISE_STREAM", "FORCE_SENSOR_STREAM", "additive_noise", "force_sensor_noise"]
