"""Random FMI calls in random order never kill the host (a subprocess fuzz through fmpy).

``python tests/test_host_fuzz.py OUT.json SEED FMU...`` loads each FMU with fmpy and makes
at least 2 500 calls of randomly chosen FMI 2 functions with random arguments: value
references of every type and unknown ones, values including NaN, inf, 1e300, extreme
integers, non-UTF-8 and printf-like strings, communication points and steps (whole
multiples of the grid, others, NaN, negative, zero), FMU states of the instance, freed
ones, foreign memory and deserialized random bytes, every status kind, and free +
instantiate with the same or another name. Every pointer it passes is valid (arrays as
long as the count says). It records every status; the test checks that the process ended
normally, that no call answered fmi2Fatal or anything but OK, Warning, Discard and Error,
and that the calls reached both good and refused answers.
"""
from __future__ import annotations

import ctypes
from ctypes import byref, c_char_p, c_double, c_int, c_size_t, c_uint, c_void_p
import json
import math
import os
from pathlib import Path
import random
import subprocess
import sys

CALLS_PER_FMU = 2500
HERE = Path(__file__).resolve()
H = 1.0 / 244.0
REALS = [0.0, -0.0, 1.0, -1.0, 0.5, 2.017, H, 1e-300, 1e300, -1e300, math.nan, math.inf, -math.inf,
         1e-9, 5e-7, 123.456]
INTEGERS = [0, 1, 2, 3, -1, 5, 20, 60, 239, 240, 300, 2**31 - 1, -2**31, 10_000_001]
STRINGS = [b"", b"m.json", b"x y.json", b"%s%n%d%x.json", b"\xff\xfe\xfd", b"\xc3", b"caf\xc3\xa9.json",
           b".", b"a" * 300, b"m.json.lock", b"\xe4\xb8\xad.json"]


class Fuzzer:
    def __init__(self, path, rng):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave
        from lic.master import _Logger

        self.rng = rng
        self.md = read_model_description(path)
        self.unzipdir = extract(path)
        self.logger = _Logger()
        self.FMU2Slave = FMU2Slave
        self.variables = [(v.valueReference, v.type) for v in self.md.modelVariables]
        self.slave = None
        self.instances = []         # live components of this FMU
        self.states = []            # (component, state pointer) made and maybe freed
        self.statuses = {}
        self.calls = 0
        self.names = ["fuzz-a", "fuzz-b", "fuzz-a"]
        self.load()

    def load(self):
        self.slave = self.FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzipdir,
                                    modelIdentifier=self.md.coSimulation.modelIdentifier,
                                    instanceName="fuzz")
        self.dll = self.slave.dll
        for name in ("fuzz-a", "fuzz-b"):
            self.logger.register(name)

    def record(self, name, status):
        self.calls += 1
        self.statuses.setdefault(name, {}).setdefault(str(status), 0)
        self.statuses[name][str(status)] += 1

    def f(self, name, restype=c_int):
        function = getattr(self.dll, name)
        function.restype = restype
        function.argtypes = None
        return function

    # -- random arguments --------------------------------------------------------------------
    def component(self):
        if not self.instances or self.rng.random() < 0.01:
            return c_void_p(None)
        return c_void_p(self.rng.choice(self.instances))

    def references(self, kind=None):
        n = self.rng.choice([0, 1, 1, 2, 3, 3, 9])
        of_kind = [vr for vr, t in self.variables if t == kind] or [vr for vr, _ in self.variables]
        out = []
        for _ in range(n):
            r = self.rng.random()
            if r < 0.05:
                out.append(self.rng.choice([len(self.variables), 4000000000, 99999]))
            elif r < 0.15 or kind is None:
                out.append(self.rng.choice(self.variables)[0])
            else:
                out.append(self.rng.choice(of_kind))
        return (c_uint * max(n, 1))(*out), c_size_t(n), n

    def real(self):
        return self.rng.choice(REALS) if self.rng.random() < 0.7 else self.rng.uniform(-10, 10)

    def step_size(self):
        return self.rng.choice([H, H, H, 2 * H, 3 * H, 4 * H, 0.004098361, 1000 * H, 0.01, 0.0, -H, math.nan,
                                math.inf, 1e-12, 2.5 * H])

    # -- one random call ---------------------------------------------------------------------
    def one(self):
        rng = self.rng
        op = rng.choice(["instantiate", "free", "setup", "enter", "exit", "initialise", "step", "step",
                         "step", "step", "step", "step", "terminate", "reset", "get", "get", "set", "set",
                         "set", "state", "serialize", "logging", "status", "unsupported"])
        getattr(self, "op_" + op)()

    def op_initialise(self):
        """The calls of a normal start, each one recorded (random sets in between)."""
        for op in ("reset", "setup", "set", "enter", "set", "exit"):
            if op != "set" or self.rng.random() < 0.3:
                getattr(self, "op_" + op)()

    def op_instantiate(self):
        if len(self.instances) >= 2:
            return
        callbacks = self.logger.callbacks
        f = self.f("fmi2Instantiate", c_void_p)
        name = self.rng.choice(self.names).encode()
        uri = Path(self.unzipdir, "resources").as_uri().encode()
        c = f(c_char_p(name), c_int(self.rng.choice([1, 1, 1, 0])), c_char_p(self.md.guid.encode()),
              c_char_p(uri), byref(callbacks), c_int(0), c_int(self.rng.random() < 0.2))
        self.record("fmi2Instantiate", "NULL" if not c else "instance")
        if c:
            self.instances.append(c)

    def op_free(self):
        if not self.instances or self.rng.random() < 0.5:
            return
        c = self.instances.pop(self.rng.randrange(len(self.instances)))
        self.f("fmi2FreeInstance", None)(c_void_p(c))
        self.states = [(owner, s) for owner, s in self.states if owner != c]
        self.record("fmi2FreeInstance", "done")

    def op_setup(self):
        rng = self.rng
        status = self.f("fmi2SetupExperiment")(self.component(), c_int(rng.random() < 0.5), c_double(self.real()),
                                               c_double(rng.choice([0.0, 0.0, 1.0, math.nan])),
                                               c_int(rng.random() < 0.5), c_double(self.real()))
        self.record("fmi2SetupExperiment", status)

    def op_enter(self):
        self.record("fmi2EnterInitializationMode", self.f("fmi2EnterInitializationMode")(self.component()))

    def op_exit(self):
        self.record("fmi2ExitInitializationMode", self.f("fmi2ExitInitializationMode")(self.component()))

    def op_step(self):
        t = self.rng.choice([0.0, H, 10 * H, math.nan, -1.0, 1e300])
        status = self.f("fmi2DoStep")(self.component(), c_double(t), c_double(self.step_size()), c_int(1))
        self.record("fmi2DoStep", status)

    def op_terminate(self):
        self.record("fmi2Terminate", self.f("fmi2Terminate")(self.component()))

    def op_reset(self):
        self.record("fmi2Reset", self.f("fmi2Reset")(self.component()))

    def op_get(self):
        kind = self.rng.choice(["Real", "Integer", "Boolean", "String"])
        vrs, n, count = self.references(kind)
        array = {"Real": c_double, "Integer": c_int, "Boolean": c_int, "String": c_char_p}[kind] * max(count, 1)
        status = self.f(f"fmi2Get{kind}")(self.component(), vrs, n, array())
        self.record(f"fmi2Get{kind}", status)

    def op_set(self):
        rng = self.rng
        kind = rng.choice(["Real", "Real", "Integer", "Boolean", "String"])
        vrs, n, count = self.references(kind)
        if kind == "Real":
            values = (c_double * max(count, 1))(*[self.real() for _ in range(count)])
        elif kind == "Integer":
            values = (c_int * max(count, 1))(*[rng.choice(INTEGERS) for _ in range(count)])
        elif kind == "Boolean":
            values = (c_int * max(count, 1))(*[rng.choice([0, 1, 2, -1]) for _ in range(count)])
        else:
            values = (c_char_p * max(count, 1))(*[rng.choice(STRINGS) for _ in range(count)])
        status = self.f(f"fmi2Set{kind}")(self.component(), vrs, n, values)
        self.record(f"fmi2Set{kind}", status)

    def state_pointer(self):
        r = self.rng.random()
        if r < 0.6 and self.states:
            return c_void_p(self.rng.choice(self.states)[1])
        if r < 0.8:
            self._garbage = ctypes.create_string_buffer(bytes(self.rng.randrange(256) for _ in range(64)))
            return c_void_p(ctypes.addressof(self._garbage))
        return c_void_p(None)

    def op_state(self):
        rng = self.rng
        r = rng.random()
        c = self.component()
        if r < 0.35:
            state = c_void_p()
            status = self.f("fmi2GetFMUstate")(c, byref(state))
            if status == 0 and state.value:
                self.states.append((c.value, state.value))
            self.record("fmi2GetFMUstate", status)
        elif r < 0.7:
            self.record("fmi2SetFMUstate", self.f("fmi2SetFMUstate")(c, self.state_pointer()))
        else:
            pointer = self.state_pointer()
            freed = pointer.value
            status = self.f("fmi2FreeFMUstate")(c, byref(pointer))
            if status == 0 and freed and self.rng.random() < 0.7:  # the rest: kept, to try again
                self.states = [(o, s) for o, s in self.states if s != freed]
            self.record("fmi2FreeFMUstate", status)

    def op_serialize(self):
        rng = self.rng
        c = self.component()
        pointer = self.state_pointer()
        size = c_size_t(0)
        status = self.f("fmi2SerializedFMUstateSize")(c, pointer, byref(size))
        self.record("fmi2SerializedFMUstateSize", status)
        data = None
        if status == 0 and size.value:
            buffer = ctypes.create_string_buffer(size.value)
            asked = size.value if rng.random() < 0.8 else size.value + rng.choice([-1, 1])
            status = self.f("fmi2SerializeFMUstate")(c, pointer, buffer, c_size_t(min(asked, size.value)))
            self.record("fmi2SerializeFMUstate", status)
            if status == 0:
                data = bytearray(buffer.raw)
        if data is None or rng.random() < 0.3:
            data = bytearray(rng.randrange(256) for _ in range(rng.randrange(0, 80)))
        elif rng.random() < 0.5:
            for _ in range(rng.randrange(1, 4)):
                data[rng.randrange(len(data))] = rng.randrange(256)
        state = c_void_p()
        blob = ctypes.create_string_buffer(bytes(data), max(len(data), 1))
        status = self.f("fmi2DeSerializeFMUstate")(c, blob, c_size_t(len(data)), byref(state))
        if status == 0 and state.value:
            self.states.append((c.value, state.value))
        self.record("fmi2DeSerializeFMUstate", status)

    def op_logging(self):
        rng = self.rng
        categories = [b"logAll", b"logStatusError", b"nonsense", b""]
        n = rng.randrange(0, 4)
        array = (c_char_p * max(n, 1))(*[rng.choice(categories) for _ in range(n)])
        status = self.f("fmi2SetDebugLogging")(self.component(), c_int(rng.random() < 0.5), c_size_t(n), array)
        self.record("fmi2SetDebugLogging", status)

    def op_status(self):
        rng = self.rng
        kind = c_int(rng.choice([0, 1, 2, 3, 7, -1]))
        name, ctype = rng.choice([("fmi2GetStatus", c_int), ("fmi2GetRealStatus", c_double),
                                  ("fmi2GetIntegerStatus", c_int), ("fmi2GetBooleanStatus", c_int),
                                  ("fmi2GetStringStatus", c_char_p)])
        value = ctype()
        self.record(name, self.f(name)(self.component(), kind, byref(value)))

    def op_unsupported(self):
        vrs, n, count = self.references("Real")
        values = (c_double * max(count, 1))()
        orders = (c_int * max(count, 1))()
        name = self.rng.choice(["fmi2GetDirectionalDerivative", "fmi2SetRealInputDerivatives",
                                "fmi2GetRealOutputDerivatives", "fmi2CancelStep"])
        f, c = self.f(name), self.component()
        if name == "fmi2GetDirectionalDerivative":
            status = f(c, vrs, n, vrs, n, values, values)
        elif name == "fmi2CancelStep":
            status = f(c)
        else:
            status = f(c, vrs, n, orders, values)
        self.record(name, status)

    def finish(self):
        for c in self.instances:
            self.f("fmi2FreeInstance", None)(c_void_p(c))
        self.instances = []


def main(out, seed, *fmus):
    os.chdir(Path(out).parent)     # memory files the calls may name are written here
    report = {}
    for k, path in enumerate(fmus):
        rng = random.Random(int(seed) + k)
        fuzz = Fuzzer(path, rng)
        fuzz.op_instantiate()
        while fuzz.calls < CALLS_PER_FMU:
            fuzz.one()
        fuzz.finish()
        report[Path(path).stem] = {"calls": fuzz.calls, "statuses": fuzz.statuses,
                                   "messages": len(fuzz.logger.messages)}
    Path(out).write_text(json.dumps(report))


# -- the test --------------------------------------------------------------------------------
def test_random_fmi_calls_never_kill_the_host(fmus, tmp_path):
    out = tmp_path / "fuzz.json"
    proc = subprocess.run([sys.executable, str(HERE), str(out), "20261215", str(fmus["controller"]),
                           str(fmus["plant"])], capture_output=True, text=True, timeout=1200)
    assert proc.returncode == 0, f"host ended with {proc.returncode}\n{proc.stderr[-4000:]}"
    report = json.loads(out.read_text())
    assert set(report) == {"LearningImpedanceController", "ScaraPlant"}
    for fmu, r in report.items():
        assert r["calls"] >= 2000, fmu
        seen = {s for function, counts in r["statuses"].items() if function != "fmi2Instantiate"
                for s in counts if s not in ("done",)}
        assert seen <= {"0", "1", "2", "3"}, (fmu, r["statuses"])          # never fmi2Fatal
        assert {"0", "3"} <= seen, (fmu, r["statuses"])                    # good and refused calls
        assert r["statuses"]["fmi2DoStep"].get("0", 0) > 20, r["statuses"]["fmi2DoStep"]
        assert r["messages"] > 0


if __name__ == "__main__":
    main(*sys.argv[1:])
