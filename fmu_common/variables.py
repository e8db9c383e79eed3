"""Registering FMI variables of a slave from a compact table, once for FMI 2 and FMI 3.

A variable is read and written through a getter and a setter, so that vector entries map
onto numpy arrays or lists held by the slave and parameters map onto plain attributes. Every
variable carries a description and, where it has one, a unit. The slaves' mapping code
calls :class:`VariableTable` the same way for both FMI versions; ``VariableTable(slave)`` is
the table of the slave's framework, which registers what that version needs:

* FMI 2 (pythonfmu, :class:`fmu_common.fmi2.VariableTable2`): a vector is ``name[1] ..
  name[n]``, one ``Real`` each (``X[2]`` <-> ``self.X[1]``), with its own unit;
* FMI 3 (pythonfmu3, :class:`fmu_common.fmi3.VariableTable3`): a vector is one ``Float64``
  array of dimension ``n``; integers are ``Int32`` (a structural parameter ``UInt64``), the
  independent variable ``time`` comes first, and ``real_array`` registers arrays of any
  shape (FMI 3 only: a slave asks for them when ``table.fmi_version >= 3``).

Each FMU carries only its version's module (``lic.build``), so neither imports the other's
framework.
"""
from __future__ import annotations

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


def is_fmi3_slave(slave) -> bool:
    """Is ``slave`` a pythonfmu3 (FMI 3) slave?"""
    return any(c.__name__ == "Fmi3SlaveBase" for c in type(slave).__mro__)


class VariableTable:
    """Registers the variables of one slave and remembers their units.

    ``VariableTable(slave)`` is a :class:`fmu_common.fmi2.VariableTable2` for a pythonfmu
    (FMI 2) slave and a :class:`fmu_common.fmi3.VariableTable3` for a pythonfmu3 (FMI 3)
    one; both have the methods below.

    * ``real(name, getter, setter=None, *, causality, description, unit=None,
      variability=None, initial=None)`` -- one real scalar;
    * ``real_vector(name, array_getter, *, causality, description, units, variability=None,
      settable=None)`` -- a vector onto the entries of the sequence ``array_getter()``;
      ``units`` is one unit per entry (``None``: dimensionless), ``description`` may contain
      ``{i}`` (1-based index) and ``{axis}`` (the axis' name, :attr:`axes`);
    * ``integer(name, getter, setter=None, *, causality, description, variability=None,
      structural=False)``, ``boolean(...)``, ``string(...)``;
    * ``boolean_vector(name, array_getter, n, *, causality, description,
      array_text=None)`` -- ``n`` Booleans
      onto the entries of the list ``array_getter()`` (FMI 2: ``name[1] .. name[n]``; FMI 3:
      one ``Boolean`` array);
    * ``fast_access(outputs, inputs)`` -- the step's get/set of vector variables without
      the framework's per-variable dispatch (vector name -> the slave's attribute);
    * FMI 3 only: ``real_array(name, getter, setter=None, *, causality, description, shape,
      unit=None, initial=None, in_state=True)``.

    Parameters
    ----------
    slave : pythonfmu.Fmi2Slave or pythonfmu3.Fmi3SlaveBase
        The slave whose ``register_variable`` is called.
    axes : sequence of str, optional
        The names of the task axes that ``{axis}`` in a vector's description gives
        (default :data:`AXES`, the SCARA's).
    """

    fmi_version: int

    def __new__(cls, slave, axes=None):
        if cls is VariableTable:
            if is_fmi3_slave(slave):
                from .fmi3 import VariableTable3 as cls
            else:
                from .fmi2 import VariableTable2 as cls
        return super().__new__(cls)

    def __init__(self, slave, axes=None):
        self.slave = slave
        self.axes = tuple(AXES if axes is None else axes)
        self.units: dict[str, str] = {}  # variable name -> unit


AXES = ("z1 (prismatic)", "theta2 (revolute)", "theta3 (revolute)")
