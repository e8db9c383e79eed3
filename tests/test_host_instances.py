"""Instance names and memory files in real hosts: no silent sharing, no lost update.

- fmpy names an instance after the model unless told otherwise: a second live controller
  with a name in use gets NULL from fmi2Instantiate and a logged message naming the name
  and how to choose another; another name works; after fmi2FreeInstance the name is free
  again (two robots with their own names learn apart: tests/test_fmu_memory.py).
- Two processes (libcosim, a new execution and new instances per trial) take turns on one
  memory file, 3 + 3 trials: the file ends with 6 trials and exactly the profile of 6
  sequential trials on the same contact heights.
- A memory file replaced by an older history (a restored backup) is taken with a warning;
  one written by a writer that ignored the lock while a trial ran is not overwritten: the
  trial's end is refused with a message.
"""
from __future__ import annotations

import gc
import json
from pathlib import Path
import shutil
import subprocess
import sys

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave

from lic.master import CoSimulation, CoSimulationError, _Logger, controller_parameters
from lic.scenario import default_scenario
from lic_controller.memory import backup_path, default_store, read_profile_file, write_profile_file

HERE = Path(__file__).resolve()
SAMPLES = 300


def _fmpy_slave(path, logger, name=None):
    md = read_model_description(str(path))
    kwargs = {} if name is None else {"instanceName": name}
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path)),
                    modelIdentifier=md.coSimulation.modelIdentifier, **kwargs)
    logger.register(fmu.instanceName)
    fmu.instantiate(callbacks=logger.callbacks)
    return fmu


def test_a_second_live_instance_with_a_name_in_use_is_refused(fmus):
    model = read_model_description(str(fmus["controller"])).coSimulation.modelIdentifier
    default_store.forget(model)
    logger = _Logger()
    first = _fmpy_slave(fmus["controller"], logger)            # fmpy's default: the model's name
    assert first.instanceName == model
    try:
        with pytest.raises(Exception, match="Failed to instantiate"):
            _fmpy_slave(fmus["controller"], logger)            # the same default name
        refusal = [m for m in logger.messages if "already live in this process" in m]
        assert refusal and f"an instance named {model!r}" in refusal[0]
        assert "Give every instance its own name" in refusal[0] and "instanceName=" in refusal[0]
        other = _fmpy_slave(fmus["controller"], logger, name="robot2")   # another name: fine
        other.freeInstance()
    finally:
        first.freeInstance()
    again = _fmpy_slave(fmus["controller"], logger)            # the name is free again
    again.freeInstance()
    default_store.forget(model)


# -- two processes on one memory file (libcosim's way: new instances per trial) --------------
def libcosim_trial(fmus, scenario, trial, height, memory_file):
    """One trial as libcosim runs it: a new execution with new instances, the memory file."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimSlave import CosimLocalSlave

    from lic.master import plant_parameters
    from lic.ssp import CONTROLLER, PLANT, connections
    from test_interop import _initial_values

    log_output_level(CosimLogLevel.WARNING)
    ex = CosimExecution.from_step_size(round(scenario.grid.step_size * 1e9))
    c = ex.add_local_slave(CosimLocalSlave(fmu_path=str(fmus["controller"]), instance_name="lc-controller"))
    p = ex.add_local_slave(CosimLocalSlave(fmu_path=str(fmus["plant"]), instance_name="lc-plant"))
    cv = {v.name.decode(): v.reference for v in ex.slave_variables(c)}
    pv = {v.name.decode(): v.reference for v in ex.slave_variables(p)}
    ids = {PLANT: (p, pv), CONTROLLER: (c, cv)}
    for start, start_var, end, end_var in connections():
        (si, sv), (ei, ev) = ids[start], ids[end]
        assert ex.connect_real_variables(si, sv[start_var], ei, ev[end_var]) == 0
    _initial_values(ex, c, cv, controller_parameters(scenario, True, str(memory_file)))
    _initial_values(ex, p, pv, plant_parameters(scenario, float(height)))
    assert ex.step(scenario.grid.samples)
    del ex
    gc.collect()                                      # frees the instances (and the file's lock)


def worker(controller, plant, memory_file):
    """Runs the trials named on stdin (``k``) one by one; answers ``done k`` on stdout."""
    fmus = {"controller": controller, "plant": plant}
    scenario = default_scenario().with_overrides({"trial": {"samples": SAMPLES, "step_size": 0.004098361}})
    heights = scenario.with_overrides({"trial": {"trials": 6}}).contact_heights()
    for line in sys.stdin:
        k = int(line)
        libcosim_trial(fmus, scenario, k, heights[k], memory_file)
        print(f"done {k}", flush=True)


def _start_worker(fmus, memory_file):
    return subprocess.Popen([sys.executable, str(HERE), str(fmus["controller"]), str(fmus["plant"]),
                             str(memory_file)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _run(proc, k):
    proc.stdin.write(f"{k}\n")
    proc.stdin.flush()
    answer = proc.stdout.readline().strip()
    assert answer == f"done {k}", (answer, proc.stderr.read() if proc.poll() is not None else "")


def _stop(*procs):
    for proc in procs:
        proc.stdin.close()
        assert proc.wait(timeout=120) == 0, proc.stderr.read()


def test_two_processes_taking_turns_on_one_memory_file_keep_one_history(fmus, tmp_path):
    shared, alone = tmp_path / "shared.json", tmp_path / "alone.json"
    a, b, single = (_start_worker(fmus, shared), _start_worker(fmus, shared), _start_worker(fmus, alone))
    try:
        for k in range(6):
            _run(a if k % 2 == 0 else b, k)          # A: 0, 2, 4; B: 1, 3, 5
            _run(single, k)                           # the same six trials in one process
    finally:
        _stop(a, b, single)
    turns, sequential = read_profile_file(str(shared)), read_profile_file(str(alone))
    assert (turns.trials, turns.updates) == (sequential.trials, sequential.updates) == (6, 6)
    np.testing.assert_array_equal(turns.feedforward, sequential.feedforward)
    assert np.abs(sequential.feedforward).max() > 1.0


# -- a file that changed under the controller --------------------------------------------------
def test_a_restored_backup_is_taken_with_a_warning(fmus, tmp_path):
    memory = tmp_path / "m.json"
    name = "restored-backup"
    default_store.forget(name)
    scenario = default_scenario().with_overrides({"trial": {"samples": SAMPLES}})
    with CoSimulation(fmus["controller"], fmus["plant"], controller_name=name, memory_file=str(memory)) as cs:
        cs.run_trial(scenario, 0, -0.02)
        cs.run_trial(scenario, 1, -0.02)
        assert read_profile_file(str(memory)).trials == 2
        shutil.copyfile(backup_path(str(memory)), memory)   # the user restores the backup (1 trial)
        r = cs.run_trial(scenario, 2, -0.02)                  # fmi2Reset: from the file's profile
        assert any("does not continue its history" in m and "the file has 1 trials" in m
                   for m in cs.logger.messages), cs.logger.messages[-5:]
    assert r.extra["controller_trial_index"] == 2 and read_profile_file(str(memory)).trials == 2
    default_store.forget(name)


def test_a_file_written_behind_the_lock_is_not_overwritten(fmus, tmp_path):
    """A writer that ignores the lock writes the file during a trial: the trial's end is
    refused with a message (the step answers fmi2Discard), the other writer's file stays."""
    memory = tmp_path / "m.json"
    name = "behind-the-lock"
    default_store.forget(name)
    scenario = default_scenario().with_overrides({"trial": {"samples": SAMPLES}})
    with CoSimulation(fmus["controller"], fmus["plant"], controller_name=name, memory_file=str(memory)) as cs:
        cs.run_trial(scenario, 0, -0.02)
        other = read_profile_file(str(memory))
        other.trials, other.updates = 7, 7
        cs.run_trial(scenario, 1, -0.02, samples=SAMPLES - 1)          # all but the last sample
        write_profile_file(str(memory), other)                           # behind the lock
        with pytest.raises(CoSimulationError, match="returned Discard"):
            cs.controller.step((SAMPLES - 1) * scenario.grid.step_size, scenario.grid.step_size)
        assert any("changed while controller" in m and "not committed" in m for m in cs.logger.messages)
    assert read_profile_file(str(memory)).trials == 7
    default_store.forget(name)


if __name__ == "__main__":
    worker(*sys.argv[1:])
