"""The fast getReal/setReal of the FMUs (fmu_common.hot_path) give pythonfmu's values.

Requests made only of vector inputs/outputs are served by generated functions; any request
with another variable goes through pythonfmu's own dispatch. Both must read and write the
same values, through a real importer (fmpy).
"""
from __future__ import annotations

import math

import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave


@pytest.fixture(params=["controller", "plant"])
def slave(request, fmus):
    path = str(fmus[request.param])
    md = read_model_description(path)
    s = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
                  modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName=f"hot-path-{request.param}")
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    reals = {v.name: v.valueReference for v in md.modelVariables if v.type == "Real"}
    inputs = [v.name for v in md.modelVariables if v.type == "Real" and v.causality == "input"]
    yield s, reals, inputs
    s.terminate()
    s.freeInstance()


def test_fast_and_generic_requests_read_the_same_values(slave):
    s, reals, _ = slave
    names = sorted(reals)
    everything = s.getReal([reals[n] for n in names])          # has parameters: generic path
    for name, value in zip(names, everything):
        single = s.getReal([reals[name]])[0]                    # a vector entry: fast path
        assert single == value or (math.isnan(single) and math.isnan(value)), name
    vectors = [n for n in names if n.endswith("]")][:9]
    assert s.getReal([reals[n] for n in vectors]) == [everything[names.index(n)] for n in vectors]


def test_fast_setreal_writes_what_getreal_reads(slave):
    s, reals, inputs = slave
    values = [0.25 * (k + 1) for k in range(len(inputs))]
    s.setReal([reals[n] for n in inputs], values)                  # inputs only: fast path
    assert s.getReal([reals[n] for n in inputs]) == values
    s.setReal([reals[inputs[0]]], [-1.5])
    assert s.getReal([reals[inputs[0]]]) == [-1.5]
    # a request mixing an input and a parameter goes the generic way and still works (fixed
    # parameters can be set only before initialisation: after fmi2Reset)
    s.reset()
    s.setupExperiment(startTime=0.0)
    parameter = next(n for n in sorted(reals) if n not in inputs and not n.startswith(("X[", "Xdot[", "Xddot[", "F[", "T[", "z[", "m[", "X_meas[", "Xdot_meas[", "F_meas[")))
    before = s.getReal([reals[parameter]])[0]
    s.setReal([reals[inputs[1]], reals[parameter]], [2.5, before])
    assert s.getReal([reals[inputs[1]], reals[parameter]]) == [2.5, before]
    s.enterInitializationMode()
    s.exitInitializationMode()
