"""Parameters of the learning impedance controller and their validation.

Symbols are the paper's (Cheah & Wang):

* target impedance (7): ``M_m, C_m, K_m`` -- positive definite diagonal matrices, stored as
  their diagonals (shape ``(n,)``);
* gains (22), per joint (the experiment (35) uses different values per joint):
  ``k1 > 0``, ``a > 0``, ``alpha > 0``, ``beta`` in ``(0, 2)``; with them
  ``K_p = a k1``, ``K_v = K_y = k1``;
* the trial's sample grid: sample period ``h`` [s] and number of samples ``N``;
* the learning lead in samples (see :mod:`lic_controller.learning`) and the optional
  Q-filter of the update (``q_cutoff`` [Hz] per joint, ``q_order``; see
  :mod:`lic_controller.qfilter`).

Every check raises :class:`ParameterError`, whose message names the parameter, the value
and the allowed range.
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np


class ParameterError(ValueError):
    """A parameter is outside the range the paper's assumptions allow."""

    def __init__(self, name: str, value, allowed: str):
        self.name = name
        self.value = value
        self.allowed = allowed
        super().__init__(f"parameter {name!r} = {value!r} is invalid; allowed: {allowed}")


def as_vector(name: str, value, n: int) -> np.ndarray:
    """Return ``value`` as a float vector of length ``n`` (a scalar is broadcast).

    Raises :class:`ParameterError` for a wrong length, a non-number or a non-finite entry.
    """
    if _has_text_or_bool(value):
        raise ParameterError(name, value, f"a number or a list of {n} numbers (not text or true/false)")
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(name, value, f"a number or a list of {n} numbers") from None
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ParameterError(name, value, f"a number or a list of {n} numbers")
    if not np.all(np.isfinite(arr)):
        raise ParameterError(name, value, "finite numbers")
    return arr


def _has_text_or_bool(value) -> bool:
    """True if ``value`` (a scalar or a nested sequence) holds a string, bytes, bool or None.

    ``np.asarray(..., dtype=float)`` would silently turn ``"1.5"`` into 1.5 and ``True`` into 1.0.
    """
    if isinstance(value, (str, bytes, bool, np.bool_)) or value is None:
        return True
    if isinstance(value, (list, tuple)):
        return any(_has_text_or_bool(v) for v in value)
    return False


def require_nonnegative(name: str, value, n: int) -> np.ndarray:
    arr = as_vector(name, value, n)
    if np.any(arr < 0.0):
        raise ParameterError(name, _show(arr), "every entry >= 0 (0: off)")
    return arr


def require_positive(name: str, value, n: int) -> np.ndarray:
    arr = as_vector(name, value, n)
    if np.any(arr <= 0.0):
        raise ParameterError(name, _show(arr), "every entry > 0")
    return arr


def require_open_interval(name: str, value, n: int, low: float, high: float) -> np.ndarray:
    arr = as_vector(name, value, n)
    if np.any(arr <= low) or np.any(arr >= high):
        raise ParameterError(name, _show(arr), f"every entry in ({low:g}, {high:g})")
    return arr


def require_int(name: str, value, low: int, high: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        else:
            raise ParameterError(name, value, "an integer" + _range_text(low, high))
    value = int(value)
    if value < low or (high is not None and value > high):
        raise ParameterError(name, value, "an integer" + _range_text(low, high))
    return value


def _range_text(low, high) -> str:
    return f" >= {low}" if high is None else f" in [{low}, {high}]"


def _show(arr: np.ndarray):
    return [float(v) for v in arr]


@dataclass(frozen=True)
class TargetImpedance:
    """Target impedance (7): ``M_m (Ẍ_d-Ẍ) + C_m (Ẋ_d-Ẋ) + K_m (X_d-X) = -F``.

    Parameters
    ----------
    inertia : array_like, shape (n,)
        Diagonal of ``M_m`` [kg, or kg m^2 for a revolute joint], > 0.
    damping : array_like, shape (n,)
        Diagonal of ``C_m`` [N s/m, or N m s/rad], > 0.
    stiffness : array_like, shape (n,)
        Diagonal of ``K_m`` [N/m, or N m/rad], > 0.
    """

    inertia: np.ndarray
    damping: np.ndarray
    stiffness: np.ndarray

    def __post_init__(self):
        n = np.size(self.inertia)
        object.__setattr__(self, "inertia", require_positive("M_m", self.inertia, n))
        object.__setattr__(self, "damping", require_positive("C_m", self.damping, n))
        object.__setattr__(self, "stiffness", require_positive("K_m", self.stiffness, n))

    @property
    def n(self) -> int:
        return self.inertia.size


@dataclass(frozen=True)
class LearningGains:
    """Gains of (22), one value per joint, and the learning lead.

    Parameters
    ----------
    k1 : array_like, shape (n,)
        Feedback gain ``k1`` (``K_v = K_y = k1 I``), > 0.
    a : array_like, shape (n,)
        Position-error weight ``a`` in (15) (``K_p = a k1``), > 0.
    alpha : array_like, shape (n,)
        Compensator pole ``α`` of (16) [1/s], > 0.
    beta : array_like, shape (n,)
        Learning rate ``β`` of (14), in (0, 2).
    lead : int
        Samples by which the update (14) leads, ``m_{k+1}[j] = m_k[j] + β k1 z_k[j+lead]``, >= 0.
    q_cutoff : array_like, shape (n,)
        Cut-off of the Q-filter of the update, ``m_{k+1} = Q(m_k + β k1 z_k[· + lead])``
        [Hz], per joint; 0 (the default) = no Q-filter on that joint, the paper's (14)
        exactly. Below the Nyquist frequency ``1/(2h)`` (:func:`check_configuration`).
    q_order : int
        Butterworth order of one pass of the zero-phase Q-filter, in [1, 8].
    """

    k1: np.ndarray
    a: np.ndarray
    alpha: np.ndarray
    beta: np.ndarray
    lead: int = 1
    q_cutoff: np.ndarray = 0.0
    q_order: int = 2

    def __post_init__(self):
        n = np.size(self.k1)
        object.__setattr__(self, "k1", require_positive("k1", self.k1, n))
        object.__setattr__(self, "a", require_positive("a", self.a, n))
        object.__setattr__(self, "alpha", require_positive("alpha", self.alpha, n))
        object.__setattr__(self, "beta", require_open_interval("beta", self.beta, n, 0.0, 2.0))
        object.__setattr__(self, "lead", require_int("lead", self.lead, 0, 1000))
        q = as_vector("q_cutoff", self.q_cutoff, n)
        if np.any(q < 0.0):
            raise ParameterError("q_cutoff", _show(q), "every entry 0 (no Q-filter) or a "
                                 "cut-off > 0 Hz below the Nyquist frequency 1/(2h)")
        object.__setattr__(self, "q_cutoff", q)
        object.__setattr__(self, "q_order", require_int("q_order", self.q_order, 1, 8))

    @property
    def n(self) -> int:
        return self.k1.size

    @property
    def proportional(self) -> np.ndarray:
        """``K_p = a k1`` of (22)."""
        return self.a * self.k1

    @property
    def derivative(self) -> np.ndarray:
        """``K_v = K_y = k1`` of (22)."""
        return self.k1

    @property
    def learning_gain(self) -> np.ndarray:
        """``β K_v = β k1``, the gain of the update (14) (the paper's ``L`` of (35))."""
        return self.beta * self.k1

    @property
    def filters_update(self) -> bool:
        """Whether the update has a Q-filter on any joint."""
        return bool(np.any(self.q_cutoff > 0.0))

    def record(self) -> dict:
        """What a learned profile records of the law it was learned with (JSON-ready).

        ``k1, a, alpha, beta, lead``; with a Q-filter also ``q_cutoff`` and ``q_order``.
        Without one the record is exactly the one of the paper's update, so a profile
        learned without Q matches it whichever version of the controller wrote it.
        """
        out = {"k1": self.k1.tolist(), "a": self.a.tolist(), "alpha": self.alpha.tolist(),
               "beta": self.beta.tolist(), "lead": int(self.lead)}
        if self.filters_update:
            out["q_cutoff"] = self.q_cutoff.tolist()
            out["q_order"] = int(self.q_order)
        return out


@dataclass(frozen=True)
class TrialGrid:
    """The trial's sample grid: ``N`` samples of period ``h``; ``t_j = j h``, ``t_f = N h``."""

    step_size: float
    samples: int

    def __post_init__(self):
        h = self.step_size
        if isinstance(h, bool) or not isinstance(h, (int, float, np.floating)) or not math.isfinite(h) \
                or not (1e-6 <= h <= 1.0):
            raise ParameterError("step_size", h, "a number of seconds in [1e-06, 1]")
        object.__setattr__(self, "step_size", float(h))
        object.__setattr__(self, "samples", require_int("samples", self.samples, 2, 10_000_000))

    @property
    def duration(self) -> float:
        """``t_f = N h`` [s]."""
        return self.samples * self.step_size

    def times(self) -> np.ndarray:
        """Sample instants ``t_j = j h``, shape (N,)."""
        return np.arange(self.samples) * self.step_size


SAMPLE_RATE_HZ = 244.0
"""The experiment's sampling frequency ``f_s`` (Section IV-B)."""

TRIAL_SAMPLES = 3600
"""Samples per trial, ``t_f = 3600 / f_s``."""


@dataclass(frozen=True)
class SafetyLimits:
    """Optional limits that protect the robot and the learned profile, per joint.

    Parameters
    ----------
    torque_limit : array_like, shape (n,)
        ``|T_i| <= torque_limit_i`` [N, N m]: the output (13) is saturated to it and the
        learned feedforward (14) is clipped to it (a feedforward the actuator cannot apply
        would only wind up); ``0`` = no limit on that joint. >= 0.
    divergence_bound : array_like, shape (n,)
        A trial whose position error ``|e_i| = |X_d,i - X_i|`` exceeds this bound [m, rad]
        is stopped and not committed; ``0`` = no bound on that joint. >= 0.
    """

    torque_limit: np.ndarray
    divergence_bound: np.ndarray

    def __post_init__(self):
        n = np.size(self.torque_limit)
        object.__setattr__(self, "torque_limit",
                           require_nonnegative("torque_limit", self.torque_limit, n))
        object.__setattr__(self, "divergence_bound",
                           require_nonnegative("divergence_bound", self.divergence_bound, n))

    @classmethod
    def none(cls, n: int = 3) -> "SafetyLimits":
        """No torque limit, no divergence bound."""
        return cls(np.zeros(n), np.zeros(n))

    @property
    def n(self) -> int:
        return self.torque_limit.size

    @property
    def limits_torque(self) -> bool:
        return bool(np.any(self.torque_limit > 0.0))

    @property
    def bounds_error(self) -> bool:
        return bool(np.any(self.divergence_bound > 0.0))

    def torque_bounds(self) -> np.ndarray:
        """The limit per joint with ``inf`` for "no limit", shape (n,)."""
        return np.where(self.torque_limit > 0.0, self.torque_limit, np.inf)

    def error_bounds(self) -> np.ndarray:
        """The divergence bound per joint with ``inf`` for "no bound", shape (n,)."""
        return np.where(self.divergence_bound > 0.0, self.divergence_bound, np.inf)


def check_configuration(target: TargetImpedance, gains: LearningGains, grid: TrialGrid,
                        limits: SafetyLimits | None = None, joints: int | None = None) -> None:
    """Checks that span several parameter groups; raises :class:`ParameterError`.

    * every group has the same number of joints (``joints`` if given);
    * the lead of (14) is shorter than the trial: ``0 <= lead <= N - 1``;
    * the Q-filter's cut-off is below the Nyquist frequency: ``q_cutoff < 1/(2h)``.
    """
    n = target.n if joints is None else joints
    for name, size in (("M_m", target.n), ("k1", gains.n),
                       ("torque_limit", limits.n if limits is not None else n)):
        if size != n:
            raise ParameterError(name, f"{size} entries", f"{n} entries (one per joint)")
    if gains.lead >= grid.samples:
        raise ParameterError("lead", gains.lead, f"an integer in [0, {grid.samples - 1}] "
                                                 f"(shorter than the trial of {grid.samples} samples)")
    nyquist = 0.5 / grid.step_size
    if np.any(gains.q_cutoff >= nyquist):
        raise ParameterError("q_cutoff", _show(gains.q_cutoff),
                             f"every entry 0 (no Q-filter) or a cut-off in Hz in (0, {nyquist:g}) "
                             f"(below the Nyquist frequency 1/(2h) of h = {grid.step_size:g} s)")


def paper_target_impedance() -> TargetImpedance:
    """Target impedance (32), in the order ``X = [z1, θ2, θ3]``."""
    return TargetImpedance(inertia=[50.0, 40.0, 40.0], damping=[200.0, 200.0, 200.0],
                           stiffness=[800.0, 1000.0, 1000.0])


def paper_gains(lead: int = 1) -> LearningGains:
    """Gains (35) read per joint, in the order ``X = [z1, θ2, θ3]``.

    The paper prints ``K_p = diag[10, 10, 250]``, ``K_v = K_y = diag[12, 12, 100]``,
    ``L = diag[12, 12, 150]`` in the order (θ2, θ3, z1); the text gives joint one (z1)
    ``a = 250/100, α = 1, β = 1.5`` and joints two and three ``a = 10/12, α = 4, β = 1``.
    """
    return LearningGains(k1=[100.0, 12.0, 12.0], a=[250.0 / 100.0, 10.0 / 12.0, 10.0 / 12.0],
                         alpha=[1.0, 4.0, 4.0], beta=[1.5, 1.0, 1.0], lead=lead)


def paper_grid() -> TrialGrid:
    """``h = 1/244`` s, 3600 samples."""
    return TrialGrid(step_size=1.0 / SAMPLE_RATE_HZ, samples=TRIAL_SAMPLES)
