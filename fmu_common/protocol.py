"""What the slaves tell the FMI layer that runs them, beyond pythonfmu's own protocol.

The FMUs run under the project's native FMI layer (``fmu_loader``; a C library that calls
the slave's methods) or, when they were built without a C compiler, under pythonfmu's own
C++ library. Both read a method's result the same way for ``True``/``None`` (fmi2OK) and
for ``do_step``'s ``False`` (fmi2Discard). This module adds what only the native layer
understands, so that it degrades to pythonfmu's behaviour:

* :data:`ERROR` -- a result that is falsy (pythonfmu: ``do_step`` answers fmi2Discard, other
  methods fmi2OK) and carries ``fmi2_status = 3`` (native layer: fmi2Error);
* :func:`log_text` -- pythonfmu hands a logged message to the host's logger as its printf
  *format*, so a ``%`` in it (a file name, say) must be written ``%%`` or the host reads
  arguments that are not there; the native layer passes the text as an argument
  (``slave.log_verbatim`` is true), so nothing is escaped there;
* :func:`samples_in_step` -- a communication step must be a whole number of samples of the
  FMU's grid (both FMUs step several samples per ``doStep`` with the inputs held);
* :class:`Status` and :class:`DefaultExperiment` -- what pythonfmu (FMI 2) and pythonfmu3
  (FMI 3) both read, so that the slaves' mapping code is written once for both.

FMI 3's ``logMessage`` takes the text as an argument, never as a printf format: a slave of
an FMI 3 framework says ``printf_logger = False`` and :func:`log_text` escapes nothing.
"""
from __future__ import annotations

from dataclasses import dataclass
import enum
import math


class Status(enum.IntEnum):
    """A logged message's status: the numbers (and names) of ``fmi2Status`` and ``fmi3Status``
    alike, which pythonfmu and pythonfmu3 both take (``log(msg, Status.error)``)."""

    ok = 0
    warning = 1
    discard = 2
    error = 3
    fatal = 4


@dataclass(frozen=True)
class DefaultExperiment:
    """The ``<DefaultExperiment>`` of a slave class (pythonfmu and pythonfmu3 read these
    attributes)."""

    start_time: float | None = None
    stop_time: float | None = None
    step_size: float | None = None
    tolerance: float | None = None

STEP_TOLERANCE = 0.5e-9
"""s per sample: half the resolution of an integer-nanosecond clock (libcosim rounds
``h = 1/244 s`` to 4 098 361 ns)."""


class StatusResult:
    """A falsy method result that the native FMI layer reads as the FMI status ``status``."""

    __slots__ = ("fmi2_status",)

    def __init__(self, status: int):
        self.fmi2_status = int(status)

    def __bool__(self) -> bool:
        return False

    def __repr__(self) -> str:
        return f"StatusResult({self.fmi2_status})"


ERROR = StatusResult(3)
"""Return this from a slave method for fmi2Error (after logging why)."""


def log_text(slave, message) -> str:
    """``message`` as the host's logger must receive it from ``slave`` (see the module doc)."""
    text = str(message)
    if getattr(slave, "log_verbatim", False) or not getattr(slave, "printf_logger", True):
        return text
    return text.replace("%", "%%")


def samples_in_step(step_size: float, sample_period: float) -> int | None:
    """How many samples of ``sample_period`` the communication step ``step_size`` is.

    Parameters
    ----------
    step_size : float
        ``communicationStepSize`` of ``fmi2DoStep`` [s].
    sample_period : float
        The FMU's grid ``h`` [s], > 0.

    Returns
    -------
    int or None
        ``k >= 1`` when ``|step_size - k h| <= k * STEP_TOLERANCE``, else ``None``.
    """
    if abs(step_size - sample_period) <= STEP_TOLERANCE:
        return 1
    if not (math.isfinite(step_size) and step_size > 0.0):
        return None
    k = round(step_size / sample_period)
    if k >= 1 and abs(step_size - k * sample_period) <= k * STEP_TOLERANCE:
        return k
    return None


def step_refusal(step_size: float, sample_period: float, parameter: str = "step_size") -> str:
    """The message for a communication step that is not a whole number of samples."""
    k = step_size / sample_period
    lower, upper = max(1, math.floor(k)), max(1, math.floor(k)) + 1
    return (f"doStep: the communication step {step_size!r} s is not a whole multiple of the "
            f"parameter {parameter} = {sample_period!r} s (it is {k:.6g} samples); use a "
            f"communication step of k * {parameter}, e.g. {lower * sample_period!r} or "
            f"{upper * sample_period!r} s (fmpy: --output-interval), or set {parameter}")
