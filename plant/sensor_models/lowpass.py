"""The first-order low-pass of the velocity estimator and of the force sensor."""
from __future__ import annotations

import math


def lowpass_coefficient(cutoff_hz: float, step_size: float) -> float:
    """``c = 1 - exp(-2π f_c h)`` of ``y[j] = y[j-1] + c (u[j] - y[j-1])``.

    The exact sampling of ``ẏ = 2π f_c (u - y)`` with the input held over each sample of
    ``h`` [s] (unit gain at DC, pole ``exp(-2π f_c h)``); ``f_c = 0`` gives ``c = 1``, the
    input itself.
    """
    if cutoff_hz <= 0.0:
        return 1.0
    return -math.expm1(-2.0 * math.pi * cutoff_hz * step_size)


__all__ = ["lowpass_coefficient"]
