"""Both FMUs pass fmpy's and fmu-manipulation-toolbox's checkers and describe themselves:
every variable has a description and, where it has one, a defined unit; causality,
variability and initial fit the role; the default experiment is the paper's trial; the
documentation is bundled."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path
import zipfile

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

BIN = Path(sys.executable).parent
H = 1.0 / 244.0


@pytest.fixture(params=["controller", "plant"])
def fmu(request, fmus):
    return Path(fmus[request.param])


def test_fmpy_validate_finds_no_problem(fmu):
    assert validate_fmu(str(fmu)) == []
    out = subprocess.run([str(BIN / "fmpy"), "validate", str(fmu)], capture_output=True, text=True)
    assert out.returncode == 0 and "No problems found" in out.stdout, out.stdout + out.stderr


def test_fmutool_check_is_clean(fmu):
    out = subprocess.run([str(BIN / "fmutool"), "-input", str(fmu), "-check"],
                         capture_output=True, text=True)
    text = out.stdout + out.stderr
    assert out.returncode == 0, text
    assert "compliant with FMI-2.0" in text and "No semantic error" in text, text
    assert "ERROR" not in text.upper().replace("NO SEMANTIC ERROR", ""), text


def test_every_variable_is_described_with_units(fmu):
    md = read_model_description(str(fmu))
    defined = {u.name for u in md.unitDefinitions}
    assert md.description
    for v in md.modelVariables:
        assert v.description and len(v.description) > 10, v.name
        if v.unit:
            assert v.unit in defined, (v.name, v.unit)
    reals = [v for v in md.modelVariables if v.type == "Real"]
    # dimensionless Reals are the learning rate beta only
    assert {v.name.split("[")[0] for v in reals if not v.unit} <= {"beta"}


def test_causality_variability_initial(fmu):
    md = read_model_description(str(fmu))
    for v in md.modelVariables:
        if v.causality == "parameter":
            assert v.variability in ("fixed", "tunable") and v.start is not None, v.name
        elif v.causality == "input":
            assert v.start is not None, v.name
            assert v.variability == ("continuous" if v.type == "Real" else "discrete"), v.name
        elif v.causality == "output":
            assert v.initial == "exact" and v.start is not None, v.name
            assert v.variability == ("continuous" if v.type == "Real" else "discrete"), v.name
    outputs = [v for v in md.modelVariables if v.causality == "output"]
    assert [u.variable for u in md.outputs] == outputs
    assert md.initialUnknowns == []


def test_default_experiment_is_the_paper_trial(fmu):
    de = read_model_description(str(fmu)).defaultExperiment
    assert float(de.startTime) == 0.0
    assert float(de.stopTime) == pytest.approx(3600 * H, rel=1e-12)
    assert float(de.stepSize) == pytest.approx(H, rel=1e-12)


def test_documentation_is_bundled(fmu):
    with zipfile.ZipFile(fmu) as zf:
        html = zf.read("documentation/index.html").decode("utf-8")
    assert "Variables" in html and "FMU state" in html
    if "Controller" in fmu.name:
        assert "Memory across reset" in html and "memory_file" in html


def test_controller_interface(fmus):
    md = read_model_description(str(fmus["controller"]))
    by = {v.name: v for v in md.modelVariables}
    for name in ("X", "Xdot", "F"):
        for i in (1, 2, 3):
            assert by[f"{name}[{i}]"].causality == "input"
    for name in ("T", "z", "m"):
        for i in (1, 2, 3):
            assert by[f"{name}[{i}]"].causality == "output"
    assert by["T[1]"].unit == "N" and by["T[2]"].unit == "N.m"
    assert by["trial"].type == "Integer" and by["trial"].variability == "discrete"
    assert by["memory_file"].type == "String" and by["memory_file"].causality == "parameter"


# -- FMU state ----------------------------------------------------------------------------
class _Pair:
    """Controller and plant in fmpy, Gauss-Seidel, for the state tests."""

    def __init__(self, fmus, scenario, suffix):
        from fmpy import extract
        from fmpy.fmi2 import FMU2Slave
        from lic_controller.memory import default_store

        self.scenario, self.h = scenario, scenario.grid.step_size
        self.units = {}
        for role in ("controller", "plant"):
            md = read_model_description(str(fmus[role]))
            name = f"state-{role}-{suffix}"
            default_store.forget(name)
            fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmus[role])), instanceName=name,
                            modelIdentifier=md.coSimulation.modelIdentifier)
            fmu.instantiate()
            self.units[role] = (fmu, {v.name: (v.valueReference, v.type) for v in md.modelVariables})
        self.c, cv = self.units["controller"]
        self.p, pv = self.units["plant"]
        vec = [f"{s}[{i}]" for s in ("X", "Xdot", "F") for i in (1, 2, 3)]
        self.c_in, self.p_out = [cv[n][0] for n in vec], [pv[n][0] for n in vec]
        self.c_T = [cv[f"T[{i}]"][0] for i in (1, 2, 3)]
        self.p_T = [pv[f"T[{i}]"][0] for i in (1, 2, 3)]
        self.trial_vr = cv["trial"][0]

    def start(self, reset=False):
        from lic.master import controller_parameters, plant_parameters

        for role, params in (("controller", controller_parameters(self.scenario, True)),
                             ("plant", plant_parameters(self.scenario, -0.02))):
            fmu, vrs = self.units[role]
            if reset:
                fmu.reset()
            fmu.setupExperiment(startTime=0.0)
            for name, value in params.items():
                vr, kind = vrs[name]
                if kind == "Real":
                    fmu.setReal([vr], [float(value)])
                elif kind == "Integer":
                    fmu.setInteger([vr], [int(value)])
                elif kind == "Boolean":
                    fmu.setBoolean([vr], [bool(value)])
                else:
                    fmu.setString([vr], [str(value)])
            fmu.enterInitializationMode()
            fmu.exitInitializationMode()

    def run(self, j0, j1):
        """Samples j0..j1-1; returns rows (X[1..3], T[1..3])."""
        out = []
        for j in range(j0, j1):
            self.c.setReal(self.c_in, self.p.getReal(self.p_out))
            self.c.doStep(j * self.h, self.h)
            torque = self.c.getReal(self.c_T)
            self.p.setReal(self.p_T, torque)
            self.p.doStep(j * self.h, self.h)
            out.append(self.p.getReal(self.p_out[:3]) + torque)
        return np.array(out)

    def trial(self):
        return self.c.getInteger([self.trial_vr])[0]

    def close(self):
        for fmu, _ in self.units.values():
            fmu.terminate()
            fmu.freeInstance()


@pytest.fixture
def short():
    from lic.scenario import default_scenario
    return default_scenario().with_overrides({"trial": {"samples": 600}})


def test_state_flags_in_model_description(fmus):
    for role in ("controller", "plant"):
        cs = read_model_description(str(fmus[role])).coSimulation
        assert cs.canGetAndSetFMUstate and cs.canSerializeFMUstate


def test_state_set_back_repeats_the_rest_of_the_trial(fmus, short):
    from lic_controller.memory import default_store

    pair = _Pair(fmus, short, "repeat")
    try:
        pair.start()
        pair.run(0, 600)                         # trial 0 learns m_1
        pair.start(reset=True)
        pair.run(0, 250)                         # mid-trial 1, on the learned profile m_1
        states = pair.c.getFMUstate(), pair.p.getFMUstate()
        first = pair.run(250, 600)
        m2 = default_store.peek(pair.c.instanceName).feedforward.copy()
        assert pair.trial() == 2
        pair.c.setFMUstate(states[0])
        pair.p.setFMUstate(states[1])
        assert pair.trial() == 1                 # back before the end of trial 1
        again = pair.run(250, 600)
        np.testing.assert_array_equal(again, first)
        np.testing.assert_array_equal(default_store.peek(pair.c.instanceName).feedforward, m2)
        assert np.abs(m2).max() > 1.0
        pair.c.freeFMUstate(states[0])
        pair.p.freeFMUstate(states[1])
    finally:
        pair.close()


def test_serialized_state_restores_in_a_new_instance(fmus, short):
    import json

    pair = _Pair(fmus, short, "source")
    try:
        pair.start()
        pair.run(0, 600)
        pair.start(reset=True)
        pair.run(0, 300)
        blobs = []
        for fmu in (pair.c, pair.p):
            state = fmu.getFMUstate()
            blobs.append(fmu.serializeFMUstate(state))
            fmu.freeFMUstate(state)
        first = pair.run(300, 600)
    finally:
        pair.close()
    doc = json.loads(bytes(blobs[0]).decode("utf-8"))      # JSON, not pickle
    core = doc["core"]
    assert core["sample"] == 300 and len(core["z_record"]) == 300
    assert core["profile"]["trials"] == 1 and core["profile"]["updates"] == 1
    assert len(core["y"]) == 3
    other = _Pair(fmus, short, "target")                   # new instances, other names, not initialised
    try:
        for fmu, blob in zip((other.c, other.p), blobs):
            state = fmu.deSerializeFMUstate(blob)
            fmu.setFMUstate(state)
            fmu.freeFMUstate(state)
        np.testing.assert_array_equal(other.run(300, 600), first)
        assert other.trial() == 2
    finally:
        other.close()
