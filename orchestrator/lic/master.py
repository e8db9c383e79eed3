"""The fmpy co-simulation master: controller FMU + plant FMU, trial after trial.

Both FMUs are loaded and instantiated once; every later trial starts with ``fmi2Reset``
(the controller keeps its learned profile, see the controller FMU's documentation). Each
trial sets that trial's parameters (the contact height changes from trial to trial),
initialises, and steps ``N`` samples of ``h``:

* **Gauss-Seidel** (default, a digital controller's ordering): plant outputs at ``t_j`` ->
  controller ``doStep`` -> its torque ``T_j`` to the plant -> plant ``doStep``. ``T_j`` acts
  over ``[t_j, t_{j+1})``.
* **Jacobi** (what most engines do): both FMUs step from ``t_j`` on the values exchanged at
  ``t_j``; the plant applies ``T_{j-1}``, one sample later than Gauss-Seidel.

Both are data, :data:`ORDERINGS`: the calls of one sample in order (:class:`Call`: which
values are exchanged before which ``doStep``), which the one stepping loop
(:meth:`CoSimulation._step`) runs for every sample. A new master algorithm is a new entry.

The sensors are the plant FMU's: it outputs the true ``X, Xdot, F`` (recorded; the impedance
error (36) is computed from them) and what its sensor models measure, ``X_meas, Xdot_meas,
F_meas``, which the controller gets (the ``("sensors", "measure")`` call). With the sensor
models off the two are equal and the controller gets the true outputs directly.

The hot loop calls the FMUs' ``fmi2GetReal``/``fmi2SetReal``/``fmi2DoStep`` through ctypes
directly, with ready-made arguments: the value-reference arrays and pointers into the rows
of one record buffer, so each value goes from one FMU to the other and into the trial's
record without becoming a Python object; every status is checked. An FMI 3.0 FMU gets the
same loop through its adapter, :class:`lic.fmi3.Fmu3` (arrays for the vectors,
``fmi3GetFloat64``/``fmi3SetFloat64``/``fmi3DoStep`` in the loop's call shapes).
"""
from __future__ import annotations

from ctypes import addressof, byref, c_double, c_int, c_size_t, c_uint, c_void_p
from dataclasses import dataclass
import json
import os
import time

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, defaultCallbacks, fmi2CallbackFunctions,
                       fmi2CallbackLoggerTYPE)

from .host_path import demote
from .scenario import Scenario
from .sensors import plant_sensor_parameters
from .trial import MEASURED_SIGNALS, TrialRecord

_STATUS = {0: "OK", 1: "Warning", 2: "Discard", 3: "Error", 4: "Fatal", 5: "Pending"}


class CoSimulationError(RuntimeError):
    """An FMU returned an error status; ``messages`` holds what it logged."""

    def __init__(self, message: str, messages=()):
        self.messages = list(messages)
        detail = ("\n  " + "\n  ".join(self.messages[-5:])) if self.messages else ""
        super().__init__(message + detail)


class _LogRouter:
    """The process's one FMI logger callback, created once and never freed.

    fmpy's logger proxy formats the variadic FMI message in C and then calls the Python
    callback it was given *last*, from a process-wide static. A callback per co-simulation
    would therefore receive every FMU's messages, and calling one that was freed crashes
    the host. This router is the only callback ever registered; it hands each message to
    the list of the co-simulation that owns the instance name.
    """

    def __init__(self):
        self.sinks: dict[str, list] = {}
        self.unrouted: list[str] = []
        callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(self._log)
        callbacks.allocateMemory = defaultCallbacks.allocateMemory
        callbacks.freeMemory = defaultCallbacks.freeMemory
        try:
            from fmpy.logging import addLoggerProxy
            addLoggerProxy(byref(callbacks))
        except Exception:  # pragma: no cover - fmpy without its logging proxy
            pass
        self.callbacks = callbacks

    def _log(self, env, instance, status, category, message):
        text = message.decode("utf-8", "replace") if isinstance(message, bytes) else str(message)
        name = instance.decode("utf-8", "replace") if isinstance(instance, bytes) else str(instance)
        sink = self.sinks.get(name, self.unrouted)
        sink.append(f"[{name}] {_STATUS.get(status, status)}: {text}")
        if len(sink) > 1000:
            del sink[:-500]


_ROUTER: _LogRouter | None = None


def _log_router() -> _LogRouter:
    global _ROUTER
    if _ROUTER is None:
        _ROUTER = _LogRouter()
    return _ROUTER


class _Logger:
    """The messages of one co-simulation's FMU instances (through the process's router)."""

    def __init__(self, *instance_names: str):
        self.messages: list[str] = []
        self.callbacks = _log_router().callbacks
        for name in instance_names:
            self.register(name)

    def register(self, instance_name: str) -> None:
        """Route the messages of ``instance_name`` here."""
        _log_router().sinks[instance_name] = self.messages


def _vrs(md, names):
    by_name = {v.name: v.valueReference for v in md.modelVariables}
    missing = [n for n in names if n not in by_name]
    if missing:
        raise KeyError(f"{md.modelName} has no variables {missing}")
    return [by_name[n] for n in names]


def _task_axes(md) -> int:
    """The task axes of a controller FMU: its outputs ``T[1] .. T[n]`` (FMI 2.0) or the size
    of its output array ``T`` (FMI 3.0)."""
    for v in md.modelVariables:
        if v.causality == "output" and v.name == "T" and getattr(v, "dimensions", None):
            return int(v.dimensions[0].start)
    return sum(1 for v in md.modelVariables if v.causality == "output" and v.name.startswith("T["))


def _open_fmu(path, instance_name: str, logger: _Logger):
    """The FMU's adapter for its FMI version: :class:`_Fmu` (2.0) or :class:`lic.fmi3.Fmu3`."""
    md = read_model_description(str(path))
    if str(md.fmiVersion).startswith("3"):
        from .fmi3 import Fmu3
        return Fmu3(path, instance_name, logger, md, error=CoSimulationError)
    return _Fmu(path, instance_name, logger, md)


class _Fmu:
    """One FMU instance with fast access to a few variables."""

    def __init__(self, path, instance_name: str, logger: _Logger, md=None):
        self.path = str(path)
        self.md = md if md is not None else read_model_description(self.path)
        self.unzipdir = extract(self.path)
        self.instance_name = instance_name
        self.logger = logger
        logger.register(instance_name)
        self.slave = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzipdir,
                               modelIdentifier=self.md.coSimulation.modelIdentifier,
                               instanceName=instance_name)
        self.slave.instantiate(callbacks=logger.callbacks, loggingOn=False)
        demote(os.path.join(self.unzipdir, "resources"))  # see lic.host_path
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.types = {v.name: v.type for v in self.md.modelVariables}
        self.component = self.slave.component
        f = self.slave._functions
        self._get_real, self._set_real, self._do_step = f["fmi2GetReal"], f["fmi2SetReal"], f["fmi2DoStep"]
        # the same functions for the hot loop, called with ready-made ctypes arguments
        # (pointers into the trial's record buffer): no per-call argument conversion
        self._get_real_p, self._set_real_p, self._do_step_p = (
            self._raw_function(name) for name in ("fmi2GetReal", "fmi2SetReal", "fmi2DoStep"))
        self.component_p = c_void_p(self.component)
        self.fresh = True

    def _raw_function(self, name: str):
        function = self.slave.dll[name]  # a new function object: fmpy's keeps its argtypes
        # get/set: every argument is passed as a ctypes object; doStep converts its floats
        function.argtypes = [c_void_p, c_double, c_double, c_int] if name == "fmi2DoStep" else None
        function.restype = c_int
        return function

    def buffer(self, names):
        """``(vr_array, value_array, n)`` for fast get/set of these Real variables."""
        vrs = _vrs(self.md, names)
        n = len(vrs)
        return (c_uint * n)(*vrs), (c_double * n)(), n

    def references(self, names):
        """``(vr_array, n)``: the value references of these variables as a C array and its
        length as a ``size_t``."""
        return (c_uint * len(names))(*_vrs(self.md, names)), c_size_t(len(names))

    def get(self, buf):
        vr, values, n = buf
        status = self._get_real(self.component, vr, n, values)
        if status > 1:
            self.fail("fmi2GetReal", status)
        return values

    def set(self, buf, data):
        vr, values, n = buf
        for i in range(n):
            values[i] = data[i]
        status = self._set_real(self.component, vr, n, values)
        if status > 1:
            self.fail("fmi2SetReal", status)

    def step(self, t: float, h: float):
        status = self._do_step(self.component, t, h, 1)
        if status > 1:
            self.fail(f"fmi2DoStep(t={t:.6g})", status)

    def fail(self, call: str, status: int):
        raise CoSimulationError(f"{self.instance_name}: {call} returned {_STATUS.get(status, status)}",
                                self.logger.messages)

    def set_parameters(self, values: dict):
        """Set parameters by name, each with the setter of its FMI type."""
        s = self.slave
        for name, value in values.items():
            if name not in self.vr:
                raise KeyError(f"{self.md.modelName} has no variable {name!r}")
            vr, kind = [self.vr[name]], self.types[name]
            if kind == "Real":
                s.setReal(vr, [float(value)])
            elif kind == "Integer":
                s.setInteger(vr, [int(value)])
            elif kind == "Boolean":
                s.setBoolean(vr, [bool(value)])
            else:
                s.setString(vr, [str(value)])

    def start(self, parameters: dict, stop_time: float):
        """Reset (except the first time), set parameters and initialise."""
        try:
            if not self.fresh:
                self.slave.reset()
            self.fresh = False
            self.slave.setupExperiment(startTime=0.0, stopTime=stop_time)
            self.set_parameters(parameters)
            self.slave.enterInitializationMode()
            self.slave.exitInitializationMode()
        except FMICallException as exc:
            raise CoSimulationError(f"{self.instance_name}: {exc}", self.logger.messages) from None

    def get_integer(self, name: str) -> int:
        return self.slave.getInteger([self.vr[name]])[0]

    def close(self):
        try:
            self.slave.terminate()
        except Exception:
            pass
        try:
            self.slave.freeInstance()
        except Exception:
            pass


def controller_parameters(scenario: Scenario, learning: bool, memory_file: str = "",
                          accept_other_gains: bool = False) -> dict:
    """The controller FMU's parameters for a scenario: its built-in reference (the paper's
    (33) as ``reference.*``, or the waypoints as the JSON text ``reference.waypoints``);
    ``accept_other_gains``: go on from a memory learned with other gains or another Q, with a
    warning, instead of refusing it."""
    t, g, grid, ref = scenario.target, scenario.gains, scenario.grid, scenario.trajectory
    p = {}
    for name, values in (("M_m", t.inertia), ("C_m", t.damping), ("K_m", t.stiffness),
                         ("k1", g.k1), ("a", g.a), ("alpha", g.alpha), ("beta", g.beta),
                         ("torque_limit", scenario.limits.torque_limit),
                         ("divergence_bound", scenario.limits.divergence_bound),
                         ("q_cutoff", g.q_cutoff)):
        for i, value in enumerate(values):
            p[f"{name}[{i + 1}]"] = float(value)
    p.update({"lead": g.lead, "step_size": grid.step_size, "samples": grid.samples,
              "learning": bool(learning), "use_builtin_reference": True,
              "memory_file": memory_file, "q_order": g.q_order,
              "accept_other_gains": bool(accept_other_gains)})
    if scenario.data["trajectory"]["kind"] == "paper":
        for name in scenario.data["trajectory"]:
            if name != "kind":
                p[f"reference.{name}"] = getattr(ref, name)
    else:
        p["reference.waypoints"] = json.dumps(ref.waypoints())
    return p


def plant_parameters(scenario: Scenario, contact_height: float, trial: int = -1) -> dict:
    """The plant FMU's parameters for trial ``trial`` of a scenario (its contact height, its
    sensors' draws; ``trial = -1``: the FMU counts its initialisations, for other hosts); the
    SCARA's, or the ``RobotPlant``'s (:func:`lic.robots.plant_parameters`, no sensor models)."""
    if scenario.plant == "robot":
        from .robots import plant_parameters as robot_plant_parameters
        return robot_plant_parameters(scenario, contact_height)
    r, env = scenario.robot, scenario.environment_for(contact_height)
    p = {name: getattr(r, name) for name in ("m1", "m2", "m3", "a2", "a3", "gravity",
                                             "coulomb_velocity")}
    p["substeps"], p["integrator"], p["tolerance"] = r.substeps, r.integrator, r.tolerance
    p["step_size"] = scenario.grid.step_size  # the plant's sample grid (the controller's)
    for i in range(3):
        p[f"viscous_friction[{i + 1}]"] = r.viscous_friction[i]
        p[f"coulomb_friction[{i + 1}]"] = r.coulomb_friction[i]
    p["environment.contact_stiffness"] = env.contact_stiffness
    p["environment.contact_height"] = env.contact_height
    p["environment.contact_damping"] = env.contact_damping
    for i, value in enumerate(scenario.trajectory.initial_position()):
        p[f"X0[{i + 1}]"] = value
    p.update(plant_sensor_parameters(scenario.sensors, scenario.seed, trial, scenario.grid.samples))
    return p


@dataclass(frozen=True)
class Call:
    """One call of a master step, on the FMI interface of one FMU (or on the sensors).

    Attributes
    ----------
    fmu : {"plant", "controller", "sensors"}
        Whose function is called; ``"sensors"`` are the plant FMU's sensor models, between
        the plant's true outputs and the controller's inputs.
    action : {"get", "set", "step", "measure"}
        ``fmi2GetReal`` into the record, ``fmi2SetReal`` from it, ``fmi2DoStep`` over
        ``[t_j, t_j + h)``, or the sensors' measurement of this sample (``fmi2GetReal`` of
        the plant's ``X_meas, Xdot_meas, F_meas`` into the record; none with the sensor
        models off).
    signals : tuple of str
        Signals of the record (:data:`lic.trial.SIGNALS`, one value per task axis each) that
        are read or written, contiguous in the record row (:func:`_columns`) and in this order.
    sample : {0, -1}
        ``set``: the values of this sample ``j`` or of the previous one (``T_{j-1}``; zero
        before the first sample).
    measured : bool
        ``set``: the values as the sensors measured them (the true ones when no sensor model
        is on) rather than the true ones.
    """

    fmu: str
    action: str
    signals: tuple = ()
    sample: int = 0
    measured: bool = False


_MEASURED, _CONTROLS = ("X", "Xdot", "F"), ("T", "z", "m")
"""The plant outputs the controller measures (34), and the controller outputs (13), (15), (14)."""

ORDERINGS = {
    # a digital controller: it samples at t_j and its T_j acts over [t_j, t_{j+1})
    "gauss-seidel": (
        Call("plant", "get", _MEASURED),
        Call("sensors", "measure"),
        Call("controller", "set", _MEASURED, measured=True),
        Call("controller", "step"),
        Call("controller", "get", _CONTROLS),
        Call("plant", "set", ("T",)),
        Call("plant", "get", ("Xddot",)),
        Call("plant", "step"),
    ),
    # both FMUs step on the values exchanged at t_j: the plant still holds T_{j-1}
    "jacobi": (
        Call("plant", "get", _MEASURED),
        Call("sensors", "measure"),
        Call("controller", "set", _MEASURED, measured=True),
        Call("plant", "set", ("T",), sample=-1),
        Call("plant", "get", ("Xddot",)),
        Call("controller", "step"),
        Call("plant", "step"),
        Call("controller", "get", _CONTROLS),
    ),
}
"""The master algorithms as data: the calls of one sample ``j``, in order (see the module
docstring). :meth:`CoSimulation.run_trial` steps every sample through the algorithm's calls."""

_ORDER = ("X", "Xdot", "F", "T", "z", "m", "Xddot", "X_meas", "Xdot_meas", "F_meas")


def _columns(n: int) -> dict:
    """First column of each signal in a row of the per-trial record buffer (``n`` task axes:
    ``X`` at 0, ``Xdot`` at ``n``, ...; the row is ``10 n`` wide)."""
    return {name: k * n for k, name in enumerate(_ORDER)}


_COLUMNS = _columns(3)
"""The columns for the SCARA's three axes."""


class CoSimulation:
    """Controller and plant FMUs connected, run trial after trial.

    Parameters
    ----------
    controller_fmu, plant_fmu : path
        The two ``.fmu`` files (see :func:`lic.build.build_fmus`).
    controller_name, plant_name : str
        Instance names; the controller's learned profile is kept under its name.
    algorithm : {"gauss-seidel", "jacobi"}
        Master algorithm (see the module docstring).
    memory_file : str
        Controller memory file ("" for none).
    accept_other_gains : bool
        The controller goes on from a memory learned with other gains or another Q-filter
        (with a warning) instead of refusing it.
    """

    def __init__(self, controller_fmu, plant_fmu, controller_name: str = "controller",
                 plant_name: str = "plant", algorithm: str = "gauss-seidel",
                 memory_file: str = "", accept_other_gains: bool = False):
        if algorithm not in ORDERINGS:
            raise ValueError(f"algorithm must be 'gauss-seidel' or 'jacobi', got {algorithm!r}")
        self.algorithm = algorithm
        self.memory_file = memory_file
        self.accept_other_gains = bool(accept_other_gains)
        self.logger = _Logger()
        self.controller = _open_fmu(controller_fmu, controller_name, self.logger)
        try:
            self.plant = _open_fmu(plant_fmu, plant_name, self.logger)
        except Exception:
            self.controller.close()
            raise
        self.n = _task_axes(self.controller.md)
        """The task axes of the controller FMU."""

    def run_trial(self, scenario: Scenario, trial: int, contact_height: float,
                  learning: bool | None = None, samples: int | None = None) -> TrialRecord:
        """Run one trial (or its first ``samples`` samples: a trial cut short)."""
        learning = scenario.learning if learning is None else learning
        if scenario.n != self.n:
            raise ValueError(f"the scenario has {scenario.n} task axes, the controller FMU "
                             f"{self.n} (build it with lic build --axes {scenario.n})")
        grid = scenario.grid
        h, n_total = grid.step_size, grid.samples
        n = n_total if samples is None else int(samples)
        c, p = self.controller, self.plant
        c.start(controller_parameters(scenario, learning, self.memory_file,
                                      self.accept_other_gains), grid.duration)
        p.start(plant_parameters(scenario, contact_height, trial), grid.duration)
        rec = TrialRecord.empty(trial, n, h, contact_height, self.n)
        calls = self._calls(n, h, scenario.sensors)
        buf, _ = self._buffer(n)
        start = time.perf_counter()
        self._step(n, h, calls)
        rec.wall_time_s = time.perf_counter() - start
        axes = self.n
        columns = _columns(axes)
        for name, column in columns.items():
            if name not in MEASURED_SIGNALS:
                getattr(rec, name)[:] = buf[:, column:column + axes]
        if scenario.sensors.active:
            rec.set_measured(*(buf[:, columns[name]:columns[name] + axes].copy()
                               for name in MEASURED_SIGNALS))
        rec.completed = n == n_total
        rec.extra["controller_trial_index"] = c.get_integer("trial")
        return rec

    # -- the stepping loop -----------------------------------------------------------------
    # Row j of the record buffer holds sample j: X, Xdot, F (plant outputs, also the
    # controller's inputs without sensor models), T, z, m (controller outputs; T is also the
    # plant's input), Xddot and X_meas, Xdot_meas, F_meas (as the sensors measure), in the order of the value-reference arrays, so fmi2GetReal/fmi2SetReal read and
    # write the record in place and no value passes through Python objects. The buffer and
    # the pointers to its rows are made once per trial length and reused.
    def _buffer(self, n: int):
        cached = getattr(self, "_buffer_cache", None)
        if cached is None or cached[0].shape[0] != n:
            buf = np.zeros((n, len(_ORDER) * self.n))
            cached = self._buffer_cache = (buf, {})
        return cached

    def _rows(self, n: int, column: int, sample: int = 0) -> list:
        """Pointers to column ``column`` of every row (``sample = -1``: of the row before;
        before the first row, to zeros)."""
        buf, rows = self._buffer(n)
        key = (column, sample)
        if key not in rows:
            base, stride = buf.ctypes.data + column * 8, buf.strides[0]
            at = [c_void_p(base + j * stride) for j in range(n)]
            if sample == -1:
                zeros = rows[("zeros", column)] = (c_double * buf.shape[1])()  # kept with the list
                at = [c_void_p(addressof(zeros))] + at[:-1]
            rows[key] = at
        return rows[key]

    def _calls(self, n: int, h: float, sensors) -> tuple:
        """The algorithm's calls made ready for :meth:`_step`: per call ``(doStep?, function,
        component, value references, count, per-sample pointers, fmu, name)``; ``sensors``
        (with ``.active``, e.g. the scenario's :class:`~sensor_models.SensorParameters`):
        whether the controller gets the plant's measured outputs."""
        fmus = {"controller": self.controller, "plant": self.plant}
        measuring = bool(getattr(sensors, "active", sensors))
        columns = _columns(self.n)
        calls = []
        for call in ORDERINGS[self.algorithm]:
            if call.action == "measure":
                if measuring:   # the plant's sensor models: X_meas, Xdot_meas, F_meas
                    fmu = self.plant
                    vr, count = self._references(Call("plant", "get", MEASURED_SIGNALS))
                    calls.append((False, fmu._get_real_p, fmu.component_p, vr, count,
                                  self._rows(n, columns[MEASURED_SIGNALS[0]]), fmu,
                                  "fmi2GetReal"))
                continue
            fmu = fmus[call.fmu]
            if call.action == "step":
                calls.append((True, fmu._do_step_p, fmu.component_p, None, None, None, fmu,
                              "fmi2DoStep"))
                continue
            vr, count = self._references(call)
            first = MEASURED_SIGNALS[0] if call.measured and measuring else call.signals[0]
            at = self._rows(n, columns[first], call.sample)
            function = fmu._get_real_p if call.action == "get" else fmu._set_real_p
            calls.append((False, function, fmu.component_p, vr, count, at, fmu,
                          "fmi2GetReal" if call.action == "get" else "fmi2SetReal"))
        return tuple(calls)

    def _references(self, call: Call):
        """``(value-reference array, count)`` of a call's signals (made once)."""
        cache = self.__dict__.setdefault("_reference_cache", {})
        key = (call.fmu, call.signals)
        if key not in cache:
            fmu = self.controller if call.fmu == "controller" else self.plant
            cache[key] = fmu.references([f"{s}[{i}]" for s in call.signals
                                         for i in range(1, self.n + 1)])
        return cache[key]

    @staticmethod
    def _step(n: int, h: float, calls: tuple) -> None:
        """Step ``n`` samples, each through ``calls`` (:meth:`_calls`), every status checked."""
        for j in range(n):
            t = j * h
            for step, function, component, vr, count, at, fmu, name in calls:
                if step:
                    status = function(component, t, h, 1)
                else:
                    status = function(component, vr, count, at[j])
                if status > 1:
                    fmu.fail(f"{name}(t={t:.6g})" if step else name, status)

    def close(self):
        self.controller.close()
        self.plant.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
