"""The paper's experiment end to end through the FMUs, and the FMU path against the
in-process reference run."""
from __future__ import annotations

import json
import subprocess
import sys

import h5py
import numpy as np
import pytest
from fmpy.validation import validate_fmu

from lic.experiment import run_scenario
from lic.reference_run import run_in_process
from lic.scenario import ScenarioError, default_scenario, load_scenario


@pytest.fixture(scope="module")
def default_run(fmus, tmp_path_factory):
    out = tmp_path_factory.mktemp("default-run")
    return run_scenario(default_scenario(), build_dir=fmus["controller"].parent, out_dir=out)


def test_both_fmus_pass_fmpy_validate(fmus):
    for path in fmus.values():
        assert validate_fmu(str(path)) == []


def test_default_experiment_learns_the_target_impedance(default_run):
    rms = default_run.rms_impedance_error()
    assert rms.shape == (30, 3)
    assert np.all(rms[-1] <= 0.1 * rms[0]), rms[[0, -1]]
    heights = [m["contact_height"] for m in default_run.metrics]
    steps = np.abs(np.diff(heights))
    assert np.all(steps > 0) and 0.0005 < np.mean(steps) < 0.004  # a few millimetres
    # once learned: free motion, contact in the middle of the path, release at the end
    # (trial 0, feedback only, sags under gravity onto the plane)
    in_contact = default_run.records[-1].F[:, 0] > 0
    assert not in_contact[:300].any() and in_contact[1500] and not in_contact[3100:].any()
    assert 10.0 < default_run.metrics[-1]["max_contact_force"] < 60.0


def test_free_motion_trajectory_error_falls(fmus):
    free = default_scenario().with_overrides({"environment": {"contact_height": -1.0}})
    result = run_scenario(free, build_dir=fmus["controller"].parent)
    assert all(m["max_contact_force"] == 0.0 for m in result.metrics)
    err = np.array([m["max_abs_trajectory_error"] for m in result.metrics])
    assert np.all(err[-1] <= 0.1 * err[0]), err[[0, -1]]


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_fmu_path_equals_in_process_reference_run(fmus, algorithm):
    s = default_scenario().with_overrides({"master": {"algorithm": algorithm},
                                           "noise": {"position_std": 1e-5, "force_std": 0.1}})
    fmu = run_scenario(s, trials=3, build_dir=fmus["controller"].parent).records
    ref = run_in_process(s, trials=3)
    for a, b in zip(fmu, ref):
        for name in ("X", "Xdot", "Xddot", "F", "T", "m", "z"):
            np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=0, atol=1e-9)


def test_results_folder(default_run):
    out = default_run.out_dir
    summary = json.loads((out / "summary.json").read_text())
    for key in ("scenario", "step_size", "samples", "trials"):
        assert key in summary
    assert summary["samples"] == 3600 and summary["step_size"] == pytest.approx(1 / 244)
    assert len(summary["trials"]) == 30
    for key in ("trial", "rms_impedance_error", "max_abs_trajectory_error", "max_contact_force",
                "contact_height", "wall_time_s"):
        assert key in summary["trials"][0]
    with h5py.File(out / "trials.h5") as h5:
        assert h5["trial_029/X"].shape == (3600, 3)
        np.testing.assert_array_equal(h5["trial_029/m"][()], default_run.records[-1].m)
    for png in ("impedance_error.png", "trajectory_error.png", "contact_force.png",
                "rms_impedance_error.png"):
        assert (out / png).stat().st_size > 10_000


def test_scenario_file_overrides_and_rejects_unknown_keys(tmp_path):
    good = tmp_path / "good.toml"
    good.write_text('name = "stiff"\n[environment]\ncontact_stiffness = 20000.0\n[trial]\ntrials = 4\n')
    s = load_scenario(good)
    assert s.environment.contact_stiffness == 20000.0 and s.trials == 4 and s.name == "stiff"
    assert s.gains.k1.tolist() == [100.0, 12.0, 12.0]      # the rest is the default
    bad = tmp_path / "bad.toml"
    bad.write_text("[environment]\ncontact_stifness = 1.0\n")
    with pytest.raises(ScenarioError, match="contact_stifness"):
        load_scenario(bad)


def test_cli_run_and_bad_config_exit_status(tmp_path, fmus):
    cfg = tmp_path / "short.toml"
    cfg.write_text("[trial]\ntrials = 2\nsamples = 300\n")
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "lic.cli", "run", "--config", str(cfg), "--out", str(out),
                           "--build-dir", str(fmus["controller"].parent), "--no-progress"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "rms w_z1" in proc.stdout and (out / "summary.json").exists()
    bad = tmp_path / "bad.toml"
    bad.write_text("[controller]\nbeta = [1.5, 2.5, 1.0]\n")
    proc = subprocess.run([sys.executable, "-m", "lic.cli", "run", "--config", str(bad), "--out",
                           str(tmp_path / "o2")], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "beta" in proc.stderr and "(0, 2)" in proc.stderr and "Traceback" not in proc.stderr
