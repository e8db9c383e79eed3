"""The FMI 2.0 side of the slaves' plumbing (pythonfmu): only FMI 2 FMUs import this module.

* :class:`VariableTable2` -- what :class:`fmu_common.VariableTable` is for an FMI 2 slave: a
  vector is ``name[1] .. name[n]``, one ``Real`` each, with its own unit;
* :class:`Fmi2Adapter` -- the mixin an FMI 2 slave class puts first
  (``class X(Fmi2Adapter, Mapping, Fmi2Slave)``): the step's ``fmi2GetReal``/``fmi2SetReal``
  of vector entries served directly (:mod:`fmu_common.hot_path`), and the units added to
  the ``modelDescription.xml`` pythonfmu writes (it writes none).
"""
from __future__ import annotations

from pythonfmu import Boolean, Fmi2Causality, Fmi2Initial, Fmi2Variability, Integer, Real, String

from . import hot_path
from .model_description import add_unit_definitions
from .variables import AXES, UNIT_DEFINITIONS, VariableTable

_CAUSALITY = {"parameter": Fmi2Causality.parameter, "input": Fmi2Causality.input,
              "output": Fmi2Causality.output, "local": Fmi2Causality.local}
_VARIABILITY = {"fixed": Fmi2Variability.fixed, "tunable": Fmi2Variability.tunable,
                "discrete": Fmi2Variability.discrete, "continuous": Fmi2Variability.continuous,
                "constant": Fmi2Variability.constant}


class VariableTable2(VariableTable):
    """:class:`fmu_common.VariableTable` of a pythonfmu slave: a vector is ``name[1] ..
    name[n]``, one ``Real`` each (``X[2]`` <-> ``self.X[1]``), with its own unit.

    Parameters
    ----------
    slave : pythonfmu.Fmi2Slave
        The slave whose ``register_variable`` is called.
    """

    fmi_version = 2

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
        ``description`` may contain ``{i}`` (1-based index) and ``{axis}`` (the axis' name, ``self.axes``).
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

    def fast_access(self, outputs: dict, inputs: dict) -> None:
        """The index of :mod:`fmu_common.hot_path`'s ``get_real``/``set_real`` (value
        reference -> ``(attribute, entry)``)."""
        self.slave._real_read, self.slave._real_write = hot_path.vector_index(
            self.slave, outputs=outputs, inputs=inputs)

    def integer(self, name, getter, setter=None, *, causality, description, variability=None,
                structural=False):
        """Register one Integer (a ``structural`` parameter is an ordinary fixed one in FMI 2)."""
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

    def boolean_vector(self, name, array_getter, n, *, causality, description,
                       variability="fixed", array_text=None):
        """Register ``name[1] .. name[n]``, one ``Boolean`` each, onto the entries of the list
        ``array_getter()`` (``description`` may contain ``{i}`` and ``{axis}``;
        ``array_text`` is the FMI 3 array's description)."""
        settable = causality in ("input", "parameter")
        for i in range(n):
            def get(i=i):
                return array_getter()[i]

            def set_(value, i=i):
                array_getter()[i] = bool(value)

            self.boolean(f"{name}[{i + 1}]", get, set_ if settable else None, causality=causality,
                         description=description.format(i=i + 1, axis=self.axes[i]),
                         variability=variability)

    def string(self, name, getter, setter=None, *, causality, description, variability="fixed"):
        self.slave.register_variable(String(name, causality=_CAUSALITY[causality],
                                            variability=_VARIABILITY[variability],
                                            description=description, getter=getter,
                                            setter=setter))


class Fmi2Adapter:
    """The FMI 2 mixin of a slave class (see the module docstring)."""

    fmi_version = 2
    printf_logger = True  # pythonfmu's own binary hands a message to the logger as its format

    # the step's getReal/setReal without pythonfmu's per-variable dispatch (same values)
    get_real = hot_path.get_real
    set_real = hot_path.set_real

    def to_xml(self, model_options=dict()):
        return add_unit_definitions(super().to_xml(model_options), self._variables.units)
