"""Communication steps of several samples, in real hosts (issue: the FMUs in other tools).

Both FMUs live on the sample grid ``step_size``: a ``doStep`` of ``k`` samples (within
0.5 ns per sample) steps ``k`` samples with the inputs held, and its outputs are those of
the last sample; any other step is answered fmi2Error with a message the host shows
without debug logging.

- ``fmpy simulate X.fmu`` with no options (fmpy picks an output interval of 4 h) gives, at
  its output points, exactly the samples of the run with ``--output-interval 1/244``;
- a step of k samples equals k steps of one sample with the same held inputs, outputs and
  learned profile bit for bit (fmpy, both FMUs, k = 2, 3, 5);
- ``fmpy simulate --output-interval 0.01`` ends with the message, no debug logging needed;
  ``ecos simulate`` prints it on stderr;
- ``ecos simulate --stepSize 2h`` and libcosim with a step of 2 x 4 098 361 ns give the
  samples of the 1-sample runs; the C host runs three trials with 4-sample steps.
"""
from __future__ import annotations

import csv
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from lic_controller.memory import default_store
from test_loader import (HOST_SAMPLES, _clean_env, c_host, controller_dir, controller_md, ecos,  # noqa: F401
                         host_trials, read_ecos_csv, run_ecos, run_host)

BIN = Path(sys.executable).parent
H = 1.0 / 244.0
ERROR = 3


def fmpy_cli(*args, cwd):
    return subprocess.run([str(BIN / "fmpy"), "simulate", *map(str, args)], cwd=cwd, env=_clean_env(),
                          capture_output=True, text=True, timeout=600)


def read_csv(path):
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], np.array([[float(v) for v in row] for row in rows[1:]])


@pytest.mark.parametrize("role", ["controller", "plant"])
def test_fmpy_simulate_with_no_options_gives_the_samples_of_the_one_sample_run(fmus, role, tmp_path):
    default = fmpy_cli(fmus[role], "--output-file", "default.csv", cwd=tmp_path)
    assert default.returncode == 0, default.stdout + default.stderr
    fine = fmpy_cli(fmus[role], "--output-interval", repr(H), "--output-file", "fine.csv", cwd=tmp_path)
    assert fine.returncode == 0, fine.stdout + fine.stderr
    names, coarse = read_csv(tmp_path / "default.csv")
    _, every = read_csv(tmp_path / "fine.csv")
    assert len(every) == 3601 and len(coarse) == 901          # the whole trial, every 4th sample
    np.testing.assert_allclose(coarse[:, 0], every[::4, 0], rtol=1e-12)    # the same times
    np.testing.assert_array_equal(coarse[:, 1:], every[::4, 1:])           # the same values
    if role == "controller":
        assert coarse[-1, names.index("trial")] == 1          # the trial ran to its end
        assert np.abs(coarse[:, names.index("T[2]")]).max() > 1.0
    else:
        assert np.abs(coarse[:, names.index("X[1]")]).max() > 1e-3   # the plant moved


def _start(path, name, parameters=None):
    md = read_model_description(str(path))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path)), instanceName=name,
                    modelIdentifier=md.coSimulation.modelIdentifier)
    fmu.instantiate()
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu.setupExperiment(startTime=0.0)
    for name_, value in (parameters or {}).items():
        (fmu.setInteger if isinstance(value, int) else fmu.setReal)([vr[name_]], [value])
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    return fmu, vr


@pytest.mark.parametrize("k", [2, 3, 5])
def test_a_step_of_k_samples_is_k_samples_with_the_inputs_held(fmus, k):
    """Controller and plant: one doStep of k h against k doSteps of h, with inputs that
    change at every k-th sample and are held in between."""
    n = 60
    rng = np.random.default_rng(k)
    names = [f"hold-{k}-single", f"hold-{k}-multi"]
    for name in names:
        default_store.forget(name)
    single, cv = _start(fmus["controller"], names[0], {"samples": n})
    multi, _ = _start(fmus["controller"], names[1], {"samples": n})
    p_single, pv = _start(fmus["plant"], f"hold-{k}-plant-single")
    p_multi, _ = _start(fmus["plant"], f"hold-{k}-plant-multi")
    inputs = [cv[f"{s}[{i}]"] for s in ("X", "Xdot", "F") for i in (1, 2, 3)]
    outputs = [cv[f"{s}[{i}]"] for s in ("T", "z", "m") for i in (1, 2, 3)]
    torque = [pv[f"T[{i}]"] for i in (1, 2, 3)]
    plant_out = [pv[f"{s}[{i}]"] for s in ("X", "Xdot", "F", "Xddot") for i in (1, 2, 3)]
    try:
        for j in range(0, n, k):
            held = (np.array([0.0, 2.017, 1.885] * 3) + rng.normal(0.0, 0.01, 9)).tolist()
            tau = rng.normal(0.0, 5.0, 3).tolist()
            single.setReal(inputs, held)
            multi.setReal(inputs, held)
            p_single.setReal(torque, tau)
            p_multi.setReal(torque, tau)
            for i in range(k):
                single.doStep((j + i) * H, H)
                p_single.doStep((j + i) * H, H)
            multi.doStep(j * H, k * H)
            p_multi.doStep(j * H, k * H)
            assert multi.getReal(outputs) == single.getReal(outputs)
            assert p_multi.getReal(plant_out) == p_single.getReal(plant_out)
        assert single.getInteger([cv["trial"]]) == multi.getInteger([cv["trial"]]) == [1]
        learned = [default_store.peek(name).feedforward for name in names]
        np.testing.assert_array_equal(learned[1], learned[0])
        assert np.abs(learned[0]).max() > 0.0
    finally:
        for fmu in (single, multi, p_single, p_multi):
            fmu.terminate()
            fmu.freeInstance()
        for name in names:
            default_store.forget(name)


@pytest.mark.parametrize("role", ["controller", "plant"])
def test_a_step_that_is_no_whole_number_of_samples_is_an_error_fmpy_shows(fmus, role, tmp_path):
    proc = fmpy_cli(fmus[role], "--output-interval", "0.01", "--output-file", "x.csv", cwd=tmp_path)
    out = proc.stdout + proc.stderr
    assert proc.returncode != 0 and "status 3 (error)" in out, out[-3000:]
    assert "[ERROR] doStep: the communication step 0.01 s is not a whole multiple of the " \
           "parameter step_size = 0.004098360655737705 s (it is 2.44 samples)" in out, out[-3000:]
    # the instance is not broken by the refused step: a good one goes on
    fmu, _ = _start(fmus[role], f"not-multiple-{role}")
    try:
        assert fmu._functions["fmi2DoStep"](fmu.component, 0.0, 0.01, 1) == ERROR
        fmu.doStep(0.0, 2 * H)
    finally:
        fmu.terminate()
        fmu.freeInstance()
        default_store.forget(f"not-multiple-{role}")


def test_ecos_simulate_with_two_sample_steps_gives_the_one_sample_run(ecos, fmus, tmp_path):
    rows = {}
    for k in (1, 2):
        d = tmp_path / f"k{k}"
        d.mkdir()
        proc = run_ecos(ecos, fmus["controller"], d, 1.0, k * H)   # ecos's default stopTime
        assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
        rows[k] = read_ecos_csv(next(d.glob("*.csv"))).drop(columns=["iterations"])
    fine, coarse = rows[1], rows[2]
    assert len(coarse) >= 120 and len(fine) >= 2 * len(coarse) - 2
    matched = fine.iloc[::2].reset_index(drop=True).iloc[:len(coarse)]
    coarse = coarse.iloc[:len(matched)]
    import pandas as pd
    np.testing.assert_allclose(coarse["time"], matched["time"], rtol=0, atol=1e-9)
    pd.testing.assert_frame_equal(coarse.drop(columns=["time"]), matched.drop(columns=["time"]),
                                  check_exact=True)
    assert coarse["instance::T[2][REAL]"].abs().max() > 1.0


def test_ecos_prints_a_refused_step_on_stderr(ecos, fmus, tmp_path):
    """ecos shows FMU messages only with -l debug and ignores the status; the layer also
    writes errors on stderr in a host that is not a Python process."""
    proc = run_ecos(ecos, fmus["controller"], tmp_path, 0.05, 0.01)
    assert "is not a whole multiple of the parameter step_size" in proc.stderr, proc.stderr[-2000:]


def test_ecos_prints_the_refused_steps_of_both_fmus_of_an_ssp(ecos, fmus, tmp_path):
    """Both FMUs in one C host: the library instantiated second finds the Python the first
    started and must still know that the host is not a Python process (it took it for one
    and kept its errors off stderr: the plant's refusals were silent)."""
    from lic.scenario import default_scenario
    from lic.ssp import export_ssp
    scenario = default_scenario()
    ssp = export_ssp(scenario, tmp_path / "system.ssp", fmus=fmus)
    # 20 steps: ecos 0.7.2 itself dies of SIGFPE in its progress report for fewer than 10
    proc = run_ecos(ecos, ssp, tmp_path, 0.2, 0.01, "--parameterSet", scenario.name)
    for fmu in ("LearningImpedanceController.fmu", "ScaraPlant.fmu"):
        assert f"{fmu}] doStep: the communication step 0.01 s is not a whole multiple" in proc.stderr, \
            (fmu, proc.stderr[-2000:])


def test_libcosim_two_sample_steps_give_the_one_sample_run(fmus):
    """The plant alone on libcosim's nanosecond clock (h = 4 098 361 ns, per-step h_j with
    round-off): steps of 2 h give every second sample of the 1-h run, bit for bit."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.WARNING)
    runs = {}
    for k in (1, 2):
        ex = CosimExecution.from_step_size(k * 4098361)
        p = ex.add_local_slave(CosimLocalSlave(fmu_path=str(fmus["plant"]), instance_name=f"lc-plant-{k}"))
        refs = {v.name.decode(): v.reference for v in ex.slave_variables(p)}
        obs = CosimObserver.create_last_value()
        ex.add_observer(obs)
        xs = [refs[f"{s}[{i}]"] for s in ("X", "Xdot", "F") for i in (1, 2, 3)]
        out = []
        for _ in range(240 // k):
            assert ex.step()
            out.append(obs.last_real_values(p, xs))
        runs[k] = np.array(out)
        del obs, ex
    assert np.abs(runs[1][:, 0]).max() > 1e-4
    np.testing.assert_array_equal(runs[2], runs[1][1::2])


def test_c_host_three_trials_with_four_sample_steps(c_host, controller_dir, controller_md):
    proc = run_host(c_host, controller_dir, controller_md, env=_clean_env(FMI2_HOST_STEPS_PER_CALL="4"))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    trials = host_trials(proc.stdout)
    assert [index for index, _ in trials] == [0, 1, 2]         # every trial ran to its end
    assert trials[0][1] == 0.0 and trials[1][1] != 0.0 and trials[2][1] != trials[1][1]
