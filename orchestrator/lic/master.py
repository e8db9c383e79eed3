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

The hot loop calls fmpy's ctypes bindings of ``fmi2GetReal``/``fmi2SetReal``/``fmi2DoStep``
directly with preallocated buffers, and checks every status.
"""
from __future__ import annotations

from ctypes import byref, c_double, c_uint
import time

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, defaultCallbacks, fmi2CallbackFunctions,
                       fmi2CallbackLoggerTYPE)

from .scenario import Scenario
from .trial import MeasurementNoise, TrialRecord

_STATUS = {0: "OK", 1: "Warning", 2: "Discard", 3: "Error", 4: "Fatal", 5: "Pending"}


class CoSimulationError(RuntimeError):
    """An FMU returned an error status; ``messages`` holds what it logged."""

    def __init__(self, message: str, messages=()):
        self.messages = list(messages)
        detail = ("\n  " + "\n  ".join(self.messages[-5:])) if self.messages else ""
        super().__init__(message + detail)


class _Logger:
    """FMI logger callbacks that keep the messages (and forward nothing to stdout)."""

    def __init__(self):
        self.messages: list[str] = []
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
        self.messages.append(f"[{name}] {_STATUS.get(status, status)}: {text}")


def _vrs(md, names):
    by_name = {v.name: v.valueReference for v in md.modelVariables}
    missing = [n for n in names if n not in by_name]
    if missing:
        raise KeyError(f"{md.modelName} has no variables {missing}")
    return [by_name[n] for n in names]


def _vec(name):
    return [f"{name}[{i}]" for i in (1, 2, 3)]


class _Fmu:
    """One FMU instance with fast access to a few variables."""

    def __init__(self, path, instance_name: str, logger: _Logger):
        self.path = str(path)
        self.md = read_model_description(self.path)
        self.unzipdir = extract(self.path)
        self.instance_name = instance_name
        self.logger = logger
        self.slave = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzipdir,
                               modelIdentifier=self.md.coSimulation.modelIdentifier,
                               instanceName=instance_name)
        self.slave.instantiate(callbacks=logger.callbacks, loggingOn=False)
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.types = {v.name: v.type for v in self.md.modelVariables}
        self.component = self.slave.component
        f = self.slave._functions
        self._get_real, self._set_real, self._do_step = f["fmi2GetReal"], f["fmi2SetReal"], f["fmi2DoStep"]
        self.fresh = True

    def buffer(self, names):
        """``(vr_array, value_array, n)`` for fast get/set of these Real variables."""
        vrs = _vrs(self.md, names)
        n = len(vrs)
        return (c_uint * n)(*vrs), (c_double * n)(), n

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


def controller_parameters(scenario: Scenario, learning: bool, memory_file: str = "") -> dict:
    """The controller FMU's parameters for a scenario."""
    t, g, grid, ref = scenario.target, scenario.gains, scenario.grid, scenario.trajectory
    p = {}
    for name, values in (("M_m", t.inertia), ("C_m", t.damping), ("K_m", t.stiffness),
                         ("k1", g.k1), ("a", g.a), ("alpha", g.alpha), ("beta", g.beta)):
        for i, value in enumerate(values):
            p[f"{name}[{i + 1}]"] = float(value)
    p.update({"lead": g.lead, "step_size": grid.step_size, "samples": grid.samples,
              "learning": bool(learning), "use_builtin_reference": True,
              "memory_file": memory_file})
    for name in scenario.data["trajectory"]:
        p[f"reference.{name}"] = getattr(ref, name)
    return p


def plant_parameters(scenario: Scenario, contact_height: float) -> dict:
    """The plant FMU's parameters for one trial of a scenario."""
    r, env = scenario.robot, scenario.environment_for(contact_height)
    p = {name: getattr(r, name) for name in ("m1", "m2", "m3", "a2", "a3", "gravity",
                                             "coulomb_velocity")}
    p["substeps"] = r.substeps
    for i in range(3):
        p[f"viscous_friction[{i + 1}]"] = r.viscous_friction[i]
        p[f"coulomb_friction[{i + 1}]"] = r.coulomb_friction[i]
    p["environment.contact_stiffness"] = env.contact_stiffness
    p["environment.contact_height"] = env.contact_height
    p["environment.contact_damping"] = env.contact_damping
    for i, value in enumerate(scenario.trajectory.initial_position()):
        p[f"X0[{i + 1}]"] = value
    return p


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
    """

    def __init__(self, controller_fmu, plant_fmu, controller_name: str = "controller",
                 plant_name: str = "plant", algorithm: str = "gauss-seidel",
                 memory_file: str = ""):
        if algorithm not in ("gauss-seidel", "jacobi"):
            raise ValueError(f"algorithm must be 'gauss-seidel' or 'jacobi', got {algorithm!r}")
        self.algorithm = algorithm
        self.memory_file = memory_file
        self.logger = _Logger()
        self.controller = _Fmu(controller_fmu, controller_name, self.logger)
        try:
            self.plant = _Fmu(plant_fmu, plant_name, self.logger)
        except Exception:
            self.controller.close()
            raise
        c, p = self.controller, self.plant
        self._plant_out = p.buffer(_vec("X") + _vec("Xdot") + _vec("F"))
        self._plant_acc = p.buffer(_vec("Xddot"))
        self._plant_in = p.buffer(_vec("T"))
        self._ctrl_in = c.buffer(_vec("X") + _vec("Xdot") + _vec("F"))
        self._ctrl_out = c.buffer(_vec("T") + _vec("z") + _vec("m"))

    def run_trial(self, scenario: Scenario, trial: int, contact_height: float,
                  learning: bool | None = None, samples: int | None = None) -> TrialRecord:
        """Run one trial (or its first ``samples`` samples: a trial cut short)."""
        learning = scenario.learning if learning is None else learning
        grid = scenario.grid
        h, n_total = grid.step_size, grid.samples
        n = n_total if samples is None else int(samples)
        c, p = self.controller, self.plant
        c.start(controller_parameters(scenario, learning, self.memory_file), grid.duration)
        p.start(plant_parameters(scenario, contact_height), grid.duration)
        rec = TrialRecord.empty(trial, n, h, contact_height)
        noise = MeasurementNoise(scenario.noise, scenario.seed, trial, n_total)
        X, Xd, Xdd, F, T, Z, M = rec.X, rec.Xdot, rec.Xddot, rec.F, rec.T, rec.z, rec.m
        plant_out, plant_acc, plant_in = self._plant_out, self._plant_acc, self._plant_in
        ctrl_in, ctrl_out = self._ctrl_in, self._ctrl_out
        jacobi = self.algorithm == "jacobi"
        torque = [0.0, 0.0, 0.0]
        start = time.perf_counter()
        for j in range(n):
            t = j * h
            y = p.get(plant_out)
            X[j], Xd[j], F[j] = y[0:3], y[3:6], y[6:9]
            if noise.active:
                mx, mxd, mf = noise.apply(j, y[0:3], y[3:6], y[6:9])
                c.set(ctrl_in, mx + mxd + mf)
            else:
                c.set(ctrl_in, y)
            if jacobi:
                p.set(plant_in, torque)          # T_{j-1}: exchanged at t_j, before the steps
                Xdd[j] = p.get(plant_acc)[0:3]
                c.step(t, h)
                p.step(t, h)
                u = c.get(ctrl_out)
                torque = u[0:3]
            else:
                c.step(t, h)
                u = c.get(ctrl_out)
                p.set(plant_in, u)
                Xdd[j] = p.get(plant_acc)[0:3]
                p.step(t, h)
            T[j], Z[j], M[j] = u[0:3], u[3:6], u[6:9]
        rec.wall_time_s = time.perf_counter() - start
        rec.completed = n == n_total
        rec.extra["controller_trial_index"] = c.get_integer("trial")
        return rec

    def close(self):
        self.controller.close()
        self.plant.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
