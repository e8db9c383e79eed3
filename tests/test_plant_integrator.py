"""The plant's integrators: the order of each method, and the default's error bound against
a reference solution (``docs/plant-integrator.md``; ``benchmarks/bench_integrator.py``)."""
from __future__ import annotations

import dataclasses
import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

from lic.reference_run import run_in_process
from lic.scenario import default_scenario
from scara_plant.integrators import METHODS
from scara_plant.parameters import EnvironmentParameters, ScaraParameters
from scara_plant.plant import ScaraPlant

_BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_integrator.py"
_spec = importlib.util.spec_from_file_location("bench_integrator", _BENCH)
bench = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bench)

DEFAULT = ScaraParameters()
SAMPLES = 480  # trial 0: the fall from rest, the impact on the plane, the rebound, settling


def _replay(robot, env, x0, torques, h):
    positions, _ = bench.replay(robot, env, x0, torques, h, None)
    return np.array(positions)


@pytest.fixture(scope="module")
def first_trial():
    """Trial 0 of the paper's experiment: its torques (first ``SAMPLES``) and the reference
    solution for them (solve_ivp, DOP853, rtol 1e-12, the contact crossing as an event)."""
    scenario = default_scenario()
    rec = run_in_process(scenario, trials=1)[0]
    env = scenario.environment_for(rec.contact_height)
    h, x0 = scenario.grid.step_size, scenario.trajectory.initial_position()
    torques = rec.T[:SAMPLES].tolist()
    ref = bench.reference_solution(scenario.robot, env, x0, torques, h)
    assert np.any(ref[:, 0] < env.contact_height) and ref[-1, 0] < env.contact_height
    return scenario, env, x0, torques, h, ref


def _error(robot, first_trial):
    scenario, env, x0, torques, h, ref = first_trial
    return np.max(np.abs(_replay(robot, env, x0, torques, h) - ref), axis=0)


def test_the_default_integration_error_is_below_1e_9(first_trial):
    robot = dataclasses.replace(first_trial[0].robot, integrator=DEFAULT.integrator,
                                substeps=DEFAULT.substeps, tolerance=DEFAULT.tolerance)
    err = _error(robot, first_trial)
    assert np.all(err < 1e-9), err  # m, rad, rad


def test_the_tolerance_is_what_keeps_the_bound(first_trial):
    """Without the error control the same method and fewest sub-steps miss the bound: the
    steep Coulomb term at the velocity reversals needs the extra sub-steps there."""
    fixed = dataclasses.replace(first_trial[0].robot, integrator=DEFAULT.integrator,
                                substeps=DEFAULT.substeps, tolerance=0.0)
    assert _error(fixed, first_trial)[0] > 1e-9


@pytest.mark.parametrize("name", sorted(METHODS))
def test_each_method_has_its_order(name):
    """Halving the sub-step divides the error by about 2^p (a smooth problem: no plane, a
    wide Coulomb slope), against the eighth-order method with 64 sub-steps."""
    env = EnvironmentParameters(contact_stiffness=0.0)

    def run(method, n, h=0.05, samples=20):
        robot = ScaraParameters(integrator=method, substeps=n, tolerance=0.0, coulomb_velocity=1.0)
        plant = ScaraPlant(robot, env)
        for j in range(samples):
            plant.step(h, [45.0 + 10.0 * math.sin(0.3 * j), 2.0 * math.cos(0.2 * j),
                           math.sin(0.5 * j)])
        return np.array(plant.q + plant.qd)

    ref = run("dop853", 64)
    e1, e2 = (np.max(np.abs(run(name, n) - ref)) for n in (1, 2))
    order = math.log2(e1 / e2)
    p = METHODS[name].order
    assert p - 0.6 < order < p + 1.5, (e1, e2, order)
