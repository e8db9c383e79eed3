"""The master's adapter of an FMI 3.0 FMU (fmpy's ``FMU3Slave``) under its one stepping loop.

:class:`lic.master.CoSimulation` steps its FMUs through the calls of
:data:`lic.master.ORDERINGS`, each a ready-made ctypes call of the FMI 2 form
``getReal(component, vr, n, values)`` / ``doStep(component, t, h, noSetPrior)`` on the
signals' entries (``X[1]``, ``X[2]``, ...). :class:`Fmu3` gives an FMI 3 FMU the same
interface as the master's FMI 2 adapter (``lic.master._Fmu``), so the loop and the
orderings are the same for both versions:

* the signals' entries ``X[1..3]`` are the FMI 3 array ``X`` (one value reference, three
  values): :meth:`Fmu3.references` turns the names of whole arrays into their value
  references and their number of values;
* ``fmi3GetFloat64``/``fmi3SetFloat64`` take that number as a fifth argument and
  ``fmi3DoStep`` four more pointers: small functions of the loop's call shapes pass them
  (the values still go from one FMU to the other and into the record without becoming
  Python objects);
* parameters are set by their FMI 2 names (``M_m[1]``), grouped into the arrays; a
  structural parameter (the controller's ``samples``) in Configuration Mode;
* ``fmi3Reset`` between trials, as ``fmi2Reset``; the FMU's messages reach the
  co-simulation's list through a ``logMessage`` callback of the instance (FMI 3 messages
  are not printf formats: no logger proxy is involved).
"""
from __future__ import annotations

from ctypes import byref, c_bool, c_double, c_int, c_size_t, c_uint, c_void_p
import os
import re

from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi3 import FMU3Slave

from .host_path import demote

_STATUS = {0: "OK", 1: "Warning", 2: "Discard", 3: "Error", 4: "Fatal"}
_ENTRY = re.compile(r"^(.*)\[(\d+)\]$")


def is_fmi3(md) -> bool:
    """Is the model description ``md`` (fmpy) of an FMI 3 FMU?"""
    return str(md.fmiVersion).startswith("3")


class Fmu3:
    """One FMI 3 co-simulation instance with the master's interface (see the module doc).

    Parameters
    ----------
    path : path
        The ``.fmu``.
    instance_name : str
    logger : lic.master._Logger
        Gets the instance's messages (``[name] Status: text``).
    md : fmpy ModelDescription, optional
        Read from ``path`` when not given.
    error : type
        The exception a failed call raises (``lic.master.CoSimulationError``), called as
        ``error(message, messages)``.
    """

    def __init__(self, path, instance_name: str, logger, md=None, error=RuntimeError):
        self.error = error
        self.path = str(path)
        self.md = md if md is not None else read_model_description(self.path)
        self.unzipdir = extract(self.path)
        self.instance_name = instance_name
        self.logger = logger
        self.variables = {v.name: v for v in self.md.modelVariables}
        self.vr = {name: v.valueReference for name, v in self.variables.items()}
        self.types = {name: v.type for name, v in self.variables.items()}
        self.slave = FMU3Slave(guid=self.md.guid, unzipDirectory=self.unzipdir,
                               modelIdentifier=self.md.coSimulation.modelIdentifier,
                               instanceName=instance_name)
        self.slave.instantiate(loggingOn=False, logMessage=self._log)
        demote(os.path.join(self.unzipdir, "resources"))  # see lic.host_path
        self.component = self.slave.component
        self.component_p = c_void_p(self.component)
        self._get_real_p, self._set_real_p, self._do_step_p = self._loop_functions()
        self.fresh = True

    # -- messages ---------------------------------------------------------------------------
    def _log(self, env, status, category, message):
        text = message.decode("utf-8", "replace") if isinstance(message, bytes) else str(message)
        sink = self.logger.messages
        sink.append(f"[{self.instance_name}] {_STATUS.get(status, status)}: {text}")
        if len(sink) > 1000:
            del sink[:-500]

    # -- the loop's calls -------------------------------------------------------------------
    def _loop_functions(self):
        """``(get, set, doStep)`` of the FMI 2 call shapes the loop makes (lic.master)."""
        dll = self.slave.dll
        get, set_, step = dll["fmi3GetFloat64"], dll["fmi3SetFloat64"], dll["fmi3DoStep"]
        for function in (get, set_, step):  # new function objects: fmpy's keep their argtypes
            function.restype = c_int
        step.argtypes = [c_void_p, c_double, c_double, c_bool] + [c_void_p] * 4
        event, terminate, early, last = c_bool(), c_bool(), c_bool(), c_double()
        pointers = tuple(byref(x) for x in (event, terminate, early, last))
        self._step_outputs = (event, terminate, early, last)

        def get_float64(component, vr, counts, values):
            return get(component, vr, counts[0], values, counts[1])

        def set_float64(component, vr, counts, values):
            return set_(component, vr, counts[0], values, counts[1])

        def do_step(component, t, h, no_set_prior, _p=pointers):
            return step(component, t, h, no_set_prior, *_p)

        return get_float64, set_float64, do_step

    def _arrays(self, names):
        """The arrays ``[(name, first entry, count)]`` that the FMI 2 entry names cover."""
        arrays = []
        for name in names:
            match = _ENTRY.match(name)
            base, index = (match.group(1), int(match.group(2))) if match else (name, 1)
            if arrays and arrays[-1][0] == base and arrays[-1][1] + arrays[-1][2] == index:
                arrays[-1] = (base, arrays[-1][1], arrays[-1][2] + 1)
            else:
                arrays.append((base, index, 1))
        return arrays

    def _size(self, name) -> int:
        size = 1
        for dimension in self.variables[name].dimensions:
            size *= int(dimension.start) if dimension.start is not None else 1
        return size

    def references(self, names):
        """``(vr_array, (nValueReferences, nValues))`` of the whole arrays the entry names
        ``X[1], X[2], X[3], ...`` cover, in their order (the loop passes the pair to
        :meth:`_loop_functions`' get/set as its count)."""
        arrays = self._arrays(names)
        missing = [a for a, _, _ in arrays if a not in self.vr]
        if missing:
            raise KeyError(f"{self.md.modelName} has no variables {missing}")
        for name, first, count in arrays:
            if first != 1 or count != self._size(name):
                raise KeyError(f"{self.md.modelName}: {name} has {self._size(name)} values; the "
                               f"master exchanges whole arrays (asked for entries {first} to "
                               f"{first + count - 1})")
        vrs = [self.vr[name] for name, _, _ in arrays]
        return (c_uint * len(vrs))(*vrs), (c_size_t(len(vrs)), c_size_t(len(names)))

    def fail(self, call: str, status: int):
        call = call.replace("fmi2GetReal", "fmi3GetFloat64").replace(
            "fmi2SetReal", "fmi3SetFloat64").replace("fmi2DoStep", "fmi3DoStep")
        raise self.error(f"{self.instance_name}: {call} returned {_STATUS.get(status, status)}",
                         self.logger.messages)

    # -- parameters and trials --------------------------------------------------------------
    def set_parameters(self, values: dict) -> None:
        """Set parameters by their FMI 2 names (``M_m[1]``: entry 1 of the array ``M_m``),
        each array whole, each with the setter of its FMI 3 type; structural parameters in
        Configuration Mode (call this after instantiation or reset)."""
        arrays: dict[str, dict[int, object]] = {}
        for name, value in values.items():
            match = _ENTRY.match(name)
            base, index = (match.group(1), int(match.group(2))) if match and match.group(1) in \
                self.vr else (name, 0)
            if base not in self.vr:
                raise KeyError(f"{self.md.modelName} has no variable {name!r}")
            arrays.setdefault(base, {})[index] = value
        structural = {n: v for n, v in arrays.items()
                      if self.variables[n].causality == "structuralParameter"}
        if structural:
            self.slave.enterConfigurationMode()
            for name, entries in structural.items():
                self._set(name, entries)
            self.slave.exitConfigurationMode()
        for name, entries in arrays.items():
            if name not in structural:
                self._set(name, entries)

    def _set(self, name: str, entries: dict) -> None:
        vr, kind, s = [self.vr[name]], self.types[name], self.slave
        size = self._size(name)
        if 0 in entries:
            values = [entries[0]]
        else:
            getter = {"Float64": s.getFloat64, "Boolean": s.getBoolean}.get(kind)
            current = getter(vr, size) if getter else [None] * size
            values = [entries.get(i + 1, current[i]) for i in range(size)]
        if kind == "Float64":
            s.setFloat64(vr, [float(v) for v in values])
        elif kind == "Int32":
            s.setInt32(vr, [int(v) for v in values])
        elif kind == "UInt64":
            s.setUInt64(vr, [int(v) for v in values])
        elif kind == "Boolean":
            s.setBoolean(vr, [bool(v) for v in values])
        else:
            s.setString(vr, [str(v) for v in values])

    def start(self, parameters: dict, stop_time: float):
        """Reset (except the first time), set parameters and initialise."""
        try:
            if not self.fresh:
                self.slave.reset()
            self.fresh = False
            self.set_parameters(parameters)
            self.slave.enterInitializationMode(startTime=0.0, stopTime=stop_time)
            self.slave.exitInitializationMode()
        except FMICallException as exc:
            raise self.error(f"{self.instance_name}: {exc}", self.logger.messages) from None

    def get_integer(self, name: str) -> int:
        return self.slave.getInt32([self.vr[name]])[0]

    def get_array(self, name: str) -> list:
        """All values of the Float64 array ``name`` (its current size: a structural
        parameter's value)."""
        vr = self.vr[name]
        size = 1
        for dimension in self.variables[name].dimensions:
            if dimension.start is not None:
                size *= int(dimension.start)
            else:
                size *= self.slave.getUInt64([dimension.valueReference])[0]
        return self.slave.getFloat64([vr], size)

    def close(self):
        try:
            self.slave.terminate()
        except Exception:
            pass
        try:
            self.slave.freeInstance()
        except Exception:
            pass
