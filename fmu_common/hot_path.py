"""Fast ``fmi2GetReal`` / ``fmi2SetReal`` for the vector inputs and outputs of a slave.

pythonfmu's ``Fmi2Slave.get_real`` and ``set_real`` look every value reference up, check the
variable's type and call its getter or setter (for a vector entry ``X[2]`` two small
functions, see :meth:`fmu_common.VariableTable.real_vector`). A co-simulation step asks for
the same few vector entries every time, so a slave assigns these two functions as its
``get_real``/``set_real`` and keeps an index ``value reference -> (attribute, entry)``
(:func:`vector_index`). For each distinct request (the tuple of value references) a small
function is generated once per slave class and variable count (one class serves FMUs of
several axis counts, :mod:`fmu_common.axes`) that reads or writes
``getattr(slave, attribute)[entry]`` directly; a request with any other variable goes the
usual way. The values are the same; only the dispatch is shorter.
"""
from __future__ import annotations

from pythonfmu import Fmi2Slave, Real

_GETTERS: dict = {}  # (slave class, variable count, value references) -> function(slave) -> values
_SETTERS: dict = {}  # (slave class, variable count, value references) -> function(slave, values)


def vector_index(slave, outputs: dict, inputs: dict):
    """``(read, write)``: value reference -> ``(attribute, entry)`` of the slave's variables.

    Parameters
    ----------
    slave : pythonfmu.Fmi2Slave
        With its variables registered.
    outputs : dict
        Vector name -> attribute read for ``name[i]`` (e.g. ``{"X": "X"}``); inputs that may
        also be read belong here too.
    inputs : dict
        Vector name -> attribute written for ``name[i]`` (a list that is updated in place).
    """
    read, write = {}, {}
    for vr, var in slave.vars.items():
        base, bracket, rest = var.name.partition("[")
        if not bracket or not rest.endswith("]") or not isinstance(var, Real):
            continue
        entry = int(rest[:-1]) - 1
        if base in outputs and outputs[base].isidentifier():
            read[vr] = (outputs[base], entry)
        if base in inputs and inputs[base].isidentifier():
            write[vr] = (inputs[base], entry)
    return read, write


def _compile(index: dict, vrs: tuple, write: bool):
    """The function serving one request, or ``None`` if a variable is not in ``index``."""
    targets = [index.get(vr) for vr in vrs]
    if any(t is None for t in targets):
        return None
    names = list(dict.fromkeys(name for name, _ in targets))  # attributes, in order
    local = {name: f"v{k}" for k, name in enumerate(names)}
    lines = [f"    {local[name]} = slave.{name}" for name in names]
    if write:
        lines += [f"    {local[name]}[{entry}] = values[{k}]"
                  for k, (name, entry) in enumerate(targets)]
        source = "def set_(slave, values):\n" + "\n".join(lines) + "\n"
    else:
        items = ", ".join(f"{local[name]}[{entry}]" for name, entry in targets)
        source = "def get(slave):\n" + "\n".join(lines) + f"\n    return [{items}]\n"
    namespace: dict = {}
    exec(compile(source, "<fmu_common.hot_path>", "exec"), namespace)
    return namespace["set_" if write else "get"]


def get_real(self, vrs):
    """``Fmi2Slave.get_real`` with requests of indexed variables served directly."""
    key = (type(self), len(self.vars), tuple(vrs))   # one class, several axis counts
    function = _GETTERS.get(key)
    if function is None:
        if len(_GETTERS) > 1024:  # an importer asking for ever new combinations
            _GETTERS.clear()
        function = _GETTERS.setdefault(key, _compile(self._real_read, key[2], False) or False)
    if function is False:
        return Fmi2Slave.get_real(self, vrs)
    return function(self)


def set_real(self, vrs, values):
    """``Fmi2Slave.set_real`` with requests of indexed variables served directly."""
    key = (type(self), len(self.vars), tuple(vrs))
    function = _SETTERS.get(key)
    if function is None:
        if len(_SETTERS) > 1024:
            _SETTERS.clear()
        function = _SETTERS.setdefault(key, _compile(self._real_write, key[2], True) or False)
    if function is False:
        return Fmi2Slave.set_real(self, vrs, values)
    function(self, values)
