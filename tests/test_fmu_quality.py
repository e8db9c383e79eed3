"""Both FMUs pass fmpy's and fmu-manipulation-toolbox's checkers and describe themselves:
every variable has a description and, where it has one, a defined unit; causality,
variability and initial fit the role; the default experiment is the paper's trial; the
documentation is bundled."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path
import zipfile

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
    assert "Variables" in html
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
