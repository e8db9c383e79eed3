"""Fast ``fmi2GetReal`` / ``fmi2SetReal`` for the vector inputs and outputs of a slave.

pythonfmu's ``Fmi2Slave.get_real`` and ``set_real`` look every value reference up, check the
variable's type and call its getter or setter (for a vector entry ``X[2]`` two small
functions, see :meth:`fmu_common.VariableTable.real_vector`). A co-simulation step asks for
the same few vector entries every time, so a slave assigns these two functions as its
``get_real``/``set_real`` and keeps an index ``value reference -> (attribute, entry)``
(:func:`vector_index`): a request made only of indexed variables reads or writes
``getattr(slave, attribute)[entry]`` directly; any other request goes the usual way.
The values are the same; only the dispatch is shorter.
"""
from __future__ import annotations

from pythonfmu import Fmi2Slave, Real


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
        if base in outputs:
            read[vr] = (outputs[base], entry)
        if base in inputs:
            write[vr] = (inputs[base], entry)
    return read, write


def get_real(self, vrs):
    """``Fmi2Slave.get_real`` with the indexed variables read directly."""
    index = self._real_read
    values = []
    name = vector = None
    for vr in vrs:
        target = index.get(vr)
        if target is None:
            return Fmi2Slave.get_real(self, vrs)
        if target[0] is not name:  # each vector is fetched once per request
            name = target[0]
            vector = getattr(self, name)
        values.append(vector[target[1]])
    return values


def set_real(self, vrs, values):
    """``Fmi2Slave.set_real`` with the indexed variables written directly."""
    index = self._real_write
    targets = []
    for vr in vrs:
        target = index.get(vr)
        if target is None:
            return Fmi2Slave.set_real(self, vrs, values)
        targets.append(target)
    name = vector = None
    for target, value in zip(targets, values):
        if target[0] is not name:
            name = target[0]
            vector = getattr(self, name)
        vector[target[1]] = value
