"""Reliability: bad parameters, bad signals, broken memory files, crashes and many instances
never lose learning or results (issue 7).

Through the real FMUs in fmpy (with a logger callback), the real CLI in subprocesses and the
real file system; short trials (``trial.samples``) where the behaviour allows.
"""
from __future__ import annotations

import json
import os
from pathlib import Path
import random
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from lic.experiment import resume_run, run_scenario
from lic.master import _Logger, controller_parameters
from lic.results import read_summary, resume_point
from lic.scenario import PARAMETER_ERRORS, ScenarioError, default_scenario, load_scenario
from lic_controller.controller import (DivergenceError, LearningImpedanceController, SignalError,
                                       TrialAborted)
from lic_controller.learning import learning_update
from lic_controller.memory import (LearnedProfile, MemoryFileError, MemoryStore, backup_path,
                                   lock_memory_file, read_profile_file, unlock_memory_files,
                                   write_profile_file)
from lic_controller.parameters import (LearningGains, ParameterError, SafetyLimits, TrialGrid,
                                       as_vector, paper_gains, paper_target_impedance)
from lic_controller.reference import ReferenceTrajectory

OK, WARNING, DISCARD, ERROR, FATAL = 0, 1, 2, 3, 4
H = 1.0 / 244.0
SHORT = {"trial": {"samples": 240}}
LIC = [sys.executable, "-m", "lic.cli"]


# -- helpers --------------------------------------------------------------------------------


class RawController:
    """The controller FMU through fmpy's raw calls, logging on, statuses returned (not raised)."""

    def __init__(self, fmu_path, name):
        self.md = read_model_description(str(fmu_path))
        self.logger = _Logger(name)
        self.slave = FMU2Slave(guid=self.md.guid, unzipDirectory=_unzipped(fmu_path),
                               modelIdentifier=self.md.coSimulation.modelIdentifier,
                               instanceName=name)
        self.slave.instantiate(callbacks=self.logger.callbacks, loggingOn=True)
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.types = {v.name: v.type for v in self.md.modelVariables}
        self.f = self.slave._functions
        self.c = self.slave.component

    def initialise(self, parameters: dict) -> int:
        self.slave.setupExperiment(startTime=0.0)
        for name, value in parameters.items():
            kind = self.types[name]
            setter = {"Real": self.slave.setReal, "Integer": self.slave.setInteger,
                      "Boolean": self.slave.setBoolean, "String": self.slave.setString}[kind]
            setter([self.vr[name]], [value])
        self.f["fmi2EnterInitializationMode"](self.c)
        return self.f["fmi2ExitInitializationMode"](self.c)

    def set_inputs(self, x, xdot, force):
        names = [f"{s}[{i}]" for s in ("X", "Xdot", "F") for i in (1, 2, 3)]
        self.slave.setReal([self.vr[n] for n in names], list(x) + list(xdot) + list(force))

    def step(self, t) -> int:
        return self.f["fmi2DoStep"](self.c, t, H, 1)

    def real(self, name):
        return self.slave.getReal([self.vr[name]])[0]

    def integer(self, name):
        return self.slave.getInteger([self.vr[name]])[0]

    def reset(self) -> int:
        return self.f["fmi2Reset"](self.c)

    def close(self):
        try:
            self.slave.terminate()
        except Exception:
            pass
        self.slave.freeInstance()


_UNZIPPED = {}


def _unzipped(fmu_path):
    key = str(fmu_path)
    if key not in _UNZIPPED:
        _UNZIPPED[key] = extract(key)
    return _UNZIPPED[key]


def short_parameters(n=240, **extra):
    """The controller FMU's parameters for a trial of ``n`` samples, with ``extra`` set."""
    p = controller_parameters(default_scenario().with_overrides({"trial": {"samples": n}}), True)
    p.update(extra)
    return p


def core(store=None, key="k", memory_file="", samples=50, limits=None, reference=True, **kw):
    return LearningImpedanceController(
        paper_target_impedance(), paper_gains(), TrialGrid(H, samples),
        reference=ReferenceTrajectory() if reference else None, key=key,
        store=MemoryStore() if store is None else store, memory_file=memory_file,
        limits=limits, **kw)


def run_core_trial(ctrl, bias=0.0):
    """Step a whole trial with the robot held at the reference plus ``bias``; returns z (N, n)."""
    zs = []
    for j in range(ctrl.grid.samples):
        xd, xd_dot = ctrl.desired(j)
        _, z, _ = ctrl.step(xd + bias, xd_dot, np.zeros(3))
        zs.append(z)
    return np.array(zs)


def cli(*args, timeout=300):
    return subprocess.run(LIC + list(args), capture_output=True, text=True, timeout=timeout)


# -- 1. parameters --------------------------------------------------------------------------
@pytest.mark.parametrize("value", ["1.5", True, [1.0, "2", 3.0], None])
def test_text_and_booleans_are_not_numbers(value):
    with pytest.raises(ParameterError, match="not text or true/false"):
        as_vector("beta", value, 3)


@pytest.mark.parametrize("override, name, allowed", [
    ({"controller": {"beta": [1.5, 2.0, 1.0]}}, "controller.beta", "(0, 2)"),
    ({"controller": {"beta": "1.5"}}, "controller.beta", "a number or a list of 3"),
    ({"controller": {"k1": [100.0, -12.0, 12.0]}}, "controller.k1", "> 0"),
    ({"controller": {"inertia": [50.0, 0.0, 40.0]}}, "controller.inertia", "> 0"),
    ({"controller": {"damping": [1.0, 2.0]}}, "controller.damping", "a list of 3"),
    ({"controller": {"lead": 300}}, "lead", "[0, 239]"),
    ({"controller": {"lead": 1.5}}, "controller.lead", "an integer"),
    ({"controller": {"torque_limit": -1.0}}, "controller.torque_limit", ">= 0"),
    ({"controller": {"divergence_bound": [0.1, float("nan"), 0.1]}}, "controller.divergence_bound", "finite"),
    ({"controller": {"learning": "yes"}}, "controller.learning", "true or false"),
    ({"trial": {"step_size": 0.0}}, "trial.step_size", "[1e-06, 1]"),
    ({"trial": {"samples": "240"}}, "trial.samples", "an integer"),
    ({"trial": {"trials": 0}}, "trial.trials", "[1, 1000000]"),
    ({"trajectory": {"z_up_time": 1.0}}, "trajectory.z_up_time", "> z_down_time"),
    ({"robot": {"m1": -1.0}}, "robot.m1", "(0"),
    ({"environment": {"contact_stiffness": -5.0}}, "environment.contact_stiffness", "[0"),
    ({"noise": {"force_std": -0.1}}, "noise.force_std", "[0.0, 1000.0]"),
    ({"master": {"algorithm": "newton"}}, "master.algorithm", "gauss-seidel or jacobi"),
])
def test_every_scenario_value_is_checked(override, name, allowed):
    with pytest.raises(PARAMETER_ERRORS) as info:
        default_scenario().with_overrides({**SHORT, **override} if "trial" not in override
                                          else {"trial": {**SHORT["trial"], **override["trial"]}})
    text = str(info.value)
    assert name in info.value.name and allowed in text, text


@pytest.mark.parametrize("override, word", [
    ({"controler": {}}, "controler"), ({"controller": {"bet": 1.0}}, "bet"),
    ({"controller": 3}, "must be a table"), ({"name": ""}, "name")])
def test_unknown_keys_and_wrong_shapes_are_scenario_errors(override, word):
    with pytest.raises(ScenarioError, match=word):
        default_scenario().with_overrides(override)


def test_fmu_initialises_again_after_a_refused_parameter(fmus):
    """The fmi2Error of a bad value belongs to that initialisation only: after fmi2Reset the
    same instance initialises with good values and steps."""
    fmu = RawController(fmus["controller"], "bad-then-good")
    try:
        assert fmu.initialise(short_parameters(**{"beta[1]": 2.5})) == ERROR
        assert fmu.reset() == OK
        assert fmu.initialise(short_parameters()) == OK
        fmu.set_inputs([0.0, 2.017, 1.885], [0.0] * 3, [0.0] * 3)
        assert fmu.step(0.0) == OK
    finally:
        fmu.close()


@pytest.mark.parametrize("variable, value, allowed", [
    ("beta[1]", 2.5, "(0, 2)"),
    ("beta[3]", 0.0, "(0, 2)"),
    ("k1[2]", -1.0, "> 0"),
    ("M_m[3]", 0.0, "> 0"),
    ("alpha[1]", float("inf"), "finite"),
    ("step_size", 0.0, "[1e-06, 1]"),
    ("samples", 1, "[2, 10000000]"),
    ("lead", 240, "[0, 239]"),
    ("torque_limit[1]", -5.0, ">= 0"),
    ("divergence_bound[2]", -1.0, ">= 0"),
    ("reference.z_up_time", 0.5, "> z_down_time"),
])
def test_fmu_refuses_a_bad_parameter_at_initialisation_with_a_message(fmus, variable, value, allowed):
    """pythonfmu 0.7 can return no fmi2Error from exitInitializationMode: an exception there
    becomes fmi2Fatal and corrupts the host (double Py_DECREF, SIGSEGV after a few). So the
    slave logs the error (fmi2Error category) without raising and flags it to the FMU's
    loader, whose fmi2ExitInitializationMode returns fmi2Error; every doStep then answers
    fmi2Discard with the same message."""
    fmu = RawController(fmus["controller"], f"bad-{variable}")
    try:
        status = fmu.initialise(short_parameters(**{variable: value}))
        assert status == ERROR
        errors = [m for m in fmu.logger.messages if "] Error: " in m]
        assert errors, fmu.logger.messages
        base = variable.split("[")[0].replace("reference.", "trajectory.")
        assert base in errors[0] and allowed in errors[0], errors[0]
        shown = repr(value) if "[" not in variable else repr(float(value))
        assert shown in errors[0] or str(value) in errors[0], errors[0]
        assert fmu.step(0.0) == DISCARD     # no host crash when the importer goes on anyway
        assert errors[0].split("Error: ", 1)[1] in fmu.logger.messages[-1]
    finally:
        fmu.close()


def test_cli_bad_config_exits_2_with_the_same_message(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[controller]\nk1 = [100.0, -12.0, 12.0]\n")
    with pytest.raises(ParameterError) as info:
        load_scenario(bad)
    proc = cli("run", "--config", str(bad), "--out", str(tmp_path / "o"), "--no-progress")
    assert proc.returncode == 2
    assert str(info.value) in proc.stderr and "Traceback" not in proc.stderr
    bad.write_text("[controller]\nk1 = 'fast'\n")
    proc = cli("run", "--config", str(bad), "--out", str(tmp_path / "o"), "--no-progress")
    assert proc.returncode == 2 and "controller.k1" in proc.stderr and "Traceback" not in proc.stderr
    bad.write_text("[controller\n")
    proc = cli("run", "--config", str(bad), "--out", str(tmp_path / "o"), "--no-progress")
    assert proc.returncode == 2 and "not valid TOML" in proc.stderr and "Traceback" not in proc.stderr


# -- 3. memory file -------------------------------------------------------------------------
def profile(trials, samples=50, value=0.0):
    return LearnedProfile(np.full((samples, 3), float(value)), H, trials, trials)


def test_every_commit_keeps_the_previous_file_as_bak(tmp_path):
    f = str(tmp_path / "m.json")
    store = MemoryStore()
    ctrl = core(store, key="bak", memory_file=f)
    run_core_trial(ctrl, bias=0.001)
    first = Path(f).read_bytes()
    assert not os.path.exists(backup_path(f))
    ctrl.next_trial()
    run_core_trial(ctrl, bias=0.001)
    assert Path(backup_path(f)).read_bytes() == first
    assert read_profile_file(backup_path(f)).trials == 1 and read_profile_file(f).trials == 2
    assert not [p for p in os.listdir(tmp_path) if p.startswith(".tmp")]
    store.forget("bak")


def test_the_memory_file_is_the_documents_json_and_an_indented_one_reads_the_same(tmp_path):
    """The file's text is ``json.dumps(to_document())`` (compact) character for character, its
    checksum over the values: a file written with indentation (older versions) reads alike."""
    rng = np.random.default_rng(3)
    ff = rng.normal(size=(200, 3)) * 7.0
    ff[0, 0], ff[1, 1], ff[2, 2] = -0.0, 5e-324, 1e11
    profile = LearnedProfile(ff, 1.0 / 244.0, 4, 3, {"k1": 0.5, "beta": 0.9, "a": [1.0, 2.0]})
    f = tmp_path / "m.json"
    write_profile_file(str(f), profile, backup=False)
    assert f.read_text() == json.dumps(profile.to_document(), separators=(",", ":"))
    indented = tmp_path / "old.json"
    indented.write_text(json.dumps(profile.to_document(), indent=2))
    for path in (f, indented):
        back = read_profile_file(str(path))
        assert back.feedforward.tobytes() == ff.tobytes()
        assert (back.trials, back.updates, back.gains) == (4, 3, profile.gains)


def _truncate(path):
    data = Path(path).read_bytes()
    Path(path).write_bytes(data[: len(data) // 2])


def _flip_digit(path):
    text = Path(path).read_text()
    i = text.index('"feedforward":[[') + 20
    digit = text[i]
    assert digit.isdigit()
    Path(path).write_text(text[:i] + str((int(digit) + 1) % 10) + text[i + 1:])


def _edit_consistently_but_other_grid(path):
    doc = json.loads(Path(path).read_text())
    p = LearnedProfile.from_document(doc)
    write_profile_file(path, LearnedProfile(np.zeros((60, 3)), p.step_size, 1, 1), backup=False)


def _other_version(path):
    doc = json.loads(Path(path).read_text())
    doc["version"] = 99
    Path(path).write_text(json.dumps(doc))


def _garbage(path):
    Path(path).write_bytes(b"\x80\x81 not json")


@pytest.mark.parametrize("damage, words", [
    (_truncate, "truncated or corrupted"),
    (_flip_digit, "checksum mismatch"),
    (_edit_consistently_but_other_grid, "grid of 60 samples"),
    (_other_version, "unsupported version 99"),
    (_garbage, "not valid JSON"),
])
def test_a_damaged_memory_file_is_refused_and_left_untouched(tmp_path, fmus, damage, words):
    f = str(tmp_path / "m.json")
    store = MemoryStore()
    ctrl = core(store, key="dmg", memory_file=f)
    run_core_trial(ctrl, bias=0.001)
    ctrl.next_trial()
    run_core_trial(ctrl, bias=0.001)
    store.forget("dmg")
    damage(f)
    before = Path(f).read_bytes()
    with pytest.raises(MemoryFileError) as info:
        core(MemoryStore(), key="dmg2", memory_file=f)
    text = str(info.value)
    assert words in text and f in text and "start fresh" in text and backup_path(f) in text
    unlock_memory_files("dmg2")
    # through the FMU: initialisation fails with the message; the file is not written
    fmu = RawController(fmus["controller"], "damaged-file")
    try:
        assert fmu.initialise(short_parameters(n=50, memory_file=f)) != FATAL
        assert any(words in m for m in fmu.logger.messages), fmu.logger.messages
        assert fmu.step(0.0) == DISCARD
    finally:
        fmu.close()
    # through the CLI: exit 2, one line, no traceback
    cfg = tmp_path / "s.toml"
    cfg.write_text("[trial]\ntrials = 1\nsamples = 50\n")
    proc = cli("run", "--config", str(cfg), "--memory-file", f, "--out", str(tmp_path / "o"),
               "--engine", "in-process", "--no-progress")
    assert proc.returncode == 2 and words in proc.stderr and "Traceback" not in proc.stderr
    assert Path(f).read_bytes() == before


def test_a_percent_sign_in_a_logged_message_does_not_crash_the_host(fmus, tmp_path):
    """FMI log messages are printf formats: an unescaped '%s' in a file name would crash."""
    d = tmp_path / "odd%s%s%s%n%d"
    d.mkdir()
    f = d / "m.json"
    f.write_text("garbage")
    fmu = RawController(fmus["controller"], "percent")
    try:
        # the garbage file is refused: fmi2Error, with the file's name (and its '%') logged
        assert fmu.initialise(short_parameters(n=50, memory_file=str(f))) == ERROR
        assert any(str(f) in m for m in fmu.logger.messages), fmu.logger.messages
        assert fmu.step(0.0) == DISCARD
    finally:
        fmu.close()


def test_fresh_start_moves_the_old_file_aside(tmp_path):
    f = str(tmp_path / "m.json")
    write_profile_file(f, profile(7, value=3.0))
    old = Path(f).read_bytes()
    store = MemoryStore()
    ctrl = core(store, key="fresh", memory_file=f, fresh_start=True)
    assert ctrl.trial_index == 0 and np.all(ctrl.profile.feedforward == 0.0)
    moved = ctrl.moved_memory_file
    assert moved and moved.startswith(f + ".") and moved.endswith(".bak")
    assert Path(moved).read_bytes() == old and not os.path.exists(f)
    run_core_trial(ctrl, bias=0.001)
    ctrl.next_trial()           # a later trial (fmi2Reset) does not start fresh again
    assert ctrl.trial_index == 1 and read_profile_file(f).trials == 1
    again = core(store, key="fresh", memory_file=f, fresh_start=True)
    assert again.trial_index == 1 and again.moved_memory_file is None
    store.forget("fresh")


def test_cli_fresh_on_a_damaged_file(tmp_path):
    f = tmp_path / "m.json"
    f.write_text('{"format": "lic-learned-profile", "vers')
    cfg = tmp_path / "s.toml"
    cfg.write_text("[trial]\ntrials = 2\nsamples = 50\n")
    proc = cli("run", "--config", str(cfg), "--memory-file", str(f), "--out", str(tmp_path / "o"),
               "--engine", "in-process", "--no-progress", "--fresh")
    assert proc.returncode == 0, proc.stderr
    backups = [p for p in os.listdir(tmp_path) if p.startswith("m.json.") and p.endswith(".bak")
               and p != "m.json.bak"]
    assert len(backups) == 1
    assert (tmp_path / backups[0]).read_text() == '{"format": "lic-learned-profile", "vers'
    assert read_profile_file(str(f)).trials == 2


def test_no_pickle_anywhere():
    root = Path(__file__).resolve().parents[1]
    offenders = []
    for folder in ("fmu_src", "plant", "fmu_common", "orchestrator"):
        for p in (root / folder).rglob("*.py"):
            text = p.read_text(encoding="utf-8")
            if "import pickle" in text or "allow_pickle=True" in text or "pickle.load" in text:
                offenders.append(str(p))
            for line in text.splitlines():
                if "np.load(" in line and "allow_pickle=False" not in line:
                    offenders.append(f"{p}: {line.strip()}")
    assert offenders == []


# -- 2. bad signals, torque limit, divergence -------------------------------------------------
@pytest.mark.parametrize("which", ["x", "xdot", "force", "xd", "xd_dot"])
@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_a_non_finite_input_aborts_the_trial_and_nothing_is_learned(tmp_path, which, bad):
    f = str(tmp_path / "m.json")
    store = MemoryStore()
    ctrl = core(store, key="nan", memory_file=f, reference=False)
    ref = ReferenceTrajectory()
    xd, xdd, _ = ref.sample(ctrl.grid.times())
    y0 = None
    for j in range(ctrl.grid.samples):
        args = {"x": xd[j] + 0.001, "xdot": xdd[j], "force": np.zeros(3), "xd": xd[j], "xd_dot": xdd[j]}
        if j == 20:
            args[which] = args[which].copy()
            args[which][1] = bad
            y0 = ctrl.y.copy()
            with pytest.raises(SignalError, match="non-finite input at sample 20"):
                ctrl.step(args["x"], args["xdot"], args["force"], args["xd"], args["xd_dot"])
            np.testing.assert_array_equal(ctrl.y, y0)      # nothing of the sample is used
        elif j > 20:
            with pytest.raises(TrialAborted):
                ctrl.step(args["x"], args["xdot"], args["force"], args["xd"], args["xd_dot"])
        else:
            ctrl.step(args["x"], args["xdot"], args["force"], args["xd"], args["xd_dot"])
    assert not ctrl.completed and store.peek("nan") is None and not os.path.exists(f)
    ctrl.next_trial()          # the next trial starts from the last committed profile (m_0 = 0)
    assert ctrl.fault is None and np.all(ctrl.profile.feedforward == 0.0)
    store.forget("nan")


def test_fmu_nan_input_returns_discard_logs_and_commits_nothing(fmus, tmp_path):
    f = str(tmp_path / "m.json")
    fmu = RawController(fmus["controller"], "nan-fmu")
    try:
        params = short_parameters(n=50, memory_file=f)
        assert fmu.initialise(params) == OK
        for j in range(50):        # a good trial: committed
            fmu.set_inputs([0.001, 2.017, 1.885], [0, 0, 0], [0, 0, 0])
            assert fmu.step(j * H) == OK
        good = Path(f).read_bytes()
        assert fmu.reset() == OK and fmu.initialise(params) == OK
        statuses = []
        for j in range(50):
            bad = float("nan") if j == 10 else 0.0
            fmu.set_inputs([0.001, 2.017, 1.885], [0, 0, 0], [bad, 0, 0])
            statuses.append(fmu.step(j * H))
        assert statuses[:10] == [OK] * 10 and set(statuses[10:]) == {DISCARD}
        errors = [m for m in fmu.logger.messages if "Error" in m]
        assert "non-finite input at sample 10" in errors[0] and "F=[nan, 0.0, 0.0]" in errors[0]
        assert "not committed" in errors[0]
        assert Path(f).read_bytes() == good and fmu.integer("trial") == 1
        assert fmu.reset() == OK and fmu.initialise(params) == OK
        assert fmu.integer("trial") == 1     # the next trial starts from the last good profile
    finally:
        fmu.close()


def test_torque_limit_saturates_the_output_and_reports_it(fmus):
    limits = SafetyLimits([1.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    ctrl = core(limits=limits, samples=30)
    z = run_core_trial(ctrl, bias=0.01)        # 10 mm above the reference: |k1 z| >= 2.5 N
    assert ctrl.saturated_samples == 30
    assert np.all(np.abs(ctrl.store.peek("k").feedforward[:, 0]) <= 1.0)   # no wind-up
    unlimited = learning_update(np.zeros((30, 3)), z, paper_gains().learning_gain, 1)
    np.testing.assert_array_equal(ctrl.store.peek("k").feedforward[:, 1:], unlimited[:, 1:])
    fmu = RawController(fmus["controller"], "saturating")
    try:
        assert fmu.initialise(short_parameters(n=30, **{"torque_limit[1]": 1.0})) == OK
        fmu.set_inputs([0.01, 2.017, 1.885], [0, 0, 0], [0, 0, 0])
        assert fmu.step(0.0) == OK
        assert fmu.real("T[1]") == -1.0 and fmu.integer("saturated_samples") == 1
        assert any("Warning" in m and "saturated" in m for m in fmu.logger.messages)
    finally:
        fmu.close()


def test_divergence_bound_stops_the_trial_in_the_core():
    ctrl = core(limits=SafetyLimits([0, 0, 0], [0.005, 0, 0]), samples=30)
    with pytest.raises(DivergenceError, match=r"e\[1\] = -0.01 exceeds divergence_bound\[1\] = 0.005"):
        run_core_trial(ctrl, bias=0.01)
    assert ctrl.store.peek("k") is None


@pytest.mark.parametrize("engine", ["fmu", "in-process"])
def test_a_diverging_trial_is_reported_and_the_last_good_profile_kept(fmus, tmp_path, engine):
    """Trials 0, 1 run without a bound; with a tight bound trial 2 is stopped."""
    s = default_scenario().with_overrides({"trial": {"samples": 600, "trials": 4}})
    f = str(tmp_path / "m.json")
    result = run_scenario(s, trials=2, engine=engine, build_dir=fmus["controller"].parent,
                          memory_file=f, out_dir=tmp_path / engine)
    assert result.failure is None
    good = read_profile_file(f)
    tight = s.with_overrides({"controller": {"divergence_bound": [0.0015, 0.0, 0.0]}})
    result = run_scenario(tight, trials=4, engine=engine, build_dir=fmus["controller"].parent,
                          memory_file=f, out_dir=tmp_path / (engine + "-2"), first_trial=2)
    assert result.failure is not None and result.failure["kind"] == "diverged"
    assert result.failure["trial"] == 2 and "divergence_bound[1]" in result.failure["reason"]
    summary = read_summary(tmp_path / (engine + "-2"))
    assert summary["status"] == "aborted" and summary["aborted"]["trial"] == 2
    kept = read_profile_file(f)
    assert kept.trials == good.trials == 2
    np.testing.assert_array_equal(kept.feedforward, good.feedforward)
    np.testing.assert_array_equal(result.final_profile, good.feedforward)


def test_cli_reports_a_diverged_trial_with_status_1(fmus, tmp_path):
    cfg = tmp_path / "d.toml"
    cfg.write_text("[trial]\ntrials = 3\nsamples = 600\n[controller]\ndivergence_bound = [0.001, 0.0, 0.0]\n")
    proc = cli("run", "--config", str(cfg), "--out", str(tmp_path / "o"), "--no-progress",
               "--build-dir", str(fmus["controller"].parent))
    assert proc.returncode == 1, proc.stderr
    assert "trial 0 was stopped (diverged)" in proc.stderr and "Traceback" not in proc.stderr
    assert read_summary(tmp_path / "o")["status"] == "aborted"
    assert not (tmp_path / "o" / "memory.json").exists()   # nothing was ever committed


# -- 6. many instances, one memory file ------------------------------------------------------
def test_many_instances_reset_in_any_order_keep_separate_memories():
    rng = random.Random(7)
    store = MemoryStore()
    keys = [f"inst-{i}" for i in range(4)]
    bias = {k: 0.001 * (i + 1) for i, k in enumerate(keys)}
    ctrls = {k: core(store, key=k, samples=40) for k in keys}
    expected = {k: np.zeros((40, 3)) for k in keys}
    counts = dict.fromkeys(keys, 0)
    for _ in range(10):
        k = rng.choice(keys)
        c = ctrls[k]
        z = run_core_trial(c, bias=bias[k])
        expected[k] = learning_update(expected[k], z, c.gains.learning_gain, c.gains.lead)
        counts[k] += 1
        c.next_trial()
        if rng.random() < 0.3:                  # a new object under the same key (fmi2Reset)
            ctrls[k] = core(store, key=k, samples=40)
    for k in keys:
        p = store.peek(k)
        assert (p.trials if p else 0) == counts[k]
        np.testing.assert_array_equal(p.feedforward if p else np.zeros((40, 3)), expected[k])


def test_two_fmu_instances_in_one_process_keep_separate_memories(fmus):
    a, b = RawController(fmus["controller"], "many-a"), RawController(fmus["controller"], "many-b")
    try:
        pa, pb = short_parameters(n=30), short_parameters(n=30)
        for fmu, bias in ((a, 0.001), (b, -0.002), (a, 0.001), (b, -0.002), (b, -0.002)):
            assert fmu.initialise(pa if fmu is a else pb) == OK
            for j in range(30):
                fmu.set_inputs([bias, 2.017, 1.885], [0, 0, 0], [0, 0, 0])
                assert fmu.step(j * H) == OK
            assert fmu.reset() == OK
        assert a.initialise(pa) == OK and b.initialise(pb) == OK
        assert a.integer("trial") == 2 and b.integer("trial") == 3
        assert a.real("m[1]") != b.real("m[1]")
    finally:
        a.close()
        b.close()


HOLD = """
import sys, time
sys.path[:0] = {paths!r}
from lic_controller.memory import lock_memory_file
lock_memory_file({f!r}, "holder")
print("locked", flush=True)
time.sleep(60)
"""


def test_a_memory_file_in_use_by_another_process_is_refused(tmp_path):
    import lic_controller
    f = str(tmp_path / "m.json")
    holder = subprocess.Popen([sys.executable, "-c", HOLD.format(
        paths=[str(Path(lic_controller.__file__).parents[1])], f=f)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(MemoryFileError, match=f"in use by another process \\(pid {holder.pid}"):
            core(MemoryStore(), key="second", memory_file=f)
    finally:
        holder.kill()
        holder.wait()
    ctrl = core(MemoryStore(), key="second", memory_file=f)   # the kernel dropped the lock
    run_core_trial(ctrl)
    unlock_memory_files("second")
    assert read_profile_file(f).trials == 1


def test_two_keys_of_one_process_do_not_share_a_memory_file(tmp_path):
    f = str(tmp_path / "m.json")
    lock_memory_file(f, "first")
    try:
        with pytest.raises(MemoryFileError, match="already used by controller 'first'"):
            core(MemoryStore(), key="other", memory_file=f)
    finally:
        unlock_memory_files("first")
    core(MemoryStore(), key="other", memory_file=f)
    unlock_memory_files("other")


def test_two_lic_runs_on_one_memory_file(fmus, tmp_path):
    """The second run is refused while the first learns into the file; the file stays valid."""
    f = tmp_path / "shared.json"
    cfg = tmp_path / "s.toml"
    cfg.write_text("[trial]\ntrials = 200\nsamples = 1200\n")
    args = ["run", "--config", str(cfg), "--memory-file", str(f), "--no-progress",
            "--build-dir", str(fmus["controller"].parent)]
    first = subprocess.Popen(LIC + args + ["--out", str(tmp_path / "a")], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    try:
        while not f.exists() and first.poll() is None:      # the first trial was committed
            time.sleep(0.05)
        second = cli(*args, "--out", str(tmp_path / "b"))
        assert first.poll() is None, "the first run ended too early for this test"
    finally:
        first.kill()
        first.communicate()
    assert second.returncode == 2 and "in use by another process" in second.stderr, second.stderr
    assert f"pid {first.pid}" in second.stderr and "Traceback" not in second.stderr
    assert not (tmp_path / "b" / "summary.json").exists()
    memory = read_profile_file(str(f))
    assert memory.trials >= 1
    assert resume_point(read_summary(tmp_path / "a"), memory.trials)["dropped"] == []


# -- 4. crashes -------------------------------------------------------------------------------
CRASH_TOML = "[trial]\ntrials = 8\nsamples = 1200\n"


def _valid_results(out: Path):
    """Every trial the summary lists is readable in trials.h5 with full-length signals."""
    summary = read_summary(out)
    listed = [m["trial"] for m in summary["trials"]]
    assert listed == sorted(listed)
    with h5py.File(out / "trials.h5", "r") as h5:
        for k in listed:
            assert h5[f"trial_{k:03d}/X"].shape == (1200, 3)
            assert np.all(np.isfinite(h5[f"trial_{k:03d}/w"][()]))
    return summary


def test_sigkill_at_random_moments_then_resume_gives_the_uninterrupted_profile(fmus, tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text(CRASH_TOML)
    build = str(fmus["controller"].parent)
    done = cli("run", "--config", str(cfg), "--out", str(tmp_path / "ref"), "--build-dir", build,
               "--no-progress")
    assert done.returncode == 0, done.stderr
    ref_profile = read_profile_file(str(tmp_path / "ref" / "memory.json")).feedforward
    rng = random.Random(2024)
    out = tmp_path / "run"
    kills = 0
    first = True
    while True:
        args = (["run", "--config", str(cfg), "--out", str(out), "--build-dir", build,
                 "--no-progress"] if first else ["run", "--resume", str(out), "--build-dir", build,
                                                 "--no-progress"])
        proc = subprocess.Popen(LIC + args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        if kills < 4:
            # wait for the table header or a trial row, then kill part-way into a trial
            rows = rng.randint(0, 2)
            for _ in range(rows + 3):
                if not proc.stdout.readline():
                    break
            time.sleep(rng.uniform(0.0, 0.2))
            proc.send_signal(signal.SIGKILL)
            proc.wait()
            kills += 1
            if (out / "summary.json").exists():
                first = False
                summary = _valid_results(out)
                if (out / "memory.json").exists():
                    memory = read_profile_file(str(out / "memory.json"))
                    point = resume_point(summary, memory.trials)
                    assert point["dropped"] == [] and len(point["lost"]) <= 1
            continue
        stdout, stderr = proc.communicate(timeout=300)
        assert proc.returncode == 0, stderr
        break
    assert kills == 4
    summary = _valid_results(out)
    assert summary["status"] == "complete" and [m["trial"] for m in summary["trials"]] == list(range(8))
    final = read_profile_file(str(out / "memory.json"))
    assert final.trials == 8
    np.testing.assert_array_equal(final.feedforward, ref_profile)
    with h5py.File(out / "trials.h5", "r") as h5:
        np.testing.assert_array_equal(h5["final_profile"][()], ref_profile)


def test_resume_replays_a_trial_whose_results_were_lost(fmus, tmp_path):
    """Killed after the memory commit of trial 2 and before its results: the trial is re-run
    without learning on FILE.bak, which gives exactly its time series."""
    s = default_scenario().with_overrides({"trial": {"samples": 300, "trials": 3},
                                           "noise": {"force_std": 0.2}})
    out, f = tmp_path / "o", str(tmp_path / "o" / "memory.json")
    full = run_scenario(s, engine="in-process", out_dir=out, memory_file=f, plots=False)
    lines = (out / "trials.jsonl").read_text().splitlines(keepends=True)
    (out / "trials.jsonl").write_text("".join(lines[:2]))       # trial 2's record lost
    summary = json.loads((out / "summary.json").read_text())
    summary["trials"] = summary["trials"][:2]
    summary["status"] = "running"
    (out / "summary.json").write_text(json.dumps(summary))
    resumed = resume_run(out, plots=False)
    assert resumed.extra["replayed"] == [2] and resumed.extra["resumed_at"] == 3
    with h5py.File(out / "trials.h5", "r") as h5:
        np.testing.assert_array_equal(h5["trial_002/X"][()], full.records[2].X)
        np.testing.assert_array_equal(h5["trial_002/m"][()], full.records[2].m)
    assert read_profile_file(f).trials == 3
    assert read_summary(out)["status"] == "complete"


def test_resume_refusals(tmp_path):
    cfg = tmp_path / "s.toml"
    cfg.write_text("[trial]\ntrials = 1\nsamples = 50\n")
    proc = cli("run", "--resume", str(tmp_path / "nothing"))
    assert proc.returncode == 2 and "not a results folder" in proc.stderr
    proc = cli("run", "--resume", str(tmp_path), "--config", str(cfg))
    assert proc.returncode == 2 and "--config" in proc.stderr
    out = tmp_path / "o"
    assert cli("run", "--config", str(cfg), "--out", str(out), "--engine", "in-process",
               "--no-progress").returncode == 0
    proc = cli("run", "--config", str(cfg), "--out", str(out), "--engine", "in-process",
               "--no-progress")
    assert proc.returncode == 2 and "already holds a run" in proc.stderr
