"""The paper's task on a UR5 through the FMUs: the controller for N axes, the RobotPlant FMU,
robot scenarios through both engines, the acceptance of issue 17 and the analysis' prediction.

Needs the optional ``robots`` extra (pinocchio, example-robot-data); skipped without it.
"""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
import zipfile

import numpy as np
import pytest

from robot_packages import require_robot_packages

require_robot_packages()

from fmpy import read_model_description  # noqa: E402
from fmpy.validation import validate_fmu  # noqa: E402

from lic.build import CONTROLLER, build_for, controller_source, sources_for  # noqa: E402
from lic.experiment import run_scenario  # noqa: E402
from lic.master import CoSimulation, CoSimulationError, _Fmu, _Logger  # noqa: E402
from lic.scenario import load_scenario  # noqa: E402
from lic.trial import SIGNALS  # noqa: E402
from lic_controller.memory import default_store  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
UR5 = ROOT / "examples" / "ur5-plane.toml"
BIN = Path(sys.executable).parent
H = 1.0 / 244.0


@pytest.fixture(scope="module")
def ur5():
    return load_scenario(str(UR5))


@pytest.fixture(scope="module")
def robot_fmus(ur5, tmp_path_factory):
    """``{"controller": LearningImpedanceController_6axes.fmu, "plant": RobotPlant.fmu}``."""
    return build_for(ur5, tmp_path_factory.mktemp("robot-fmus"))


@pytest.fixture(scope="module")
def build_dir(robot_fmus):
    return Path(robot_fmus["plant"]).parent


# -- the FMUs ------------------------------------------------------------------------------
@pytest.mark.parametrize("role", ["controller", "plant"])
def test_the_robot_fmus_pass_the_checkers(robot_fmus, role):
    fmu = str(robot_fmus[role])
    assert validate_fmu(fmu) == []
    out = subprocess.run([str(BIN / "fmutool"), "-input", fmu, "-check"], capture_output=True,
                         text=True)
    text = out.stdout + out.stderr
    assert out.returncode == 0 and "No semantic error" in text, text


def test_the_controller_has_n_axes_with_units_per_axis_kind(robot_fmus):
    md = read_model_description(str(robot_fmus["controller"]))
    assert md.coSimulation.modelIdentifier == "LearningImpedanceController_6axes"
    units = {v.name: v.unit for v in md.modelVariables}
    assert [units[f"X[{i}]"] for i in range(1, 7)] == ["m"] * 3 + ["rad"] * 3
    assert [units[f"T[{i}]"] for i in range(1, 7)] == ["N"] * 3 + ["N.m"] * 3
    assert [units[f"M_m[{i}]"] for i in range(1, 7)] == ["kg"] * 3 + ["kg.m2"] * 3
    assert [units[f"k1[{i}]"] for i in range(1, 7)] == ["N.s/m"] * 3 + ["N.m.s/rad"] * 3
    assert "X[7]" not in units and "reference.z_start" not in units   # (33) is the SCARA's
    assert "reference.waypoints" in units
    descriptions = {v.name: v.description for v in md.modelVariables}
    assert "phi_x" in descriptions["X[4]"]
    for v in md.modelVariables:
        assert v.description and len(v.description) > 10, v.name
        if v.type == "Real" and v.name.split("[")[0] != "beta":
            assert v.unit, v.name


def test_the_robot_plant_bundles_its_urdf_and_describes_its_variables(robot_fmus):
    fmu = str(robot_fmus["plant"])
    with zipfile.ZipFile(fmu) as zf:
        names = zf.namelist()
        config = json.loads(zf.read("resources/axes.json"))
        requirements = zf.read("resources/requirements.txt").decode()
    assert "resources/ur5_robot.urdf" in names and config["urdf"] == "ur5_robot.urdf"
    assert "pin" in requirements.split()          # what a deployment must install
    md = read_model_description(fmu)
    units = {v.name: v.unit for v in md.modelVariables}
    assert [units[f"F[{i}]"] for i in range(1, 7)] == ["N"] * 3 + ["N.m"] * 3
    assert [units[f"armature[{i}]"] for i in range(1, 7)] == ["kg.m2"] * 6
    dimensionless = {v.name.split("[")[0] for v in md.modelVariables if v.type == "Real" and not v.unit}
    assert dimensionless == {"condition_bound", "environment.contact_normal"}
    for v in md.modelVariables:
        assert v.description and len(v.description) > 10, v.name


def test_three_axes_build_the_scara_controller_unchanged():
    assert controller_source(["m", "rad", "rad"]) is CONTROLLER   # no axes.json: the same FMU


def test_lic_build_axes_builds_the_controller_for_n_axes(tmp_path, capsys):
    from lic.cli import main

    assert main(["build", "--axes", "4", "--units", "m,m,rad,rad", "--build-dir", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "LearningImpedanceController_4axes.fmu" in out and "plant      none" in out
    md = read_model_description(str(tmp_path / "LearningImpedanceController_4axes.fmu"))
    assert [v.unit for v in md.modelVariables if v.name.startswith("Xdot[")] == \
        ["m/s", "m/s", "rad/s", "rad/s"]
    assert validate_fmu(str(tmp_path / "LearningImpedanceController_4axes.fmu")) == []
    assert main(["build", "--axes", "4", "--units", "m,deg,rad,rad"]) == 2
    assert "--units" in capsys.readouterr().err


def _plant(robot_fmus, parameters, name):
    """The RobotPlant FMU started with ``parameters`` (fmpy, debug logging on)."""
    logger = _Logger()
    fmu = _Fmu(robot_fmus["plant"], name, logger)
    fmu.slave.setDebugLogging(True, [])
    fmu.start(parameters, 1.0)
    return fmu, logger


def _outputs(fmu, n=6):
    names = [f"{s}[{i}]" for s in ("X", "Xdot", "Xddot", "F") for i in range(1, n + 1)]
    return list(fmu.slave.getReal([fmu.vr[v] for v in names]))


def test_a_step_into_a_singularity_is_discarded_with_a_message(robot_fmus, ur5):
    """The wrist driven towards its singularity (q5 = 0): the step that would end past the
    condition bound is fmi2Discard, says why, and the plant's outputs stay finite and where
    they were."""
    from lic.robots import plant_parameters
    from robot_plant import PlaneParameters, RobotParameters, RobotPlant

    q = (0.0, -1.2, 1.6, -1.97, -0.25, 0.0)
    core = RobotPlant(RobotParameters(initial_configuration=q, gravity=0.0),
                      PlaneParameters(stiffness=0.0))
    drive = np.linalg.solve(core.task.jacobian(core.q).T, [0.0, 0.0, 0.0, 0.0, 1.5, 0.0])
    p = plant_parameters(ur5, 0.0)
    p.update({f"initial_configuration[{i + 1}]": v for i, v in enumerate(q)})
    p.update({f"X0[{i + 1}]": v for i, v in enumerate(core.X)})
    p.update({"gravity": 0.0, "condition_bound": 50.0, "environment.contact_stiffness": 0.0})
    fmu, logger = _plant(robot_fmus, p, "singular-plant")
    try:
        fmu.slave.setReal([fmu.vr[f"T[{i}]"] for i in range(1, 7)], list(drive))
        for j in range(3000):
            before = _outputs(fmu)
            status = fmu._do_step(fmu.component, j * H, H, 1)
            if status != 0:
                break
        else:
            pytest.fail("the wrist never came near its singularity")
        assert status == 2                                         # fmi2Discard
        assert any("condition number" in m and "condition_bound = 50" in m for m in logger.messages)
        after = _outputs(fmu)
        assert after == before and all(math.isfinite(v) for v in after)
    finally:
        fmu.close()


def test_a_host_without_pinocchio_is_told_what_to_install(robot_fmus, ur5):
    """The plant FMU in a Python where ``import pinocchio`` fails: fmi2ExitInitializationMode
    answers fmi2Error and logs the pip command."""
    script = f"""
import sys
sys.modules["pinocchio"] = None          # this Python has no pinocchio
from lic.master import _Fmu, _Logger, CoSimulationError
logger = _Logger()
fmu = _Fmu({str(robot_fmus["plant"])!r}, "no-pin", logger)
try:
    fmu.start({{}}, 1.0)
except CoSimulationError as exc:
    print("REFUSED", exc)
else:
    print("STARTED")
print("MESSAGES", logger.messages)
fmu.close()
"""
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "REFUSED" in out.stdout, out.stdout
    assert "pip install pin example-robot-data" in out.stdout, out.stdout
    assert "Error" in out.stdout


# -- the engines ---------------------------------------------------------------------------
@pytest.mark.parametrize("master", ["gauss-seidel", "jacobi"])
def test_the_fmus_reproduce_the_in_process_run_bit_for_bit(build_dir, ur5, master):
    overrides = {"trial": {"samples": 1200, "trials": 2}, "master": {"algorithm": master}}
    scenario = ur5.with_overrides(overrides)
    ours = run_scenario(scenario, engine="in-process")
    fmus = run_scenario(scenario, engine="fmu", build_dir=build_dir)
    assert fmus.failure is None and ours.failure is None
    for a, b in zip(ours.records, fmus.records):
        assert b.X.shape == (1200, 6)
        for signal in SIGNALS:
            np.testing.assert_array_equal(getattr(b, signal), getattr(a, signal), signal)
    assert fmus.records[1].F[:, 2].max() > 1.0          # the tool reached the plane
    np.testing.assert_array_equal(fmus.final_profile, ours.final_profile)


def test_thirty_trials_through_the_fmus_meet_the_acceptance(build_dir, ur5):
    """Issue 17's acceptance, through the FMUs: the paper's task on the UR5 (3600 samples,
    contact in the middle, the plane's height changing per trial), 30 trials: every axis's
    RMS impedance error (36) <= 10 % of trial 0's, and never above trial 0's on the way."""
    result = run_scenario(ur5, engine="fmu", build_dir=build_dir, keep_records=False)
    assert result.failure is None and len(result.metrics) == 30
    w = result.rms_impedance_error()
    ratio = w[-1] / w[0]
    assert np.all(ratio <= 0.10), ratio
    assert np.all(w[1:] < w[0])
    assert all(m["contact_samples"] > 0 for m in result.metrics)


def test_the_analysis_predicts_the_contraction_of_free_motion(build_dir, ur5):
    """Free motion (no plane), five trials through the FMUs: the contraction
    ||z_k+1|| / ||z_k|| per axis against the one the analysis predicts, ||G z_k|| / ||z_k||.

    The analysis' model (linearised along the reference, as ``lic analyze``) covers the trials
    that run near the reference, from trial 1 on; trial 0 (feedback only: the arm sags under
    gravity, its joint rates several v_c off the reference's) is covered by the same model
    linearised along trial 0's own recorded trajectory (docs/robots.md)."""
    from lic.analysis.linearize import Mode
    from lic.analysis.robot import predicted_contraction, robot_learning_model, trajectory_model

    free = ur5.with_overrides({"environment": {"contact_stiffness": 0.0}})
    result = run_scenario(free, trials=5, engine="fmu", build_dir=build_dir)
    z = [rec.z for rec in result.records]
    simulated = [np.linalg.norm(z[k + 1], axis=0) / np.linalg.norm(z[k], axis=0) for k in range(4)]
    model = robot_learning_model(free, Mode("free", 0.0))
    for k in (1, 2, 3):
        predicted = predicted_contraction(model, z[k])
        np.testing.assert_allclose(predicted, simulated[k], rtol=0.10, err_msg=f"trial {k} -> {k + 1}")
    first = predicted_contraction(trajectory_model(free, result.records[0], Mode("free", 0.0)), z[0])
    np.testing.assert_allclose(first, simulated[0], rtol=0.10, err_msg="trial 0 -> 1")


def test_lic_run_and_analyze_take_the_robot_scenario(build_dir, tmp_path, capsys):
    from lic.cli import main
    from lic.plots import PLOTS
    from lic.results import read_summary

    out = tmp_path / "run"
    assert main(["run", "--config", str(UR5), "--trials", "2", "--out", str(out), "--build-dir",
                 str(build_dir), "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "w_φx" in text and "last / first trial: x " in text
    summary = read_summary(out)
    assert len(summary["trials"][0]["rms_impedance_error"]) == 6
    assert summary["engine"] == "fmu" and summary["scenario"]["plant"]["kind"] == "robot"
    assert all((out / name).exists() for name in PLOTS)
    assert main(["analyze", "--config", str(UR5), "--horizon", "2", "--stride", "24", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["plant"] == "robot"
    assert set(report["verdict"]) == {"x", "y", "z", "phi_x", "phi_y", "phi_z", "all"}
    assert set(report["verdict"].values()) == {"monotonic"}
    assert main(["analyze", "--config", str(UR5), "--at-time", "1"]) == 2
    assert "at_time" in capsys.readouterr().err


def test_lic_analyze_flags_gains_that_do_not_learn_monotonically(tmp_path, capsys):
    """Remark 5: the same k1 on the three position axes is too low for the heaviest, x."""
    from lic.cli import main

    bad = tmp_path / "bad.toml"
    bad.write_text('plant.kind = "robot"\n[controller]\nk1 = [200.0, 200.0, 200.0, 15.0, 12.0, 4.0]\n'
                   'beta = [1.5, 1.5, 1.5, 1.0, 1.0, 1.0]\n')
    assert main(["analyze", "--config", str(bad), "--horizon", "2", "--stride", "24", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["verdict"]["x"] == "converges after a transient"
    assert report["time_varying"]["free"]["x"]["lifted_norm"] > 1.0
    assert report["verdict"]["y"] == "monotonic"


def test_the_build_follows_the_scenario(ur5):
    """The robot scenario's FMUs are the controller of its axes and the RobotPlant; its
    parameters other than the URDF, frame and task joints rebuild nothing."""
    a = sources_for(ur5)
    b = sources_for(ur5.with_overrides({"robot": {"coulomb_friction": 1.0, "gravity": 5.0}}))
    assert a["plant"].name == "RobotPlant" and a["controller"].name.endswith("_6axes")
    assert a == b
    c = sources_for(ur5.with_overrides({"robot": {"end_effector": "wrist_3_link"}}))
    assert c["plant"].config != a["plant"].config


def test_a_trial_stopped_by_the_plant_is_not_committed(build_dir, ur5):
    """A plant that refuses a step (the task turns the tool by 0.245 rad, past a rotation
    bound of 0.15) stops the trial on both engines alike, and nothing of it is learned."""
    scenario = ur5.with_overrides({"robot": {"rotation_bound": 0.15}})
    for engine in ("in-process", "fmu"):
        result = run_scenario(scenario, trials=2, engine=engine, build_dir=build_dir)
        assert result.failure is not None and result.failure["trial"] == 0, engine
        assert "rotation_bound = 0.15" in result.failure["reason"], engine
        assert result.extra["committed_trials"] == 0 and not result.metrics
        assert np.all(result.final_profile == 0.0)


def test_a_robot_scenario_the_model_refuses_is_refused_before_any_trial(build_dir, ur5):
    from robot_plant import ParameterError

    for change, key in (({"robot": {"end_effector": "no_such_frame"}}, "robot.end_effector"),
                        ({"robot": {"condition_bound": 7.0}}, "trajectory.waypoints")):
        for engine in ("in-process", "fmu"):
            with pytest.raises(ParameterError) as err:
                run_scenario(ur5.with_overrides(change), trials=1, engine=engine,
                             build_dir=build_dir)
            assert err.value.name == key, engine


def test_the_scara_scenario_runs_on_the_paper_pair():
    from lic.build import PLANT
    from lic.scenario import default_scenario

    assert sources_for(default_scenario()) == {"controller": CONTROLLER, "plant": PLANT}
