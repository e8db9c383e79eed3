"""Parameters of the SCARA plant and its environment.

The paper gives the structure of the dynamics (29)-(30) but not the SEIKO TT3000's masses,
lengths, friction or the environment's stiffness. The defaults below are documented choices:

* the links are point masses at the link ends (the structure of (29)-(30));
* ``m1 + m2 + m3 = 4 kg`` is the mass moved by the prismatic z axis; with it the paper's
  z gains (``k1 = 100, β = 1.5, α = 1``) learn monotonically (``lic analyze`` shows it;
  a z axis heavier than about 6 kg does not, see the README);
* ``a2 = 0.35 m``, ``a3 = 0.30 m`` (a desktop SCARA's reach);
* viscous friction ``[10 N s/m, 0.5, 0.2 N m s/rad]`` and Coulomb friction ``[4 N, 0.4, 0.2 N m]``
  (smoothed with ``tanh(v / 0.02)``): what a feedback-only first trial suffers and learning removes;
* the environment (6) is a compliant plane under the tool, ``K_s = 5000 N/m`` with its
  surface at ``X_s = -0.02 m``: the tool touches it half-way down the 45 mm stroke of (33)
  and presses it with some 20 N, like the paper's Fig. 11.
"""
from __future__ import annotations

from dataclasses import dataclass
import math

from .integrators import METHODS


class ParameterError(ValueError):
    """A plant or environment parameter is out of its allowed range."""

    def __init__(self, name: str, value, allowed: str):
        self.name, self.value, self.allowed = name, value, allowed
        super().__init__(f"parameter {name!r} = {value!r} is invalid; allowed: {allowed}")


def _finite(name, value, low=None, high=None, low_open=False):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ParameterError(name, value, "a finite number" + _range(low, high, low_open))
    value = float(value)
    if low is not None and (value < low or (low_open and value == low)):
        raise ParameterError(name, value, "a number" + _range(low, high, low_open))
    if high is not None and value > high:
        raise ParameterError(name, value, "a number" + _range(low, high, low_open))
    return value


def _range(low, high, low_open):
    if low is None and high is None:
        return ""
    lo = "(" if low_open else "["
    return f" in {lo}{low:g}, {'inf' if high is None else format(high, 'g')}" + ("]" if high is not None else ")")


@dataclass(frozen=True)
class ScaraParameters:
    """Rigid-body and friction parameters of the SCARA (29)-(30).

    Parameters
    ----------
    m1, m2, m3 : float
        Masses of links one (z carriage), two and three [kg], > 0.
    a2, a3 : float
        Lengths of links two and three [m], > 0.
    gravity : float
        Gravitational acceleration along -z [m/s^2], >= 0.
    viscous_friction : tuple of 3 float
        Viscous friction per joint [N s/m, N m s/rad], >= 0.
    coulomb_friction : tuple of 3 float
        Coulomb friction level per joint [N, N m], >= 0.
    coulomb_velocity : float
        Velocity scale of the smooth Coulomb model ``F_c tanh(v / v_c)`` [m/s, rad/s], > 0.
    substeps : int
        Integration sub-steps per sample (the fewest, with a ``tolerance``), in [1, 10000].
    integrator : str
        The explicit Runge-Kutta method of each sub-step, a key of
        :data:`scara_plant.integrators.METHODS` (``docs/plant-integrator.md`` measures them).
    tolerance : float
        Local error tolerance of a sub-step [m, rad], >= 0: while the method's embedded error
        estimate of a position, or of ``h`` times a velocity, is larger in some sub-step,
        the sample is taken again with twice the sub-steps (``substeps`` is the fewest).
        0 = always ``substeps``. Only for a method with an error estimate (``dop853``).
    """

    m1: float = 1.5
    m2: float = 1.5
    m3: float = 1.0
    a2: float = 0.35
    a3: float = 0.30
    gravity: float = 9.81
    viscous_friction: tuple = (10.0, 0.5, 0.2)
    coulomb_friction: tuple = (4.0, 0.4, 0.2)
    coulomb_velocity: float = 0.02
    substeps: int = 1
    integrator: str = "dop853"
    tolerance: float = 1e-11

    def __post_init__(self):
        for name in ("m1", "m2", "m3", "a2", "a3"):
            object.__setattr__(self, name, _finite(f"robot.{name}", getattr(self, name), 0.0, None, True))
        object.__setattr__(self, "gravity", _finite("robot.gravity", self.gravity, 0.0, 100.0))
        for name in ("viscous_friction", "coulomb_friction"):
            value = getattr(self, name)
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                value = (value,) * 3
            if not isinstance(value, (tuple, list)) or len(value) != 3:
                raise ParameterError(f"robot.{name}", value, "a number or 3 numbers, each >= 0")
            object.__setattr__(self, name, tuple(_finite(f"robot.{name}", v, 0.0) for v in value))
        object.__setattr__(self, "coulomb_velocity",
                           _finite("robot.coulomb_velocity", self.coulomb_velocity, 0.0, None, True))
        s = self.substeps
        if isinstance(s, bool) or not isinstance(s, int) or not (1 <= s <= 10000):
            raise ParameterError("robot.substeps", s, "an integer in [1, 10000]")
        if self.integrator not in METHODS:
            raise ParameterError("robot.integrator", self.integrator,
                                 "one of " + ", ".join(repr(m) for m in METHODS))
        object.__setattr__(self, "tolerance", _finite("robot.tolerance", self.tolerance, 0.0, 1.0))
        if self.tolerance > 0.0 and not METHODS[self.integrator].error:
            raise ParameterError("robot.tolerance", self.tolerance,
                                 f"0 with integrator {self.integrator!r} (no error estimate); "
                                 "a tolerance needs one of "
                                 + ", ".join(repr(m) for m, t in METHODS.items() if t.error))

    @property
    def z_mass(self) -> float:
        """``m11 = m1 + m2 + m3``, the mass moved by the prismatic axis [kg]."""
        return self.m1 + self.m2 + self.m3


@dataclass(frozen=True)
class EnvironmentParameters:
    """The environment (6): a one-sided compliant plane on the z axis.

    ``F = [K_s (X_s - z1), 0, 0]`` while ``z1 < X_s`` (the tool is below the surface), else 0.
    The controller does not know these values.

    Parameters
    ----------
    contact_stiffness : float
        ``K_s`` [N/m], >= 0 (0 removes the plane).
    contact_height : float
        ``X_s``, height of the undeformed surface [m].
    contact_damping : float
        Optional damping of the surface while in contact [N s/m], >= 0 (the paper: 0).
    """

    contact_stiffness: float = 5000.0
    contact_height: float = -0.02
    contact_damping: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "contact_stiffness",
                           _finite("environment.contact_stiffness", self.contact_stiffness, 0.0, 1e9))
        object.__setattr__(self, "contact_height",
                           _finite("environment.contact_height", self.contact_height, -10.0, 10.0))
        object.__setattr__(self, "contact_damping",
                           _finite("environment.contact_damping", self.contact_damping, 0.0, 1e7))
