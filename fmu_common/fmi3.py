"""The FMI 3.0 side of the slaves' plumbing (pythonfmu3): only FMI 3 FMUs import this module.

* :class:`VariableTable3` -- what :class:`fmu_common.VariableTable` is for an FMI 3 slave:
  the independent variable ``time`` first (FMI 3 requires one), a vector as one ``Float64``
  array of dimension ``n`` (``X`` with three values instead of ``X[1]``, ``X[2]``, ``X[3]``),
  integers as ``Int32`` and a structural parameter as ``UInt64``, arrays whose dimension is
  a structural parameter (``m_profile[3][N]``), units with their ``UnitDefinitions``;
* :class:`Fmi3Adapter` -- the mixin an FMI 3 slave class puts first
  (``class X(Fmi3Adapter, Mapping, Fmi3Slave)``): it keeps the class's metadata (pythonfmu3
  sets them to ``None`` on every instance), the value of ``time``, and serves the step's
  ``fmi3GetFloat64``/``fmi3SetFloat64`` of vector variables directly (the arrays' entries
  in one request, without pythonfmu3's per-variable dispatch; same values).

FMI 3 gives an array one unit: a vector whose entries have different units (``X``: m, rad,
rad) has no ``unit`` attribute, and its description lists the entries' units.
"""
from __future__ import annotations

from pythonfmu3 import (Boolean, Dimension, Fmi3Causality, Fmi3Initial, Fmi3Variability, Float64,
                        Int32, String, UInt64)
from pythonfmu3.fmi3slave import Fmi3SlaveBase
from pythonfmu3.unit import Unit

from .variables import AXES, UNIT_DEFINITIONS, VariableTable

_CAUSALITY = {"parameter": Fmi3Causality.parameter, "input": Fmi3Causality.input,
              "output": Fmi3Causality.output, "local": Fmi3Causality.local,
              "independent": Fmi3Causality.independent,
              "structuralParameter": Fmi3Causality.structuralParameter}
_VARIABILITY = {"fixed": Fmi3Variability.fixed, "tunable": Fmi3Variability.tunable,
                "discrete": Fmi3Variability.discrete, "continuous": Fmi3Variability.continuous,
                "constant": Fmi3Variability.constant}
_INITIAL = {"exact": Fmi3Initial.exact, "approx": Fmi3Initial.approx,
            "calculated": Fmi3Initial.calculated}


def array_description(description: str, units, n: int, axes=AXES) -> str:
    """The description of a vector as one FMI 3 array, from its FMI 2 entry template
    (``{i}``: the entry's index, ``{axis}``: its axis; ``axes``: the axes' names)."""
    text = description.format(i="", axis="each axis")
    axes = ", ".join(axes[:n])
    distinct = {u for u in units}
    if len(distinct) > 1:
        text += f"; entries {axes} in {', '.join(u or '1' for u in units)}"
    else:
        text += f"; entries {axes}"
    return text


class VariableTable3(VariableTable):
    """:class:`fmu_common.VariableTable` of a pythonfmu3 slave (see the module docstring)."""

    fmi_version = 3

    def __init__(self, slave, axes=None):
        super().__init__(slave, axes)
        self._registered_units: set[str] = set()
        var = ExactFloat64("time", causality=Fmi3Causality.independent,
                      variability=Fmi3Variability.continuous,
                      description="the independent variable: time of the last communication point",
                      getter=lambda: slave.__dict__.get("_fmi_time", 0.0))
        slave.register_variable(var)
        self._add_unit("time", "s")
        var.unit = "s"

    def _add_unit(self, name, unit):
        if not unit:
            return None
        if unit not in UNIT_DEFINITIONS:
            raise KeyError(f"unit {unit!r} of {name!r} has no definition")
        self.units[name] = unit
        if unit not in self._registered_units:
            self.slave.register_units([Unit(unit, **UNIT_DEFINITIONS[unit])])
            self._registered_units.add(unit)
        return unit

    def _register(self, var, in_state=True):
        var.in_state = in_state
        setter = var.setter
        self.slave.register_variable(var)
        # pythonfmu3 gives a variable without a setter one of its own when the slave has an
        # attribute of its name (an output ``T``): outputs stay read-only
        var.setter = setter
        return var

    def real(self, name, getter, setter=None, *, causality, description, unit=None,
             variability=None, initial=None):
        """Register one ``Float64`` scalar."""
        if variability is None:
            variability = "fixed" if causality == "parameter" else "continuous"
        if initial is None and causality == "output":
            initial = "exact"
        return self._register(ExactFloat64(
            name, causality=_CAUSALITY[causality], variability=_VARIABILITY[variability],
            description=description, getter=getter, setter=setter,
            initial=_INITIAL[initial] if initial else None, unit=self._add_unit(name, unit)))

    def real_vector(self, name, array_getter, *, causality, description, units,
                    variability=None, settable=None):
        """Register ``name`` as one ``Float64`` array of ``len(units)`` entries, read from and
        written into the sequence ``array_getter()`` (in place)."""
        settable = causality in ("input", "parameter") if settable is None else settable
        n = len(units)
        if variability is None:
            variability = "fixed" if causality == "parameter" else "continuous"
        initial = "exact" if causality == "output" else None

        def get():
            return list(array_getter())

        def set_(values):
            array_getter()[:] = values

        unit = units[0] if len(set(units)) == 1 else None
        return self._register(ExactFloat64(
            name, causality=_CAUSALITY[causality], variability=_VARIABILITY[variability],
            description=array_description(description, units, n, self.axes), getter=get,
            setter=set_ if settable else None, initial=_INITIAL[initial] if initial else None,
            unit=self._add_unit(name, unit), dimensions=[Dimension(start=str(n))]))

    def real_array(self, name, getter, setter=None, *, causality, description, shape, unit=None,
                   initial=None, in_state=True):
        """Register ``name`` as a ``Float64`` array of ``shape``: each entry a fixed size or the
        name of a structural parameter (``(3, "samples")``); ``getter()`` gives the values
        flat in row-major order, ``setter(values)`` takes them so."""
        by_name = {v.name: v.value_reference for v in self.slave.vars.values()}
        dimensions = [Dimension(start=str(d)) if isinstance(d, int)
                      else Dimension(valueReference=str(by_name[d])) for d in shape]
        variability = "fixed" if causality == "parameter" else "continuous"
        if initial is None and causality == "output":
            initial = "exact"
        return self._register(ExactFloat64(
            name, causality=_CAUSALITY[causality], variability=_VARIABILITY[variability],
            description=description, getter=getter, setter=setter,
            initial=_INITIAL[initial] if initial else None, unit=self._add_unit(name, unit),
            dimensions=dimensions), in_state=in_state)

    def fast_access(self, outputs: dict, inputs: dict) -> None:
        """The index of :meth:`Fmi3Adapter.get_float64`/``set_float64``: value reference of a
        vector -> ``(attribute, size)``."""
        read, write = {}, {}
        for vr, var in self.slave.vars.items():
            if not isinstance(var, Float64) or len(var.dimensions) != 1 or not var.dimensions[0].start:
                continue
            size = int(var.dimensions[0].start)
            if var.name in outputs and outputs[var.name].isidentifier():
                read[vr] = (outputs[var.name], size)
            if var.name in inputs and inputs[var.name].isidentifier():
                write[vr] = (inputs[var.name], size)
        self.slave._f64_read, self.slave._f64_write = read, write

    def integer(self, name, getter, setter=None, *, causality, description, variability=None,
                structural=False):
        """Register one ``Int32`` (or, ``structural``, a ``UInt64`` structural parameter)."""
        if structural:
            return self._register(UInt64(
                name, causality=Fmi3Causality.structuralParameter,
                variability=Fmi3Variability.fixed, initial=Fmi3Initial.exact,
                description=description, getter=getter, setter=setter))
        if variability is None:
            variability = "fixed" if causality == "parameter" else "discrete"
        initial = Fmi3Initial.exact if causality == "output" else None
        return self._register(Int32(
            name, causality=_CAUSALITY[causality], variability=_VARIABILITY[variability],
            description=description, getter=getter, setter=setter, initial=initial))

    def boolean(self, name, getter, setter=None, *, causality, description, variability="fixed"):
        return self._register(Boolean(
            name, causality=_CAUSALITY[causality], variability=_VARIABILITY[variability],
            description=description, getter=getter, setter=setter))

    def boolean_vector(self, name, array_getter, n, *, causality, description,
                       variability="fixed", array_text=None):
        """Register ``name`` as one ``Boolean`` array of ``n`` entries, read from and written
        into the list ``array_getter()`` (in place); its description is
        ``array_text`` if given (the entry template ``description`` without its
        index does not always read well), else made from ``description``."""
        settable = causality in ("input", "parameter")

        def get():
            return [bool(x) for x in array_getter()]

        def set_(values):
            array_getter()[:] = [bool(x) for x in values]

        return self._register(Boolean(
            name, causality=_CAUSALITY[causality], variability=_VARIABILITY[variability],
            description=(f"{array_text}; entries {', '.join(self.axes[:n])}" if array_text
                         else array_description(description, (None,) * n, n, self.axes)),
            getter=get,
            setter=set_ if settable else None, dimensions=[Dimension(start=str(n))]))

    def string(self, name, getter, setter=None, *, causality, description, variability="fixed"):
        return self._register(String(
            name, causality=_CAUSALITY[causality], variability=_VARIABILITY[variability],
            description=description, getter=getter, setter=setter))


class ExactFloat64(Float64):
    """pythonfmu3's ``Float64`` with its ``start`` written whole and exact: every value of an
    array (pythonfmu3 writes only the first character of one longer than 1000 characters;
    FMI 3 serialises all elements) and each value as ``repr`` (pythonfmu3's 16 digits may
    not give the same double back)."""

    def to_xml(self):
        start = self.start
        self.start = None
        try:
            element = super().to_xml()
        finally:
            self.start = start
        if start is not None:
            values = start if isinstance(start, (list, tuple)) else [start]
            element.set("start", " ".join(repr(float(v)) for v in values))
        return element


_GETTERS: dict = {}  # (slave class, variable count, value references) -> function(slave) -> list of values
_SETTERS: dict = {}  # (slave class, variable count, value references) -> function(slave, values)


def _compile(index: dict, vrs: tuple, write: bool):
    """The function serving one request of vector variables, or ``None`` if one is not in
    ``index`` (it goes through pythonfmu3's dispatch)."""
    targets = [index.get(vr) for vr in vrs]
    if any(t is None for t in targets):
        return None
    if write:
        lines, offset = [], 0
        for name, size in targets:
            lines.append(f"    slave.{name}[:] = values[{offset}:{offset + size}]")
            offset += size
        source = "def set_(slave, values):\n" + "\n".join(lines) + "\n"
    else:
        items = ", ".join(f"*slave.{name}" for name, _ in targets)
        source = f"def get(slave):\n    return [{items}]\n"
    namespace: dict = {}
    exec(compile(source, "<fmu_common.fmi3>", "exec"), namespace)
    return namespace["set_" if write else "get"]


class Fmi3Adapter:
    """The FMI 3 mixin of a slave class: ``class X(Fmi3Adapter, Mapping, Fmi3Slave)``."""

    fmi_version = 3
    printf_logger = False  # FMI 3's logMessage takes the text, not a printf format
    _METADATA = ("author", "description", "license", "version", "copyright", "default_experiment")

    def __init__(self, **kwargs):
        self._fmi_time = 0.0
        super().__init__(**kwargs)
        for name in self._METADATA:  # pythonfmu3's __init__ set them to None on the instance
            value = getattr(type(self), name, None)
            if value is not None:
                setattr(self, name, value)

    def setup_experiment(self, start_time):
        """``fmi3EnterInitializationMode``'s start time (the value of ``time``)."""
        self._fmi_time = float(start_time)
        return super().setup_experiment(start_time)

    def do_step(self, current_time, step_size):
        result = super().do_step(current_time, step_size)
        if result is True or result is None:
            self._fmi_time = current_time + step_size
        return result

    def get_float64(self, vrs):
        """``Fmi3SlaveBase.get_float64`` with requests of vector variables served directly."""
        key = (type(self), len(self.vars), tuple(vrs))   # one class, several axis counts
        function = _GETTERS.get(key)
        if function is None:
            if len(_GETTERS) > 1024:
                _GETTERS.clear()
            function = _GETTERS.setdefault(
                key, _compile(getattr(self, "_f64_read", {}), key[2], False) or False)
        if function is False:
            return Fmi3SlaveBase.get_float64(self, vrs)
        return function(self)

    def set_float64(self, vrs, values):
        """``Fmi3SlaveBase.set_float64`` with requests of vector variables served directly."""
        key = (type(self), len(self.vars), tuple(vrs))   # one class, several axis counts
        function = _SETTERS.get(key)
        if function is None:
            if len(_SETTERS) > 1024:
                _SETTERS.clear()
            function = _SETTERS.setdefault(
                key, _compile(getattr(self, "_f64_write", {}), key[2], True) or False)
        if function is False:
            return Fmi3SlaveBase.set_float64(self, vrs, values)
        function(self, values)
