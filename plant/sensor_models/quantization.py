"""Encoder quantisation: the reading of an incremental encoder in joint units."""
from __future__ import annotations

import math


def quantize(value: float, resolution: float) -> float:
    """``value`` rounded to the nearest multiple of ``resolution`` (0: ``value`` itself).

    ``floor(value / r + 1/2) · r``: the count nearest to the position, times the resolution
    [m or rad]; the error is uniform in ``[-r/2, r/2)`` (standard deviation ``r/√12``).
    A value that is not finite is returned as it is (the controller refuses it).
    """
    if resolution <= 0.0 or not math.isfinite(value):
        return value
    return math.floor(value / resolution + 0.5) * resolution


__all__ = ["quantize"]
