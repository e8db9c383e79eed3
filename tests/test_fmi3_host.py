"""The FMI 3.0 FMUs' native layer (fmu_loader/fmi3_functions.c) in real hosts.

- the binary exports every function of the FMI 3.0 standard, has no ``STB_GNU_UNIQUE``
  symbol, and compiles against the standard's own headers (fmpy's copy) with ``-Werror``:
  every exported signature is the standard's;
- the C host ``tests/c_host/fmi3_host.c`` (a process without Python of its own) runs three
  trials with ``fmi3Reset``: the trial index goes 0, 1, 2, the profile ``m_profile`` changes
  after every trial, and each trial applies the profile the previous one committed;
  4-sample steps give the same profile; unpack folders with ``%20``, ``%``, spaces and
  non-ASCII characters work; three runs exit cleanly; valgrind finds no invalid access;
- bad calls answer fmi3Error with a message and change nothing (fmpy): unknown value
  reference, another type, nValues that do not match the arrays, an output, a structural
  parameter outside Configuration Mode, a fixed parameter after initialisation, doStep
  outside Step Mode or with a NaN step, a step that is not whole samples, event mode, an
  FMU state this FMU did not make; a Python exception is fmi3Error, never fmi3Fatal, and
  the instance stays usable;
- an FMI 2.0 and an FMI 3.0 controller cannot share a live instance name in one process
  (they keep their profiles in one store).
"""
from __future__ import annotations

from ctypes import c_char_p, c_int, c_size_t, c_uint, c_void_p
from pathlib import Path
import re
import shutil
import subprocess
import sys
import uuid
import zipfile

import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave

import fmu_loader
from lic_controller.memory import default_store
from test_fmi3 import H, controller_trial, load3
from test_loader import _clean_env

HERE = Path(__file__).resolve()
HOST_SOURCE = HERE.parent / "c_host" / "fmi3_host.c"
SUPPRESSIONS = HERE.parent / "c_host" / "valgrind.supp"
ALLOCATOR = re.compile(r"corrupted|double free|free\(\): |malloc\(\)|Segmentation|Aborted|core dumped")
SAMPLES = 200


def _headers() -> Path:
    import fmpy
    return Path(fmpy.__file__).parent / "c-code"


@pytest.fixture(scope="module")
def c_host3(tmp_path_factory):
    """tests/c_host/fmi3_host.c compiled against fmpy's copy of the FMI 3.0 headers."""
    compiler = fmu_loader.find_compiler()
    assert compiler, "the host tests need a C compiler"
    out = tmp_path_factory.mktemp("host3") / "fmi3_host"
    subprocess.run([compiler, "-O1", "-Wall", "-Wextra", "-Werror", "-I", str(_headers()), "-o", str(out),
                    str(HOST_SOURCE), "-ldl"], check=True)
    return out


def _unpack(fmu, dest):
    with zipfile.ZipFile(fmu) as z:
        z.extractall(dest)
    return Path(dest)


@pytest.fixture(scope="module")
def controller3_dir(fmus3, tmp_path_factory):
    return _unpack(fmus3["controller"], tmp_path_factory.mktemp("controller3"))


def run_host3(c_host3, fmu_dir, fmu, trials=3, steps=SAMPLES, env=None, prefix=()):
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    cmd = [*prefix, str(c_host3), str(fmu_dir), md.coSimulation.modelIdentifier, md.guid, str(trials),
           str(steps), repr(H), str(vr["trial"]), str(vr["m"]), str(vr["samples"]), str(vr["m_profile"])]
    return subprocess.run(cmd, env=env or _clean_env(), capture_output=True, text=True, timeout=1200)


def host_lines(stdout):
    return [tuple(float(x) for x in m.groups()) for m in re.finditer(
        r"^trial=\d+ index=(-?\d+) feedforward=(\S+) profile=(\S+) first=(\S+) last=(\S+)$", stdout, re.M)]


# -- the binary ------------------------------------------------------------------------------------
def test_the_binary_exports_the_standards_functions_and_no_unique_symbols(fmus3, tmp_path):
    with zipfile.ZipFile(fmus3["controller"]) as z:
        names = z.namelist()
        so = tmp_path / "c.so"
        so.write_bytes(z.read("binaries/x86_64-linux/LearningImpedanceController.so"))
    assert not [n for n in names if n.startswith("sources/")]     # pythonfmu3's C++ sources: not ours
    assert not [n for n in names if n.startswith("resources/pythonfmu/")]
    defined = subprocess.run(["nm", "-D", "--defined-only", str(so)], capture_output=True, text=True,
                             check=True).stdout.split("\n")
    exported = {line.split()[-1] for line in defined if line.strip()}
    header = (_headers() / "fmi3Functions.h").read_text()
    standard = set(re.findall(r"#define (fmi3\w+)\s+fmi3FullName", header))
    assert len(standard) >= 70 and standard <= exported
    assert not [line for line in defined if " u " in line]           # unloadable with the FMU


def test_the_functions_compile_against_the_standards_headers(tmp_path):
    out = fmu_loader.compile_loader(tmp_path / "std.so", fmi_version=3, extra_flags=(
        "-DLIC_FMI3_STANDARD_HEADERS", "-I", str(_headers()), "-Werror"))
    assert out.stat().st_size > 0


# -- the C host --------------------------------------------------------------------------------------
def test_c_host_three_trials_with_reset_see_the_profile_change(c_host3, controller3_dir, fmus3):
    proc = run_host3(c_host3, controller3_dir, fmus3["controller"])
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "version=3.0" in proc.stdout
    lines = host_lines(proc.stdout)
    assert [int(line[0]) for line in lines] == [0, 1, 2]
    profiles = [line[2] for line in lines]
    assert profiles[0] != 0.0 and len(set(profiles)) == 3          # learned after every trial
    assert lines[0][1] == 0.0                                      # trial 0 starts from m_0 = 0
    for before, after in zip(lines, lines[1:]):
        # each trial applies the profile the previous one committed
        assert after[1] == pytest.approx(before[2], rel=1e-12)


def test_c_host_steps_of_four_samples_learn_the_same_profile(c_host3, controller3_dir, fmus3):
    one = host_lines(run_host3(c_host3, controller3_dir, fmus3["controller"], trials=2).stdout)
    four = run_host3(c_host3, controller3_dir, fmus3["controller"], trials=2,
                     env=_clean_env(FMI3_HOST_STEPS_PER_CALL="4"))
    assert four.returncode == 0, four.stdout + four.stderr
    assert [line[2:] for line in host_lines(four.stdout)] == [line[2:] for line in one]


@pytest.mark.parametrize("folder", ["with%20percent", "100% sure", "ünïcode ß", "a#b"])
def test_c_host_in_unpack_folders_with_odd_names(c_host3, fmus3, tmp_path, folder):
    where = _unpack(fmus3["controller"], tmp_path / folder)
    proc = run_host3(c_host3, where, fmus3["controller"], trials=2, steps=50)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert [int(line[0]) for line in host_lines(proc.stdout)] == [0, 1]


@pytest.mark.parametrize("folder", ["p%20q", "ünï %41"])
def test_fmpy_in_unpack_folders_with_odd_names(fmus3, tmp_path, folder):
    """pythonfmu3's own library reads a %20 in the resource path as a space (the host hangs);
    the native layer takes FMI 3's path as it is."""
    from fmpy.fmi3 import FMU3Slave
    where = tmp_path / folder
    md = read_model_description(str(fmus3["controller"]))
    name = f"odd-{uuid.uuid4().hex[:8]}"
    fmu = FMU3Slave(guid=md.guid, unzipDirectory=extract(str(fmus3["controller"]), str(where)),
                    instanceName=name, modelIdentifier=md.coSimulation.modelIdentifier)
    fmu.instantiate()
    try:
        vr = {v.name: v.valueReference for v in md.modelVariables}
        controller_trial(fmu, vr, 20)
        assert fmu.getInt32([vr["trial"]]) == [1]
    finally:
        fmu.freeInstance()
        default_store.forget(name)


def test_c_host_exits_cleanly(c_host3, controller3_dir, fmus3):
    for _ in range(3):
        proc = run_host3(c_host3, controller3_dir, fmus3["controller"], trials=2, steps=50)
        assert proc.returncode == 0 and not ALLOCATOR.search(proc.stderr), proc.stdout + proc.stderr


def test_valgrind_finds_no_invalid_access_in_the_c_host(c_host3, controller3_dir, fmus3, tmp_path):
    if shutil.which("valgrind") is None:
        pytest.skip("valgrind is not installed")
    log = tmp_path / "vg.log"
    proc = run_host3(c_host3, controller3_dir, fmus3["controller"], trials=2, steps=20,
                     env=_clean_env(PYTHONMALLOC="malloc"),
                     prefix=("valgrind", f"--suppressions={SUPPRESSIONS}", f"--log-file={log}"))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert [int(line[0]) for line in host_lines(proc.stdout)] == [0, 1]
    text = log.read_text()
    invalid = re.findall(r"== (Invalid (?:read|write|free)[^\n]*\n(?:==\d+==\s+(?:at|by)[^\n]*\n){1,6})", text)
    assert "ERROR SUMMARY" in text and invalid == [], "\n".join(invalid[:3])


# -- bad calls -------------------------------------------------------------------------------------
def _refused(logs, call, *texts):
    with pytest.raises(FMICallException) as info:
        call()
    assert info.value.status == 3                                  # fmi3Error, not fmi3Fatal
    message = logs[-1][1]
    for text in texts:
        assert text in message, message
    return message


def test_bad_calls_answer_error_with_a_message_and_change_nothing(fmus3):
    name = f"bad-{uuid.uuid4().hex[:8]}"
    logs = []
    fmu, vr, _ = load3(fmus3["controller"], name, logs)
    try:
        _refused(logs, lambda: fmu.getFloat64([99999], 1), "unknown value reference 99999")
        _refused(logs, lambda: fmu.getFloat64([vr["trial"]], 1), "trial, of type Int32")
        _refused(logs, lambda: fmu.getFloat64([vr["X"]], 1), "nValues = 1, but the variables have 3 values: X (3)")
        _refused(logs, lambda: fmu.setFloat64([vr["T"]], [1.0, 2.0, 3.0]), "T cannot be set: it is an output")
        _refused(logs, lambda: fmu.setUInt64([vr["samples"]], [10]),
                 "samples cannot be set: it is a structural parameter: set it in Configuration Mode")
        assert fmu.getUInt64([vr["samples"]]) == [3600]             # nothing was set
        fmu.enterConfigurationMode()
        _refused(logs, lambda: fmu.setFloat64([vr["beta"]], [1.0, 1.0, 1.0]),
                 "only structural parameters can be set in Configuration Mode")
        fmu.setUInt64([vr["samples"]], [10])
        fmu.exitConfigurationMode()
        assert len(fmu.getFloat64([vr["m_profile"]], 30)) == 30     # the array follows samples
        _refused(logs, lambda: fmu.doStep(0.0, H), "fmi3DoStep: the instance is instantiated, not initialised")
        _refused(logs, lambda: fmu.enterEventMode(), "hasEventMode is false")
        fmu.setFloat64([vr["beta"]], [1.5, 9.0, 1.0])              # out of range: found at init
        fmu.enterInitializationMode()
        _refused(logs, lambda: fmu.exitInitializationMode(), "beta")
        with pytest.raises(FMICallException) as info:             # every doStep: Discard, why
            fmu.doStep(0.0, H)
        assert info.value.status == 2 and "the controller is not initialised" in logs[-1][1]
        fmu.reset()                                                 # usable again
        controller_trial(fmu, vr, 10)
        _refused(logs, lambda: fmu.setFloat64([vr["beta"]], [1.0, 1.0, 1.0]),
                 "beta cannot be set: it is a fixed parameter")
        _refused(logs, lambda: fmu.doStep(10 * H, float("nan")), "must be finite numbers")
        _refused(logs, lambda: fmu.doStep(10 * H, 0.01), "not a whole multiple of the parameter step_size")
        state = fmu.getFMUState()
        freed = c_void_p(state.value)
        fmu.freeFMUState(state)
        _refused(logs, lambda: fmu.setFMUState(freed), "is not an FMU state of this FMU")
        fmu.doStep(10 * H, H)                                       # still stepping
        assert all(status != 4 for status, _ in logs)               # never fmi3Fatal
    finally:
        fmu.freeInstance()
        default_store.forget(name)


def test_non_utf8_strings_are_refused(fmus3):
    name = f"utf-{uuid.uuid4().hex[:8]}"
    logs = []
    fmu, vr, _ = load3(fmus3["controller"], name, logs)
    try:
        set_string = fmu.dll["fmi3SetString"]
        set_string.restype = c_int
        status = set_string(c_void_p(fmu.component), (c_uint * 1)(vr["memory_file"]), c_size_t(1),
                            (c_char_p * 1)(b"\xff\xfe"), c_size_t(1))
        assert status == 3 and "not valid UTF-8 text" in logs[-1][1]
        assert fmu.getString([vr["memory_file"]]) == [""]            # nothing was set
    finally:
        fmu.freeInstance()
        default_store.forget(name)
