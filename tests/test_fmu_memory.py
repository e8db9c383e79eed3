"""Through real FMUs in fmpy: the learned profile persists across reset and
re-instantiation, a trial cut short commits nothing, instances learn apart."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from lic.master import CoSimulation
from lic.scenario import default_scenario
from lic_controller.learning import learning_update

SHORT = {"trial": {"samples": 600}}


@pytest.fixture
def scenario():
    return default_scenario().with_overrides(SHORT)


def expected_next(scenario, record):
    return learning_update(record.m, record.z, scenario.gains.learning_gain, scenario.gains.lead)


def cosim(fmus, name, **kwargs):
    return CoSimulation(fmus["controller"], fmus["plant"], controller_name=name, **kwargs)


def test_profile_survives_reset(fmus, scenario):
    with cosim(fmus, "reset-test") as cs:
        r0 = cs.run_trial(scenario, 0, -0.02)
        r1 = cs.run_trial(scenario, 1, -0.02)   # after fmi2Reset
        r2 = cs.run_trial(scenario, 2, -0.02)
    assert np.all(r0.m == 0.0)
    assert np.abs(r1.m).max() > 1.0
    np.testing.assert_array_equal(r1.m, expected_next(scenario, r0))
    np.testing.assert_array_equal(r2.m, expected_next(scenario, r1))
    assert [r.extra["controller_trial_index"] for r in (r0, r1, r2)] == [1, 2, 3]


def test_profile_survives_free_and_instantiate(fmus, scenario):
    with cosim(fmus, "reinstantiate-test") as cs:
        r0 = cs.run_trial(scenario, 0, -0.02)
    with cosim(fmus, "reinstantiate-test") as cs:   # fmi2FreeInstance, fmi2Instantiate
        r1 = cs.run_trial(scenario, 1, -0.02)
    np.testing.assert_array_equal(r1.m, expected_next(scenario, r0))
    assert r1.extra["controller_trial_index"] == 2


def test_trial_stopped_half_way_leaves_profile_unchanged(fmus, scenario):
    with cosim(fmus, "cut-test") as cs:
        r0 = cs.run_trial(scenario, 0, -0.02)
        cut = cs.run_trial(scenario, 1, -0.02, samples=scenario.grid.samples // 2)
        r2 = cs.run_trial(scenario, 2, -0.02)
    assert not cut.completed
    np.testing.assert_array_equal(cut.m, expected_next(scenario, r0)[: len(cut.m)])
    np.testing.assert_array_equal(r2.m, expected_next(scenario, r0))  # the cut trial taught nothing
    assert r2.extra["controller_trial_index"] == 2


def test_two_instances_with_different_names_learn_independently(fmus, scenario):
    other = scenario.with_overrides({"controller": {"beta": [0.5, 0.5, 0.5]}})
    a = cosim(fmus, "instance-a", plant_name="plant-a")
    b = cosim(fmus, "instance-b", plant_name="plant-b")
    try:
        a0 = a.run_trial(scenario, 0, -0.02)
        b0 = b.run_trial(other, 0, -0.018)
        a1 = a.run_trial(scenario, 1, -0.02)
        a2 = a.run_trial(scenario, 2, -0.02)
        b1 = b.run_trial(other, 1, -0.018)
    finally:
        a.close()
        b.close()
    np.testing.assert_array_equal(a1.m, expected_next(scenario, a0))
    np.testing.assert_array_equal(a2.m, expected_next(scenario, a1))
    np.testing.assert_array_equal(b1.m, expected_next(other, b0))
    assert b1.extra["controller_trial_index"] == 2 and a2.extra["controller_trial_index"] == 3


def test_fmu_resources_do_not_shadow_the_hosts_packages(fmus, scenario):
    """pythonfmu puts an FMU's resources folder first on sys.path; the master moves it last,
    so the FMU's bundled copies (pythonfmu without binaries, the cores) never shadow the
    installed packages for later imports or spawned worker processes."""
    import sys
    import sysconfig
    site = sysconfig.get_paths()["purelib"]
    with cosim(fmus, "path-test") as cs:
        cs.run_trial(scenario, 0, -0.02)
        cs.run_trial(scenario, 1, -0.02)   # reset builds the slave again
        ours = {str(Path(f.unzipdir) / "resources") for f in (cs.controller, cs.plant)}
        resources = [i for i, p in enumerate(sys.path) if p in ours]
    assert len(resources) == 2, "the FMUs' resources folders stay on sys.path"
    assert min(resources) > sys.path.index(site)

    from lic.host_path import without_fmu_resources
    with without_fmu_resources():   # what spawned worker processes inherit (lic.sweep)
        assert not ours & set(sys.path)
    assert ours <= set(sys.path)


def test_a_state_that_cannot_be_restored_is_an_error_not_a_crash(fmus, scenario):
    """fmi2SetFMUstate with a state of the wrong shape: fmi2Error with the reason logged
    (without debug logging), and the FMU refuses to step (an exception inside pythonfmu's
    binary would crash the host)."""
    import json

    from fmpy.fmi1 import FMICallException

    with cosim(fmus, "bad-state") as cs:
        cs.run_trial(scenario, 0, -0.02, samples=10)
        slave = cs.controller.slave
        good = json.loads(bytes(slave.serializeFMUstate(slave.getFMUstate())).decode())
        good["core"] = {"not": "a controller state"}
        state = slave.deSerializeFMUstate(json.dumps(good).encode())
        with pytest.raises(FMICallException) as info:
            slave.setFMUstate(state)
        assert info.value.status == 3                    # fmi2Error, not fmi2OK
        with pytest.raises(FMICallException):
            slave.doStep(currentCommunicationPoint=10 * scenario.grid.step_size,
                         communicationStepSize=scenario.grid.step_size)
        slave.freeFMUstate(state)
        assert any("fmi2SetFMUstate: the state cannot be restored" in m for m in cs.logger.messages)
