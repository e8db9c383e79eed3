"""ecos runs the UR5 system from ``lic export-ssp`` with our numbers: the 6-axis controller and
the RobotPlant FMU from the .ssp, one trial with learning off and two with it on, against our
fmpy master in Jacobi mode (the ordering ecos steps in): ``X`` and ``T`` within 1e-9 and the
same learned profile.

Needs the optional ``robots`` extra (pinocchio, example-robot-data) and ecospy.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from robot_packages import require_robot_packages

require_robot_packages()

from lic.build import build_for  # noqa: E402
from lic.master import CoSimulation  # noqa: E402
from lic.scenario import load_scenario  # noqa: E402
from lic.ssp import CONTROLLER, PLANT, connections, export_ssp, trial_schedule  # noqa: E402
from lic_controller.memory import default_store, read_profile_file  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TOL = 1e-9
SCHEDULE = (False, True, True)
AXES = 6


def _vec(name):
    return [f"{name}[{i}]" for i in range(1, AXES + 1)]


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(str(ROOT / "examples" / "ur5-plane.toml")).with_overrides(
        {"trial": {"samples": 1200, "trials": len(SCHEDULE)}, "master": {"algorithm": "jacobi"}})


@pytest.fixture(scope="module")
def system(scenario, tmp_path_factory):
    fmus = build_for(scenario, tmp_path_factory.mktemp("robot-fmus"))
    return fmus, export_ssp(scenario, tmp_path_factory.mktemp("ssp") / "ur5.ssp", fmus=fmus)


def run_ours(fmus, scenario, memory_file, name="ur5-ours"):
    default_store.forget(name)
    heights, out = scenario.contact_heights(), []
    with CoSimulation(fmus["controller"], fmus["plant"], controller_name=name,
                      algorithm="jacobi", memory_file=str(memory_file)) as cs:
        for k, learning in enumerate(SCHEDULE):
            r = cs.run_trial(scenario, k, heights[k], learning=learning)
            out.append((r.X.copy(), r.T.copy()))
    default_store.forget(name)
    return out


def run_ecos(ssp, scenario, memory_file):
    """ecos from the .ssp, reset between trials, the parameter set applied value by value
    (as tests/test_interop.py does, so that the per-trial values override it)."""
    from ecospy import EcosSimulation

    from test_interop import _ecos_set, ssp_parameter_sets

    default_store.forget(CONTROLLER)
    sets, heights, n = ssp_parameter_sets(ssp), trial_schedule(ssp), scenario.grid.samples
    out = []
    sim = EcosSimulation(ssp_path=str(ssp), step_size=scenario.grid.step_size)
    try:
        for k, learning in enumerate(SCHEDULE):
            if k:
                sim.reset()
            values = {CONTROLLER: dict(sets[CONTROLLER]), PLANT: dict(sets[PLANT])}
            values[CONTROLLER]["learning"] = ("Boolean", learning)
            values[CONTROLLER]["memory_file"] = ("String", str(memory_file))
            values[PLANT]["environment.contact_height"] = ("Real", heights[k])
            for component, table in values.items():
                for name, (kind, value) in table.items():
                    _ecos_set(sim, f"{component}::{name}", kind, value)
            sim.init()
            X, T = np.empty((n, AXES)), np.empty((n, AXES))
            for j in range(n):
                X[j] = [sim.get_real(f"{PLANT}::{v}") for v in _vec("X")]
                sim.step()
                T[j] = [sim.get_real(f"{CONTROLLER}::{v}") for v in _vec("T")]
            assert sim.get_integer(f"{CONTROLLER}::trial") == k + 1
            out.append((X, T))
        sim.terminate()
    finally:
        sim.free()
        default_store.forget(CONTROLLER)
    return out


def test_the_ssp_connects_six_axes(system):
    from fmpy.ssp.ssd import read_ssd

    _, ssp = system
    ssd = read_ssd(str(ssp), validate=True)
    sources = {e.name: e.source for e in ssd.system.elements}
    assert sources == {CONTROLLER: "resources/LearningImpedanceController_6axes.fmu",
                       PLANT: "resources/RobotPlant.fmu"}
    got = {(c.startElement, c.startConnector, c.endElement, c.endConnector)
           for c in ssd.system.connections}
    assert got == set(connections(AXES, measured=False)) and len(got) == 4 * AXES


def test_ecos_runs_the_ur5_system_with_our_numbers(system, scenario, tmp_path):
    fmus, ssp = system
    ours = run_ours(fmus, scenario, tmp_path / "ours.json")
    ecos = run_ecos(ssp, scenario, tmp_path / "ecos.json")
    heights = scenario.contact_heights()
    for k, ((x0, t0), (x1, t1)) in enumerate(zip(ours, ecos)):
        assert np.min(x0[:, 2]) < heights[k]                 # the tool reached the plane
        np.testing.assert_allclose(x1, x0, rtol=0, atol=TOL, err_msg=f"X of trial {k}")
        np.testing.assert_allclose(t1, t0, rtol=0, atol=TOL, err_msg=f"T of trial {k}")
    a, b = read_profile_file(str(tmp_path / "ours.json")), read_profile_file(str(tmp_path / "ecos.json"))
    assert (a.trials, a.updates) == (b.trials, b.updates) == (3, 2)
    assert np.abs(a.feedforward).max() > 1.0
    np.testing.assert_allclose(b.feedforward, a.feedforward, rtol=0, atol=TOL)
