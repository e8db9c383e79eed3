"""No call sequence kills the host: bad calls answer fmi2Error (or Discard) with a message.

Each case runs in its own fmpy process (``python tests/test_host_bad_calls.py CASE ...``,
raw ctypes calls of the FMI functions, a logger callback) that prints the statuses and the
logged messages as JSON; the test checks the statuses, the messages, that the instance is
still usable afterwards, and that the process ended normally. With pythonfmu's binary the
first cases killed the process (two fmi2Fatal answers in one instance: SIGSEGV;
``fmi2SetString`` with non-UTF-8 bytes: SIGSEGV; the plant's ``T = 1e300`` three times:
SIGILL), and the others answered fmi2OK and ignored the call.
"""
from __future__ import annotations

import ctypes
from ctypes import byref, c_char_p, c_double, c_int, c_size_t, c_uint, c_void_p
import json
import math
from pathlib import Path
import subprocess
import sys

import pytest

OK, WARNING, DISCARD, ERROR, FATAL = 0, 1, 2, 3, 4
H = 1.0 / 244.0
HERE = Path(__file__).resolve()


# -- the host process -----------------------------------------------------------------------
class Raw:
    """One FMU instance through fmpy's library handle, every status returned, not raised."""

    def __init__(self, path, name):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave
        from lic.master import _Logger

        self.md = read_model_description(path)
        self.logger = _Logger(name)
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=extract(path), instanceName=name,
                             modelIdentifier=self.md.coSimulation.modelIdentifier)
        self.fmu.instantiate(callbacks=self.logger.callbacks, loggingOn=False)
        self.c = c_void_p(self.fmu.component)
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.dll = self.fmu.dll
        self.statuses = []

    def call(self, name, *args):
        f = getattr(self.dll, name)
        f.restype = c_int
        status = f(self.c, *args)
        self.statuses.append(status)
        return status

    def reals(self, names):
        return (c_uint * len(names))(*[self.vr[n] if isinstance(n, str) else n for n in names])

    def set_real(self, names, values):
        return self.call("fmi2SetReal", self.reals(names), c_size_t(len(names)),
                         (c_double * len(values))(*values))

    def get_real(self, names):
        out = (c_double * len(names))()
        status = self.call("fmi2GetReal", self.reals(names), c_size_t(len(names)), out)
        return status, list(out)

    def set_integer(self, names, values):
        return self.call("fmi2SetInteger", self.reals(names), c_size_t(len(names)),
                         (c_int * len(values))(*values))

    def step(self, t, h):
        return self.call("fmi2DoStep", c_double(t), c_double(h), c_int(1))

    def initialise(self, parameters=()):
        self.call("fmi2SetupExperiment", c_int(0), c_double(0.0), c_double(0.0), c_int(0), c_double(0.0))
        for name, value in parameters:
            (self.set_integer if isinstance(value, int) else self.set_real)([name], [value])
        self.call("fmi2EnterInitializationMode")
        return self.call("fmi2ExitInitializationMode")

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


def case_unknown_value_reference(c, p):
    out = {"get": [c.get_real([99999])[0] for _ in range(2)],
           "set": [c.set_real([99999], [1.0]) for _ in range(2)]}
    c.initialise()
    out["step_after"] = c.step(0.0, H)
    return out


def case_set_an_output(c, p):
    out = {"before_init": c.set_real(["T[1]"], [5.0])}
    c.initialise()
    out["twice"] = [c.set_real(["T[1]"], [5.0]) for _ in range(2)]
    out["step_after"] = c.step(0.0, H)
    out["T1"] = c.get_real(["T[1]"])[1][0]
    return out


def case_non_utf8_string(c, p):
    vr = c.reals(["memory_file"])
    bad = (c_char_p * 1)(b"\xff\xfe not utf-8 \xc3")
    out = {"set": [c.call("fmi2SetString", vr, c_size_t(1), bad) for _ in range(3)]}
    value = (c_char_p * 1)()
    out["get"] = c.call("fmi2GetString", vr, c_size_t(1), value)
    out["value"] = value[0].decode()
    out["init"] = c.initialise()
    return out


def case_garbage_state(c, p):
    c.initialise()
    garbage = ctypes.create_string_buffer(b"\x01" * 64)     # valid memory, not a state
    size = c_size_t(0)
    pointer = c_void_p(ctypes.addressof(garbage))
    out = {"set": [c.call("fmi2SetFMUstate", pointer) for _ in range(2)],
           "size": c.call("fmi2SerializedFMUstateSize", pointer, byref(size)),
           "free": c.call("fmi2FreeFMUstate", byref(pointer))}
    state = c_void_p()
    text = b"not a state at all"
    out["deserialize_garbage"] = c.call("fmi2DeSerializeFMUstate", c_char_p(text), c_size_t(len(text)),
                                        byref(state))
    shape = b'{"variables": {"k1[1]": "fast"}, "core": {"version": 99}}'
    out["deserialize_json"] = c.call("fmi2DeSerializeFMUstate", c_char_p(shape), c_size_t(len(shape)),
                                     byref(state))
    out["set_unusable"] = c.call("fmi2SetFMUstate", state)
    out["free_unusable"] = c.call("fmi2FreeFMUstate", byref(state))
    out["step_after"] = c.step(0.0, H)             # not initialised any more: refused
    out["reset"] = c.call("fmi2Reset")
    out["init_again"] = c.initialise()
    out["step_again"] = c.step(0.0, H)
    return out


def case_nan_time_or_step(c, p):
    c.initialise()
    out = {"nan_t": c.step(math.nan, H), "nan_h": c.step(0.0, math.nan), "inf_h": c.step(0.0, math.inf),
           "zero_h": c.step(0.0, 0.0), "negative_h": c.step(0.0, -H)}
    out["step_after"] = c.step(0.0, H)
    return out


def case_step_after_terminate(c, p):
    c.initialise()
    c.step(0.0, H)
    out = {"terminate": c.call("fmi2Terminate")}
    out["steps"] = [c.step(H, H) for _ in range(3)]
    out["set_input"] = c.set_real(["X[1]"], [0.1])
    out["reset"] = c.call("fmi2Reset")
    out["init"] = c.initialise()
    out["step_again"] = c.step(0.0, H)
    return out


def case_fixed_parameter_after_initialisation(c, p):
    c.initialise()
    out = {"beta": c.set_real(["beta[1]"], [1.2]), "samples": c.set_integer(["samples"], [100]),
           "mixed": c.set_real(["X[1]", "beta[2]"], [0.3, 0.4])}
    out["beta_now"] = c.get_real(["beta[1]"])[1][0]
    out["X1_now"] = c.get_real(["X[1]"])[1][0]       # nothing of the refused request was set
    out["input"] = c.set_real(["X[1]"], [0.2])       # inputs stay settable
    out["reset"] = c.call("fmi2Reset")
    out["after_reset"] = c.set_real(["beta[1]"], [1.2])
    out["init"] = c.initialise()
    out["beta_after"] = c.get_real(["beta[1]"])[1][0]
    return out


def case_plant_overflowing_torque(c, p):
    p.initialise()
    before = p.get_real(["X[1]", "X[2]", "X[3]"])[1]
    out = {"steps": []}
    for t in (1e300, math.inf, 1e300, 1e300):
        p.set_real(["T[1]", "T[2]", "T[3]"], [t, t, t])
        out["steps"].append(p.step(0.0, H))
    out["unchanged"] = p.get_real(["X[1]", "X[2]", "X[3]"])[1] == before
    p.set_real(["T[1]", "T[2]", "T[3]"], [0.0, 0.0, 0.0])
    out["step_after"] = p.step(0.0, H)
    return out


def case_stale_and_null_instance(c, p):
    c.initialise()
    dll = c.dll
    dll.fmi2DoStep.restype = c_int
    out = {"null": dll.fmi2DoStep(c_void_p(None), c_double(0.0), c_double(H), c_int(1))}
    stale = c_void_p(c.fmu.component)
    c.fmu.terminate()
    dll.fmi2FreeInstance(stale)                      # (fmpy's freeInstance would unload the library)
    out["stale"] = dll.fmi2DoStep(stale, c_double(0.0), c_double(H), c_int(1))
    dll.fmi2FreeInstance(stale)                      # a second free: ignored
    c.fmu.instantiate(callbacks=c.logger.callbacks)  # the name is free again
    c.c = c_void_p(c.fmu.component)
    out["again"] = c.initialise()
    return out


CASES = {name[5:]: f for name, f in globals().items() if name.startswith("case_")}


def main(case, controller, plant, out):
    c, p = Raw(controller, f"bad-calls-{case}"), Raw(plant, f"bad-calls-{case}-plant")
    result = CASES[case](c, p)
    result["statuses"] = sorted(set(c.statuses) | set(p.statuses))
    result["messages"] = c.logger.messages + p.logger.messages
    for fmu in (c, p):
        try:
            fmu.close()
        except Exception:   # noqa: BLE001 - a case may leave an instance terminated
            pass
    Path(out).write_text(json.dumps(result))


# -- the tests -------------------------------------------------------------------------------
def run_case(fmus, case, tmp_path):
    out = tmp_path / "result.json"
    proc = subprocess.run([sys.executable, str(HERE), case, str(fmus["controller"]), str(fmus["plant"]),
                           str(out)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, f"host ended with {proc.returncode}\n{proc.stdout[-3000:]}{proc.stderr[-3000:]}"
    result = json.loads(out.read_text())
    assert FATAL not in result["statuses"] and set(result["statuses"]) <= {OK, WARNING, DISCARD, ERROR}
    return result


def logged(result, *words):
    return any(all(w in m for w in words) for m in result["messages"])


def test_unknown_value_references_are_errors(fmus, tmp_path):
    r = run_case(fmus, "unknown_value_reference", tmp_path)
    assert r["get"] == [ERROR, ERROR] and r["set"] == [ERROR, ERROR] and r["step_after"] == OK
    assert logged(r, "Error", "fmi2GetReal: unknown value reference 99999")
    assert logged(r, "Error", "fmi2SetReal: unknown value reference 99999", "nothing was set")


def test_setting_an_output_is_an_error(fmus, tmp_path):
    r = run_case(fmus, "set_an_output", tmp_path)
    assert r["before_init"] == ERROR and r["twice"] == [ERROR, ERROR] and r["step_after"] == OK
    assert r["T1"] != 5.0
    assert logged(r, "fmi2SetReal: T[1] cannot be set: it is an output")


def test_a_string_that_is_not_utf8_is_an_error(fmus, tmp_path):
    r = run_case(fmus, "non_utf8_string", tmp_path)
    assert r["set"] == [ERROR] * 3 and r["get"] == OK and r["value"] == "" and r["init"] == OK
    assert logged(r, "the value for memory_file is not valid UTF-8")


def test_garbage_and_unusable_fmu_states_are_errors(fmus, tmp_path):
    r = run_case(fmus, "garbage_state", tmp_path)
    assert r["set"] == [ERROR, ERROR] and r["size"] == ERROR and r["free"] == ERROR
    assert logged(r, "fmi2SetFMUstate: the FMUstate", "is not an FMU state of this FMU")
    assert r["deserialize_garbage"] == ERROR and logged(r, "fmi2DeSerializeFMUstate", "JSONDecodeError")
    assert r["deserialize_json"] == OK and r["set_unusable"] == ERROR and r["free_unusable"] == OK
    assert logged(r, "fmi2SetFMUstate: the state cannot be restored")
    assert r["step_after"] == DISCARD                 # refused with the reason, no crash
    assert r["reset"] == OK and r["init_again"] == OK and r["step_again"] == OK


def test_nan_or_non_positive_time_and_step_are_errors(fmus, tmp_path):
    r = run_case(fmus, "nan_time_or_step", tmp_path)
    assert [r[k] for k in ("nan_t", "nan_h", "inf_h", "zero_h", "negative_h")] == [ERROR] * 5
    assert r["step_after"] == OK
    assert logged(r, "fmi2DoStep: currentCommunicationPoint = nan", "must be finite numbers")
    assert logged(r, "fmi2DoStep: communicationStepSize = 0 must be > 0")


def test_a_step_after_terminate_is_an_error(fmus, tmp_path):
    r = run_case(fmus, "step_after_terminate", tmp_path)
    assert r["terminate"] == OK and r["steps"] == [ERROR] * 3 and r["set_input"] == ERROR
    assert logged(r, "fmi2DoStep: the instance is terminated (call fmi2Reset to run again)")
    assert r["reset"] == OK and r["init"] == OK and r["step_again"] == OK


def test_a_fixed_parameter_after_initialisation_is_an_error(fmus, tmp_path):
    r = run_case(fmus, "fixed_parameter_after_initialisation", tmp_path)
    assert r["beta"] == ERROR and r["samples"] == ERROR and r["mixed"] == ERROR
    assert logged(r, "fmi2SetReal: beta[1] cannot be set: it is a fixed parameter")
    assert logged(r, "fmi2SetInteger: samples cannot be set: it is a fixed parameter")
    assert r["beta_now"] == 1.5 and r["X1_now"] == 0.0        # nothing was set
    assert r["input"] == OK and r["reset"] == OK and r["after_reset"] == OK and r["init"] == OK
    assert r["beta_after"] == 1.2


def test_an_overflowing_torque_is_discarded_by_the_plant(fmus, tmp_path):
    r = run_case(fmus, "plant_overflowing_torque", tmp_path)
    assert r["steps"] == [DISCARD] * 4 and r["unchanged"] and r["step_after"] == OK
    assert logged(r, "the plant stays at t") and logged(r, "non-finite input T")


def test_a_null_or_freed_instance_is_an_error(fmus, tmp_path):
    r = run_case(fmus, "stale_and_null_instance", tmp_path)
    assert r["null"] == ERROR and r["stale"] == ERROR and r["again"] == OK


if __name__ == "__main__":
    main(*sys.argv[1:])
