"""The FMI 3.0 FMUs beside the FMI 2.0 ones (issue 15), through real hosts.

- ``lic build --fmi 2,3`` builds both versions of both FMUs (FMI 3 into ``BUILD_DIR/fmi3``),
  from the same cores and the same mapping (each version's slave class is the mapping on its
  adapter, nothing more); ``fmpy validate`` passes the FMI 3 ones;
- their variables are the FMI 2 ones with the vectors as arrays of dimension 3 (units where
  the entries share one), ``samples`` a UInt64 structural parameter, the learned profile
  the output ``m_profile[3][N]``, a warm start ``warm_start`` + ``m_initial[3][N]``;
- ``lic run --fmi 3`` gives the records and learned profile of ``--fmi 2`` bit for bit
  (both orderings, with sensor noise, with paper-hardware's sensor models and Q-filter);
- ``fmpy simulate`` with its defaults runs the whole trial (every 4th sample of the
  one-sample run);
- the profile persists across ``fmi3Reset`` and across free + instantiate with a memory
  file in another process; a warm start begins with ``m_initial``; the FMU state and its
  serialisation restore in a new instance;
- ``lic export-ssp --fmi 3`` says which engines import the FMI 3 FMUs; ecos loads them but
  reads arrays as one value (refused, as that message says).
"""
from __future__ import annotations

import json
import os
from pathlib import Path
import subprocess
import sys
import uuid

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi3 import FMU3Slave

from lic.cli import main as lic_main
from lic.experiment import run_scenario
from lic.results import read_summary, read_trial
from lic.scenario import default_scenario
from lic_controller.memory import default_store

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
H = 1.0 / 244.0
SIGNALS = ("X", "Xdot", "F", "T", "z", "m", "Xddot", "X_meas", "Xdot_meas", "F_meas")
HARDWARE = {  # examples/paper-hardware.toml: encoders, differenced velocity, force sensor, Q-filter
    "sensors": {"position_resolution": [1.044e-5, 0.0, 0.0],
                "encoder_pulses_per_revolution": [0.0, 600.0, 800.0],
                "encoder_quadrature": 4, "encoder_gear_ratio": [1.0, 50.0, 50.0],
                "differentiate_position": True, "velocity_cutoff": 20.0, "force_bias": 0.5,
                "force_noise_std": 0.2, "force_cutoff": 50.0},
    "controller": {"q_cutoff": [0.5, 0.5, 0.5], "q_order": 1}}


def _name(prefix="c3"):
    return f"{prefix}-{uuid.uuid4().hex[:8]}"


def load3(path, name, logs=None):
    """An instantiated fmpy FMU3Slave, its value references and model description."""
    md = read_model_description(str(path))
    fmu = FMU3Slave(guid=md.guid, unzipDirectory=extract(str(path)), instanceName=name,
                    modelIdentifier=md.coSimulation.modelIdentifier)
    sink = logs if logs is not None else []
    fmu.instantiate(logMessage=lambda env, status, category, message: sink.append(
        (status, message.decode())))
    return fmu, {v.name: v.valueReference for v in md.modelVariables}, md


def controller_trial(fmu, vr, samples, parameters=(), reset=False):
    """One trial of the controller alone (inputs held at zero); its m outputs."""
    if reset:
        fmu.reset()
    fmu.enterConfigurationMode()
    fmu.setUInt64([vr["samples"]], [samples])
    fmu.exitConfigurationMode()
    for setter, name, values in parameters:
        getattr(fmu, setter)([vr[name]], values)
    fmu.enterInitializationMode(startTime=0.0)
    fmu.exitInitializationMode()
    m = []
    for j in range(samples):
        fmu.doStep(j * H, H)
        m.append(fmu.getFloat64([vr["m"]], 3))
    return np.array(m)


def profile(fmu, vr, samples):
    return np.array(fmu.getFloat64([vr["m_profile"]], 3 * samples)).reshape(3, samples)


# -- building and the model description ---------------------------------------------------------
def test_lic_build_fmi_2_3_builds_both_versions(tmp_path, capsys):
    assert lic_main(["build", "--build-dir", str(tmp_path), "--fmi", "2,3"]) == 0
    out = capsys.readouterr().out
    for version, folder in (("2.0", tmp_path), ("3.0", tmp_path / "fmi3")):
        for name in ("LearningImpedanceController", "ScaraPlant"):
            md = read_model_description(str(folder / f"{name}.fmu"))
            assert md.fmiVersion == version and md.coSimulation.modelIdentifier == name
            assert f"(FMI {version})" in out
    assert lic_main(["build", "--build-dir", str(tmp_path), "--fmi", "3"]) == 0
    assert capsys.readouterr().out.count("(up to date)") == 2
    assert lic_main(["build", "--build-dir", str(tmp_path), "--fmi", "4"]) == 2
    assert "the FMI versions are 2 (FMI 2.0) and 3 (FMI 3.0)" in capsys.readouterr().err


@pytest.mark.parametrize("role", ["controller", "plant"])
def test_fmpy_validate_passes(fmus3, role):
    proc = subprocess.run([str(BIN / "fmpy"), "validate", str(fmus3[role])], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0 and "No problems found" in proc.stdout, proc.stdout + proc.stderr


@pytest.mark.parametrize("role", ["controller", "plant"])
def test_variables_are_the_fmi2_ones_with_arrays(fmus, fmus3, role):
    md2, md3 = (read_model_description(str(f[role])) for f in (fmus, fmus3))
    v2 = {v.name: v for v in md2.modelVariables}
    v3 = {v.name: v for v in md3.modelVariables}
    bases = {name.split("[")[0] for name in v2}
    extra = {"controller": {"time", "m_profile", "warm_start", "m_initial"}, "plant": {"time"}}[role]
    assert set(v3) == bases | extra
    types = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "String": "String"}
    for name, var in v3.items():
        assert var.description, name
        if name in extra:
            continue
        entries = [v for n, v in v2.items() if n.split("[")[0] == name]
        assert var.causality == entries[0].causality or name == "samples", name
        if len(entries) > 1:                                      # a vector: one array
            assert var.type == types[entries[0].type], name
            assert [d.start for d in var.dimensions] == [len(entries)], name
            assert {e.variability for e in entries} == {var.variability}, name
            units = {e.unit for e in entries}
            assert var.unit == (units.pop() if len(units) == 1 else None), name
        elif name == "samples":
            assert (var.type, var.causality, var.variability) == ("UInt64", "structuralParameter", "fixed")
        else:
            assert var.type == types[entries[0].type] and not var.dimensions, name
            assert var.unit == entries[0].unit, name
    assert v3["time"].causality == "independent"
    if role == "controller":
        for name in ("m_profile", "m_initial"):
            dims = v3[name].dimensions
            assert dims[0].start == 3 and dims[1].valueReference == v3["samples"].valueReference
        assert v3["m_profile"].causality == "output" and v3["m_initial"].causality == "parameter"
        assert v3["alpha"].unit == "1/s" and v3["X"].unit is None


@pytest.mark.parametrize("folder, mapping, modules", [
    ("fmu_src", "ControllerMapping", ("LearningImpedanceController", "LearningImpedanceController_fmi3")),
    ("plant", "ScaraPlantMapping", ("ScaraPlant", "ScaraPlant_fmi3")),
])
def test_both_versions_slave_classes_are_the_one_mapping_on_their_adapter(folder, mapping, modules,
                                                                         monkeypatch):
    """Each variable is declared once: the FMI 2 and FMI 3 slave classes add nothing to the
    shared mapping but their version's adapter and framework (and the description's
    fmi2Reset/fmi3Reset)."""
    import importlib.util

    monkeypatch.syspath_prepend(str(ROOT / folder))
    classes = []
    for module, version in zip(modules, (2, 3)):
        spec = importlib.util.spec_from_file_location(f"_slave_{module}", ROOT / folder / f"{module}.py")
        loaded = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(loaded)
        cls = next(v for v in vars(loaded).values() if isinstance(v, type) and
                   any(c.__name__ == mapping for c in v.__mro__) and v.__name__ != mapping)
        assert cls.fmi_version == version
        own = {n for n in vars(cls) if not (n.startswith("__") or n == "_abc_impl")}
        assert own <= {"description"}, own
        classes.append(cls)
    shared = [next(c for c in cls.__mro__ if c.__name__ == mapping) for cls in classes]
    assert shared[0] is shared[1]


# -- the same results as FMI 2 ------------------------------------------------------------------
@pytest.mark.parametrize("overrides", [
    {},
    {"master": {"algorithm": "jacobi"}},
    {"noise": {"position_std": 1e-5, "velocity_std": 2e-3, "force_std": 0.5}},
    HARDWARE,
], ids=["gauss-seidel", "jacobi", "noise", "paper-hardware"])
def test_fmi3_run_is_bit_identical_to_fmi2(fmus, fmus3, overrides):
    scenario = default_scenario().with_overrides(
        {"trial": {"samples": 800, "trials": 3}, **overrides})
    results = {}
    for version, folder in ((2, Path(fmus["controller"]).parent),
                            (3, Path(fmus3["controller"]).parent.parent)):
        results[version] = run_scenario(scenario, trials=3, build_dir=folder, fmi_version=version)
        assert results[version].failure is None
    for a, b in zip(results[2].records, results[3].records, strict=True):
        for name in SIGNALS:
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    np.testing.assert_array_equal(results[2].final_profile, results[3].final_profile)
    assert np.abs(results[3].final_profile).max() > 1.0               # it learned


def test_lic_run_fmi_3_gives_the_results_of_fmi_2(fmus, fmus3, tmp_path, capsys):
    folders = {2: Path(fmus["controller"]).parent, 3: Path(fmus3["controller"]).parent.parent}
    for version in (2, 3):
        status = lic_main(["run", "--trials", "2", "--no-progress", "--fmi", str(version),
                           "--build-dir", str(folders[version]), "--out", str(tmp_path / f"v{version}")])
        assert status == 0
    out = capsys.readouterr().out
    assert "engine fmu (FMI 3.0)" in out
    s2, s3 = read_summary(tmp_path / "v2"), read_summary(tmp_path / "v3")
    assert [t["rms_impedance_error"] for t in s2["trials"]] == [t["rms_impedance_error"] for t in s3["trials"]]
    for k in range(2):
        a, b = read_trial(tmp_path / "v2", k), read_trial(tmp_path / "v3", k)
        for name in ("X", "T", "m"):
            np.testing.assert_array_equal(a[name], b[name])
    m2 = json.loads((tmp_path / "v2" / "memory.json").read_text())
    m3 = json.loads((tmp_path / "v3" / "memory.json").read_text())
    assert m2["feedforward"] == m3["feedforward"] and m3["trials"] == 2


def test_lic_run_fmi_3_is_for_the_fmu_engine(capsys, tmp_path):
    assert lic_main(["run", "--fmi", "3", "--engine", "in-process", "--trials", "1",
                     "--out", str(tmp_path / "r")]) == 2
    assert "--fmi 3 chooses the FMUs of --engine fmu" in capsys.readouterr().err


# -- fmpy simulate with its defaults -------------------------------------------------------------
def _simulate(path, cwd, *args):
    return subprocess.run([str(BIN / "fmpy"), "simulate", str(path), *args], cwd=cwd,
                          capture_output=True, text=True, timeout=600)


def _read_csv(path, columns):
    import csv
    csv.field_size_limit(1 << 26)    # m_profile: 3 N values in one field
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    names = rows[0]
    out = {}
    for name in columns:
        i = names.index(name)
        out[name] = np.array([[float(x) for x in row[i].split()] for row in rows[1:]])
    return out


@pytest.mark.parametrize("role, columns", [("controller", ("time", "T", "z", "m", "trial")),
                                           ("plant", ("time", "X", "Xdot", "F"))])
def test_fmpy_simulate_with_its_defaults_gives_the_whole_trial(fmus3, role, columns, tmp_path):
    default = _simulate(fmus3[role], tmp_path, "--output-file", "default.csv")
    assert default.returncode == 0, default.stdout + default.stderr
    fine = _simulate(fmus3[role], tmp_path, "--output-interval", repr(H), "--output-variables",
                     *columns[1:], "--output-file", "fine.csv")
    assert fine.returncode == 0, fine.stdout + fine.stderr
    coarse, every = _read_csv(tmp_path / "default.csv", columns), _read_csv(tmp_path / "fine.csv", columns)
    assert len(every["time"]) == 3601 and len(coarse["time"]) == 901   # every 4th sample
    np.testing.assert_allclose(coarse["time"][:, 0], every["time"][::4, 0], rtol=1e-12)
    for name in columns[1:]:
        np.testing.assert_array_equal(coarse[name], every[name][::4], err_msg=name)
    if role == "controller":
        assert coarse["trial"][-1, 0] == 1                              # the trial ran to its end
        assert np.abs(coarse["T"][:, 1]).max() > 1.0
    else:
        assert np.abs(coarse["X"][:, 0]).max() > 1e-3


# -- memory, warm start, FMU state ---------------------------------------------------------------
def test_the_profile_persists_across_reset_and_is_the_m_of_the_next_trial(fmus3):
    name, n = _name(), 300
    fmu, vr, _ = load3(fmus3["controller"], name)
    try:
        m0 = controller_trial(fmu, vr, n)
        p1 = profile(fmu, vr, n)
        assert fmu.getInt32([vr["trial"]])[0] == 1
        m1 = controller_trial(fmu, vr, n, reset=True)
        np.testing.assert_array_equal(m1, p1.T)         # trial 1 applies the committed profile
        assert not np.array_equal(p1, profile(fmu, vr, n))            # and learns again
        assert np.abs(m0).max() == 0.0 and np.abs(p1).max() > 0.0
    finally:
        fmu.terminate()
        fmu.freeInstance()
        default_store.forget(name)


_OTHER_PROCESS = r"""
import sys, json
import numpy as np
sys.path.insert(0, {tests!r})
from test_fmi3 import load3, controller_trial, profile
fmu, vr, _ = load3({fmu!r}, "controller")
m = controller_trial(fmu, vr, {n}, parameters=[("setString", "memory_file", [{memory!r}])])
print(json.dumps({{"trial": fmu.getInt32([vr["trial"]])[0], "first_m": m[0].tolist(),
                  "profile": profile(fmu, vr, {n}).tolist()}}))
fmu.terminate()
fmu.freeInstance()
"""


def test_free_and_instantiate_in_another_process_with_a_memory_file(fmus3, tmp_path):
    memory, n = str(tmp_path / "memory.json"), 200
    runs = []
    for _ in range(2):
        code = _OTHER_PROCESS.format(tests=str(ROOT / "tests"), fmu=str(fmus3["controller"]),
                                     memory=memory, n=n)
        proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                              timeout=300, cwd=tmp_path)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        runs.append(json.loads(proc.stdout.strip().splitlines()[-1]))
    assert [r["trial"] for r in runs] == [1, 2]
    first = np.array(runs[0]["profile"])
    np.testing.assert_array_equal(runs[1]["first_m"], first[:, 0])   # process 2 starts from it
    assert json.loads(Path(memory).read_text())["trials"] == 2


def test_warm_start_begins_with_m_initial_once_per_name(fmus3, tmp_path):
    n = 250
    rng = np.random.default_rng(1)
    initial = rng.normal(size=(3, n))
    name = _name()
    memory = tmp_path / "memory.json"
    memory.write_text("not a profile")          # the old file is moved aside, never lost
    logs = []
    fmu, vr, _ = load3(fmus3["controller"], name, logs)
    warm = [("setBoolean", "warm_start", [True]), ("setFloat64", "m_initial", initial.ravel().tolist()),
            ("setString", "memory_file", [str(memory)])]
    try:
        m = controller_trial(fmu, vr, n, parameters=warm)
        np.testing.assert_array_equal(m, initial.T)       # the first trial applies m_initial
        assert fmu.getInt32([vr["trial"]])[0] == 1
        learned = profile(fmu, vr, n)
        m = controller_trial(fmu, vr, n, parameters=warm, reset=True)   # set again: not re-applied
        np.testing.assert_array_equal(m, learned.T)
        assert fmu.getInt32([vr["trial"]])[0] == 2
    finally:
        fmu.terminate()
        fmu.freeInstance()
        default_store.forget(name)
    moved = [p for p in tmp_path.iterdir() if p.name.startswith("memory.json.") and p.name.endswith(".bak")
             and p.name != "memory.json.bak"]
    assert len(moved) == 1 and moved[0].read_text() == "not a profile"
    assert json.loads(memory.read_text())["trials"] == 2


def test_warm_start_with_a_wrong_profile_is_refused_with_the_parameter(fmus3):
    name, n = _name(), 100
    logs = []
    fmu, vr, _ = load3(fmus3["controller"], name, logs)
    try:
        fmu.enterConfigurationMode()
        fmu.setUInt64([vr["samples"]], [n])
        fmu.exitConfigurationMode()
        fmu.setBoolean([vr["warm_start"]], [True])
        fmu.setFloat64([vr["m_initial"]], [float("nan")] * (3 * n))
        fmu.enterInitializationMode()
        with pytest.raises(FMICallException) as info:
            fmu.exitInitializationMode()
        assert info.value.status == 3
        assert any("m_initial" in text and "finite values" in text for _, text in logs)
    finally:
        fmu.freeInstance()
        default_store.forget(name)


def test_serialized_state_restores_in_a_new_instance(fmus3):
    n, cut = 300, 170
    a_name, b_name, c_name = _name(), _name(), _name()
    a, vr, _ = load3(fmus3["controller"], a_name)
    b, _, _ = load3(fmus3["controller"], b_name)
    c, _, _ = load3(fmus3["controller"], c_name)
    try:
        controller_trial(a, vr, n)                       # a learned one trial
        a.reset()
        a.enterConfigurationMode()
        a.setUInt64([vr["samples"]], [n])
        a.exitConfigurationMode()
        a.enterInitializationMode()
        a.exitInitializationMode()
        for j in range(cut):
            a.setFloat64([vr["X"]], [1e-3 * np.sin(j), 0.0, 0.0])
            a.doStep(j * H, H)
        state = a.serializeFMUState(a.getFMUState())
        rest = []
        for j in range(cut, n):
            a.setFloat64([vr["X"]], [1e-3 * np.sin(j), 0.0, 0.0])
            a.doStep(j * H, H)
            rest.append(a.getFloat64([vr["T"]], 3))
        final = profile(a, vr, n)
        restored = b.deserializeFMUState(state)
        b.setFMUState(restored)
        for j in range(cut, n):
            b.setFloat64([vr["X"]], [1e-3 * np.sin(j), 0.0, 0.0])
            b.doStep(j * H, H)
            np.testing.assert_array_equal(b.getFloat64([vr["T"]], 3), rest[j - cut])
        np.testing.assert_array_equal(profile(b, vr, n), final)
        assert b.getInt32([vr["trial"]])[0] == 2
        with pytest.raises(FMICallException):           # bytes that are no state: refused
            c.setFMUState(c.deserializeFMUState(b"{}"))
    finally:
        for fmu, name in ((a, a_name), (b, b_name), (c, c_name)):
            fmu.freeInstance()
            default_store.forget(name)


def test_a_step_of_k_samples_equals_k_steps_of_the_plant(fmus3):
    one, _, _ = load3(fmus3["plant"], _name("p"))
    four, vr, _ = load3(fmus3["plant"], _name("p"))
    try:
        for fmu in (one, four):
            fmu.enterInitializationMode()
            fmu.exitInitializationMode()
        for j in range(0, 80, 4):
            torque = [5.0 * np.cos(j), 0.3, -0.2]
            one.setFloat64([vr["T"]], torque)
            four.setFloat64([vr["T"]], torque)
            for i in range(4):
                one.doStep((j + i) * H, H)
            four.doStep(j * H, 4 * H)
            for name in ("X", "Xdot", "F"):
                assert one.getFloat64([vr[name]], 3) == four.getFloat64([vr[name]], 3)
    finally:
        one.freeInstance()
        four.freeInstance()


# -- which engines import FMI 3 -------------------------------------------------------------------
def test_export_ssp_fmi_3_says_which_engines_import_the_fmi3_fmus(capsys, tmp_path):
    assert lic_main(["export-ssp", "--fmi", "3", "--out", str(tmp_path / "s.ssp")]) == 2
    err = capsys.readouterr().err
    assert "fmpy imports the FMI 3.0 FMUs (lic run --fmi 3" in err and "ecos" in err
    assert not (tmp_path / "s.ssp").exists()


_ECOS = r"""
import sys
sys.path.insert(0, {tests!r})
import conftest
from ecospy import EcosLib, EcosSimulation, EcosSimulationStructure
EcosLib.set_log_level("debug")
s = EcosSimulationStructure()
s.add_model("plant", {plant!r})
sim = EcosSimulation(structure=s, step_size={h!r})
sim.init()
print("X =", sim.get_real("plant::X"), flush=True)
sim.terminate()
sim.free()
"""


def test_ecos_loads_the_fmi3_fmus_but_reads_an_array_as_one_value(fmus3, tmp_path):
    code = _ECOS.format(tests=str(ROOT / "tests"), plant=str(fmus3["plant"]), h=H)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                          cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "Loading FMI version 3" in proc.stdout + proc.stderr
    assert "fmi3GetFloat64: nValues = 1, but the variables have 3 values: X (3)" in proc.stdout + proc.stderr


# -- the example of docs/fmi3.md --------------------------------------------------------------
def test_doc_example_runs(fmus3, tmp_path, monkeypatch):
    import re
    text = (ROOT / "docs" / "fmi3.md").read_text(encoding="utf-8")
    examples = dict(re.findall(r"<!-- example: (\w+) -->\s*```python\n(.*?)```", text, re.S))
    assert "fmpy3" in examples
    monkeypatch.chdir(tmp_path)
    (tmp_path / "fmi3").mkdir()
    for role in ("controller", "plant"):
        (tmp_path / "fmi3" / Path(fmus3[role]).name).symlink_to(fmus3[role])
    default_store.forget("controller")
    namespace: dict = {}
    try:
        exec(compile(examples["fmpy3"], "docs/fmi3.md:fmpy3", "exec"), namespace)
    finally:
        default_store.forget("controller")
    assert namespace["trials_learned"] == 2
    assert len(namespace["profile"]) == 3 * 3600 and max(map(abs, namespace["profile"])) > 1.0


# -- the N-axis controller ---------------------------------------------------------------------
def test_an_n_axis_controller_is_the_same_mapping_in_both_versions(tmp_path):
    """``lic build --axes 4 --fmi 2,3``: the FMI 3 controller of 4 axes has arrays of 4 and
    ``m_profile[4][N]``, and two trials with reset give the FMI 2 one's outputs bit for bit."""
    from fmpy.fmi2 import FMU2Slave

    from lic.build import build_fmu, controller_source

    units, n, samples = ("m", "m", "rad", "rad"), 4, 60
    paths = {v: build_fmu(controller_source(units, fmi_version=v), tmp_path) for v in (2, 3)}
    assert paths[3].parent.name == "fmi3" and paths[3].name == "LearningImpedanceController_4axes.fmu"
    md3 = read_model_description(str(paths[3]))
    v3 = {v.name: v for v in md3.modelVariables}
    assert [d.start for d in v3["X"].dimensions] == [n] and v3["q_cutoff"].unit == "Hz"
    assert v3["m_profile"].dimensions[0].start == n and "reference.z_start" not in v3
    md2 = read_model_description(str(paths[2]))
    assert {v.name.split("[")[0] for v in md2.modelVariables} | {"time", "m_profile", "warm_start",
                                                                  "m_initial"} == set(v3)

    def inputs(j):
        return [0.01 * np.sin(0.1 * j + i) for i in range(n)]

    name = _name("n4")
    f3, vr3, _ = load3(paths[3], name)
    vr2 = {v.name: v.valueReference for v in md2.modelVariables}
    f2 = FMU2Slave(guid=md2.guid, unzipDirectory=extract(str(paths[2])), instanceName=name + "-2",
                   modelIdentifier=md2.coSimulation.modelIdentifier)
    f2.instantiate()
    outs = {2: [], 3: []}
    try:
        for trial in range(2):
            if trial:
                f2.reset()
            f2.setInteger([vr2["samples"]], [samples])
            f2.setupExperiment(startTime=0.0)
            f2.enterInitializationMode()
            f2.exitInitializationMode()
            if trial:
                f3.reset()
            f3.enterConfigurationMode()
            f3.setUInt64([vr3["samples"]], [samples])
            f3.exitConfigurationMode()
            f3.enterInitializationMode(startTime=0.0)
            f3.exitInitializationMode()
            for j in range(samples):
                f2.setReal([vr2[f"X[{i + 1}]"] for i in range(n)], inputs(j))
                f2.doStep(j * H, H)
                outs[2].append(f2.getReal([vr2[f"{s}[{i + 1}]"] for s in ("T", "z", "m")
                                           for i in range(n)]))
                f3.setFloat64([vr3["X"]], inputs(j))
                f3.doStep(j * H, H)
                outs[3].append(f3.getFloat64([vr3["T"], vr3["z"], vr3["m"]], 3 * n))
        after = np.array(f3.getFloat64([vr3["m_profile"]], n * samples)).reshape(n, samples)
    finally:
        for f in (f2, f3):
            f.terminate()
            f.freeInstance()
    np.testing.assert_array_equal(np.array(outs[2]), np.array(outs[3]))
    m_second = np.array(outs[3])[samples:, 2 * n:]
    assert np.abs(m_second).max() > 0.0                          # the second trial learned
    assert after.shape == (n, samples) and np.all(np.isfinite(after))


def test_a_robot_scenario_is_refused_for_fmi_3_naming_why(tmp_path, capsys):
    config = ROOT / "examples" / "ur5-plane.toml"
    assert lic_main(["run", "--config", str(config), "--fmi", "3", "--trials", "1",
                     "--out", str(tmp_path / "r"), "--no-progress"]) == 2
    assert "RobotPlant FMU of a robot scenario" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()
