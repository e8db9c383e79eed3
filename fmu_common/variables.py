"""Registering FMI variables of a pythonfmu slave from a compact table.

A variable is read and written through a getter and a setter, so that vector entries map
onto numpy arrays or lists held by the slave (``X[2]`` <-> ``self.X[1]``) and parameters map
onto plain attributes. Every variable carries a description and, where it has one, a unit.
"""
from __future__ import annotations

from pythonfmu import Boolean, Fmi2Causality, Fmi2Initial, Fmi2Variability, Integer, Real, String

# unit name -> exponents of the SI base units (kg, m, s, rad) used by the FMUs
UNIT_DEFINITIONS = {
    "m": {"m": 1},
    "rad": {"rad": 1},
    "m/s": {"m": 1, "s": -1},
    "rad/s": {"rad": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "rad/s2": {"rad": 1, "s": -2},
    "N": {"kg": 1, "m": 1, "s": -2},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "s": {"s": 1},
    "1/s": {"s": -1},
    "Hz": {"s": -1},
    "kg": {"kg": 1},
    "kg.m2": {"kg": 1, "m": 2},
    "N/m": {"kg": 1, "s": -2},
    "N.m/rad": {"kg": 1, "m": 2, "s": -2, "rad": -1},
    "N.s/m": {"kg": 1, "s": -1},
    "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1},
}

_CAUSALITY = {"parameter": Fmi2Causality.parameter, "input": Fmi2Causality.input,
              "output": Fmi2Causality.output, "local": Fmi2Causality.local}
_VARIABILITY = {"fixed": Fmi2Variability.fixed, "tunable": Fmi2Variability.tunable,
                "discrete": Fmi2Variability.discrete, "continuous": Fmi2Variability.continuous,
                "constant": Fmi2Variability.constant}


class VariableTable:
    """Registers the variables of one slave and remembers their units.

    Parameters
    ----------
    slave : pythonfmu.Fmi2Slave
        The slave whose ``register_variable`` is called.
    axes : sequence of str, optional
        The names of the task axes that ``{axis}`` in a vector's description gives
        (default :data:`AXES`, the SCARA's).
    """

    def __init__(self, slave, axes=None):
        self.slave = slave
        self.axes = tuple(AXES if axes is None else axes)
        self.units: dict[str, str] = {}  # variable name -> unit

    def real(self, name, getter, setter=None, *, causality, description, unit=None,
             variability=None, initial=None):
        """Register one Real variable."""
        causality_ = _CAUSALITY[causality]
        if variability is None:
            variability = "fixed" if causality == "parameter" else "continuous"
        if initial is None and causality == "output":
            initial = "exact"  # outputs have a start value: InitialUnknowns stays empty
        var = Real(name, causality=causality_, variability=_VARIABILITY[variability],
                   description=description, getter=getter, setter=setter,
                   initial=Fmi2Initial[initial] if initial else None)
        self.slave.register_variable(var)
        if unit:
            if unit not in UNIT_DEFINITIONS:
                raise KeyError(f"unit {unit!r} of {name!r} has no definition")
            self.units[name] = unit
        return var

    def real_vector(self, name, array_getter, *, causality, description, units,
                    variability=None, settable=None):
        """Register ``name[1] .. name[n]`` onto the entries of the sequence ``array_getter()``.

        ``units`` is one unit per entry (``None`` for a dimensionless entry);
        ``description`` may contain ``{i}`` (1-based index) and ``{axis}`` (the axis' name:
        z1, θ2, θ3 for the SCARA).
        """
        settable = causality in ("input", "parameter") if settable is None else settable
        for i, unit in enumerate(units):
            def get(i=i):
                return array_getter()[i]

            def set_(value, i=i):
                array_getter()[i] = value

            self.real(f"{name}[{i + 1}]", get, set_ if settable else None, causality=causality,
                      description=description.format(i=i + 1, axis=self.axes[i]), unit=unit,
                      variability=variability)

    def integer(self, name, getter, setter=None, *, causality, description, variability=None):
        causality_ = _CAUSALITY[causality]
        if variability is None:
            variability = "fixed" if causality == "parameter" else "discrete"
        initial = Fmi2Initial.exact if causality == "output" else None
        self.slave.register_variable(Integer(name, causality=causality_,
                                             variability=_VARIABILITY[variability],
                                             description=description, getter=getter,
                                             setter=setter, initial=initial))

    def boolean(self, name, getter, setter=None, *, causality, description, variability="fixed"):
        self.slave.register_variable(Boolean(name, causality=_CAUSALITY[causality],
                                             variability=_VARIABILITY[variability],
                                             description=description, getter=getter,
                                             setter=setter))

    def string(self, name, getter, setter=None, *, causality, description, variability="fixed"):
        self.slave.register_variable(String(name, causality=_CAUSALITY[causality],
                                            variability=_VARIABILITY[variability],
                                            description=description, getter=getter,
                                            setter=setter))


AXES = ("z1 (prismatic)", "theta2 (revolute)", "theta3 (revolute)")
