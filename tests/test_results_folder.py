"""The results folder and the memory file under misuse (issue 11) and ``lic run``'s console
(issue 12): the folder's lock against concurrent runs, resumes and sweeps; memory-file paths
(links, FIFOs, devices, oversized files, a lock path that is a folder); ``--resume``
checking the memory file against the run (gains, counters, content; ``--force``); the
long-run layout (every trial's measures in ``trials.jsonl``, the time series of chosen
trials, ``X_d``); the console's table, progress and messages.

Through the real CLI in subprocesses (``lic run`` as a user runs it) and the Python API on
real files; the in-process engine and short trials where the behaviour does not depend on
the engine.
"""
from __future__ import annotations

import json
import os
from pathlib import Path
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from lic.experiment import resume_run, run_scenario
from lic.metrics import reference_on_grid
from lic.results import (keeps_series, lock_results, read_metrics, read_reference,
                         read_reference_series, read_summary,
                         read_trial, series_trials)
from lic.scenario import default_scenario
from lic_controller.memory import (MAX_FILE_BYTES, LearnedProfile, backup_path, gains_record,
                                   read_profile_file, write_profile_file)

LIC = [sys.executable, "-m", "lic.cli"]
SHORT = "[trial]\ntrials = {trials}\nsamples = {samples}\n"


def cli(*args, timeout=300, cwd=None):
    return subprocess.run(LIC + [str(a) for a in args], capture_output=True, text=True,
                          timeout=timeout, cwd=cwd)


def config(tmp_path, trials=2, samples=60, extra="", name="s.toml"):
    path = tmp_path / name
    path.write_text(SHORT.format(trials=trials, samples=samples) + extra)
    return path


def run_fast(tmp_path, out, *args, trials=2, samples=60, extra=""):
    return cli("run", "--config", config(tmp_path, trials, samples, extra), "--out", out,
               "--engine", "in-process", "--no-progress", "--no-plots", *args)


def one_line_error(proc, code=2):
    assert proc.returncode == code, (proc.returncode, proc.stdout, proc.stderr)
    assert "Traceback" not in proc.stderr, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    return proc.stderr


# -- the results folder's lock ----------------------------------------------------------------
def test_two_runs_into_one_folder_one_proceeds_the_other_touches_nothing(tmp_path):
    cfg = config(tmp_path, trials=6, samples=600)
    for attempt in range(3):
        out = tmp_path / f"o{attempt}"
        procs = [subprocess.Popen(LIC + ["run", "--config", str(cfg), "--out", str(out),
                                         "--engine", "in-process", "--no-progress", "--no-plots",
                                         "--memory-file", str(tmp_path / f"m{attempt}-{i}.json")],
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
                 for i in range(2)]
        results = [p.communicate(timeout=300) + (p.returncode,) for p in procs]
        codes = sorted(r[2] for r in results)
        assert codes == [0, 2], results
        winner = [i for i, r in enumerate(results) if r[2] == 0][0]
        loser = results[1 - winner]
        assert "in use by another process" in loser[1] or "already holds a run" in loser[1], loser
        assert loser[0] == "", loser[0]          # nothing printed before the refusal
        summary = read_summary(out)
        assert summary["memory_file"] == str(tmp_path / f"m{attempt}-{winner}.json")
        assert not (tmp_path / f"m{attempt}-{1 - winner}.json").exists()
        assert [m["trial"] for m in summary["trials"]] == list(range(6))
        assert series_trials(out) == list(range(6))


def test_a_held_folder_refuses_run_resume_and_sweep_before_touching_it(tmp_path):
    out = tmp_path / "o"
    assert run_fast(tmp_path, out).returncode == 0
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    spec = tmp_path / "spec.toml"
    spec.write_text('name = "x"\n[scenario]\ntrial = { trials = 1, samples = 20 }\n'
                    '[grid]\n"controller.beta[1]" = [0.5, 1.0]\n')
    with lock_results(out, "lic sweep"):         # what lic sweep holds while it runs
        for args in (["run", "--resume", out], ["run", "--config", config(tmp_path), "--out", out,
                                                "--engine", "in-process"],
                     ["sweep", spec, "--out", out, "--no-progress"]):
            text = one_line_error(cli(*args, timeout=120))
            assert "in use by another process" in text and f"pid {os.getpid()}" in text, text
    after = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    assert after == before
    assert not (out / ".lock").exists()           # released and removed


def test_a_refused_resume_of_a_live_run_writes_nothing(tmp_path):
    cfg = config(tmp_path, trials=200, samples=300)
    out = tmp_path / "live"
    live = subprocess.Popen(LIC + ["run", "--config", str(cfg), "--out", str(out), "--engine",
                                   "in-process", "--no-progress", "--no-plots"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        for _ in range(5):                       # its header and a couple of trials
            live.stdout.readline()
        proc = cli("run", "--resume", out)
        assert live.poll() is None, "the run ended too early for this test"
    finally:
        live.kill()
        live.communicate()
    text = one_line_error(proc)
    assert f"pid {live.pid}" in text
    assert "resumed" not in read_summary(out)


# -- memory-file paths -----------------------------------------------------------------------
def test_a_linked_memory_file_is_followed_and_the_link_kept(tmp_path):
    target = tmp_path / "store" / "profile.json"
    target.parent.mkdir()
    assert run_fast(tmp_path, tmp_path / "a", "--memory-file", target, trials=1).returncode == 0
    link = tmp_path / "memory.json"
    link.symlink_to(target)
    assert run_fast(tmp_path, tmp_path / "b", "--memory-file", link).returncode == 0
    assert link.is_symlink() and read_profile_file(str(target)).trials == 3
    assert Path(backup_path(str(link))) == target.with_name("profile.json.bak")
    assert read_profile_file(str(target) + ".bak").trials == 2
    assert sorted(p.name for p in target.parent.iterdir()) == ["profile.json", "profile.json.bak"]
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith("memory")) == ["memory.json"]


@pytest.mark.parametrize("make, words", [
    (lambda p: p.symlink_to(p.parent / "nowhere.json"), "cannot be followed (its target does not exist)"),
    (lambda p: p.symlink_to(p), "cannot be followed (a link loop)"),
    (lambda p: os.mkfifo(p), "is a FIFO"),
    (lambda p: p.symlink_to("/dev/zero"), "is a device"),
    (lambda p: p.mkdir(), "is a directory"),
    (lambda p: os.truncate(p.open("wb").name, MAX_FILE_BYTES + 1), "bytes, more than"),
])
def test_unusable_memory_file_paths_are_refused_at_once(tmp_path, make, words):
    f = tmp_path / "memory.json"
    make(f)
    start = time.monotonic()
    text = one_line_error(run_fast(tmp_path, tmp_path / "o", "--memory-file", f))
    assert words in text and str(f) in text, text
    assert time.monotonic() - start < 60          # a FIFO does not block
    assert not (tmp_path / "o" / "summary.json").exists()


def test_a_lock_path_that_is_a_folder_is_refused(tmp_path):
    f = tmp_path / "memory.json"
    Path(str(f) + ".lock").mkdir()
    text = one_line_error(run_fast(tmp_path, tmp_path / "o", "--memory-file", f))
    assert "cannot lock" in text and str(f) + ".lock" in text


def _forged(path, scenario, feedforward, trials, gains=None):
    """A memory file with a valid checksum (as a user's tool could write it)."""
    profile = LearnedProfile(np.zeros((scenario.grid.samples, 3)), scenario.grid.step_size,
                             trials, trials, gains if gains is not None else gains_record(scenario.gains))
    doc = profile.to_document()
    doc["feedforward"] = feedforward
    doc.pop("sha256")
    from lic_controller.memory import _checksum
    doc["sha256"] = _checksum(doc)
    Path(path).write_text(json.dumps(doc))


@pytest.mark.parametrize("value, words", [(1e300, "beyond"), (10**400, "malformed")])
def test_a_memory_file_with_absurd_values_is_refused(tmp_path, value, words):
    s = default_scenario().with_overrides({"trial": {"samples": 60}})
    f = tmp_path / "m.json"
    _forged(f, s, [[value, 0.0, 0.0]] * 60, 1)
    text = one_line_error(run_fast(tmp_path, tmp_path / "o", "--memory-file", f))
    assert words in text and str(f) in text


def test_clean_exit_leaves_no_lock_files(tmp_path):
    out = tmp_path / "o"
    assert run_fast(tmp_path, out).returncode == 0
    assert sorted(p.name for p in out.iterdir()) == [
        "memory.json", "memory.json.bak", "summary.json", "trials.h5", "trials.jsonl"]


# -- --resume checks the memory file -----------------------------------------------------------
def test_resume_refuses_another_runs_memory_file_and_force_records_it(tmp_path):
    out, other = tmp_path / "o", tmp_path / "other"
    assert run_fast(tmp_path, out, trials=3).returncode == 0
    summary = json.loads((out / "summary.json").read_text())
    summary["status"] = "interrupted"            # as if it had been stopped
    (out / "summary.json").write_text(json.dumps(summary))
    # a memory learned with other gains on the same grid, copied over the run's
    assert run_fast(tmp_path, other, trials=3,
                    extra="[controller]\nk1 = [90.0, 12.0, 12.0]\n").returncode == 0
    (out / "memory.json").write_bytes((other / "memory.json").read_bytes())
    text = one_line_error(cli("run", "--resume", out))
    assert "k1: the memory file records [90.0, 12.0, 12.0], the run [100.0, 12.0, 12.0]" in text
    assert "--force" in text and "Traceback" not in text
    assert json.loads((out / "summary.json").read_text())["status"] == "interrupted"
    forced = cli("run", "--resume", out, "--force", "--no-plots", "--no-progress")
    assert forced.returncode == 0, forced.stderr
    assert "warning" in forced.stderr and "k1" in forced.stderr
    warnings = read_summary(out)["warnings"]
    assert any("k1" in w for w in warnings), warnings


def test_resume_refuses_a_memory_of_the_same_gains_but_other_content(tmp_path):
    out, other = tmp_path / "o", tmp_path / "other"
    assert run_fast(tmp_path, out, trials=3).returncode == 0
    assert run_fast(tmp_path, other, trials=3,
                    extra="[environment]\ncontact_stiffness = 9000.0\n").returncode == 0
    summary = json.loads((out / "summary.json").read_text())
    summary["status"] = "aborted"
    (out / "summary.json").write_text(json.dumps(summary))
    (out / "memory.json").write_bytes((other / "memory.json").read_bytes())
    text = one_line_error(cli("run", "--resume", out))
    assert "not the one this run committed after trial 2" in text


def test_resume_refuses_a_forged_trial_counter(tmp_path):
    out = tmp_path / "o"
    assert run_fast(tmp_path, out, trials=3, samples=60).returncode == 0
    summary = json.loads((out / "summary.json").read_text())
    summary["status"] = "running"
    (out / "summary.json").write_text(json.dumps(summary))
    s = default_scenario().with_overrides({"trial": {"samples": 60}})
    _forged(out / "memory.json", s, read_profile_file(str(out / "memory.json")).feedforward.tolist(), 40)
    text = one_line_error(cli("run", "--resume", out))
    assert "40 trials" in text and "more than the 3 it planned" in text


def test_resume_of_a_finished_run_says_so_and_does_nothing(tmp_path):
    out = tmp_path / "o"
    assert run_fast(tmp_path, out).returncode == 0
    before = {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in out.iterdir()}
    proc = cli("run", "--resume", out)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == f"the run in {out} is finished (2 of 2 trials recorded); nothing to do"
    assert {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in out.iterdir()} == before


def test_a_new_run_refuses_a_memory_learned_with_other_gains_unless_forced(tmp_path):
    f = tmp_path / "m.json"
    assert run_fast(tmp_path, tmp_path / "a", "--memory-file", f).returncode == 0
    other = "[controller]\nbeta = [1.0, 1.0, 1.0]\n"
    text = one_line_error(run_fast(tmp_path, tmp_path / "b", "--memory-file", f, extra=other))
    assert "beta: the memory file records [1.5, 1.0, 1.0], the run [1.0, 1.0, 1.0]" in text
    assert "controller-" not in text               # no internal instance name
    proc = run_fast(tmp_path, tmp_path / "b", "--memory-file", f, "--force", extra=other)
    assert proc.returncode == 0 and "warning" in proc.stderr and "beta" in proc.stderr
    assert any("beta" in w for w in read_summary(tmp_path / "b")["warnings"])


def test_a_memory_on_another_grid_names_no_instance_and_no_useless_backup(tmp_path):
    f = tmp_path / "m.json"
    for _ in range(2):       # a .bak exists, learned on the same (other) grid
        assert run_fast(tmp_path, tmp_path / f"a{_}", "--memory-file", f, samples=50).returncode == 0
    proc = run_fast(tmp_path, tmp_path / "b", "--memory-file", f, samples=60)
    text = one_line_error(proc)
    assert "grid of 50 samples" in text and "60 samples" in text and "--fresh" in text
    assert "controller-" not in text and ".bak" not in text, text
    assert proc.stdout == ""


# -- the long-run layout -----------------------------------------------------------------------
def test_a_long_run_keeps_every_trials_measures_and_chosen_time_series(tmp_path, monkeypatch):
    import lic.results.writer as writer
    monkeypatch.setattr(writer, "SUMMARY_TRIALS_MAX", 100)     # a "long" run of 260 trials
    s = default_scenario().with_overrides({"trial": {"samples": 12, "trials": 260}})
    out = tmp_path / "long"
    run_scenario(s, engine="in-process", out_dir=out, memory_file=str(out / "memory.json"),
                 plots=False, keep_records=False)
    on_disk = json.loads((out / "summary.json").read_text())
    assert "trials" not in on_disk and on_disk["trials_file"] == "trials.jsonl"
    assert on_disk["series_every"] == 3 and on_disk["trials_recorded"] == 260
    metrics = read_metrics(out)
    assert [m["trial"] for m in metrics] == list(range(260))
    assert [m["trial"] for m in read_summary(out)["trials"]] == list(range(260))
    kept = series_trials(out)
    assert kept == [k for k in range(260) if keeps_series(k, 3, 260)]
    assert {0, 1, 2, 3, 5, 10, 20, 50, 100, 200, 259} <= set(kept)
    assert 4 not in kept and 7 not in kept and len(kept) < 100
    assert on_disk["final"]["trials"] == 260


def test_a_default_run_keeps_every_trial_and_the_reference(tmp_path):
    s = default_scenario().with_overrides({"trial": {"samples": 80, "trials": 4}})
    out = tmp_path / "o"
    result = run_scenario(s, engine="in-process", out_dir=out, memory_file=str(out / "m.json"),
                          plots=False)
    assert series_trials(out) == [0, 1, 2, 3]
    assert [m["trial"] for m in json.loads((out / "summary.json").read_text())["trials"]] == [0, 1, 2, 3]
    ref = read_reference_series(out)
    np.testing.assert_array_equal(read_reference(out), ref["X_d"])
    xd, xd_dot, xd_ddot = reference_on_grid(s)
    np.testing.assert_array_equal(ref["X_d"], xd)
    np.testing.assert_array_equal(ref["Xdot_d"], xd_dot)
    np.testing.assert_array_equal(ref["time"], s.grid.times())
    trial = read_trial(out, 3)
    np.testing.assert_array_equal(trial["X_d"], xd)
    np.testing.assert_array_equal(trial["X"], result.records[3].X)
    with h5py.File(out / "trials.h5") as h5:
        assert h5.attrs["layout"] == "consolidated" and h5["reference/X_d"].shape == (80, 3)


def test_a_plot_that_fails_does_not_lose_the_run(tmp_path, monkeypatch):
    import lic.plots

    def broken(out_dir):
        raise KeyError("trial_005")
    monkeypatch.setattr(lic.plots, "plot_results", broken)
    s = default_scenario().with_overrides({"trial": {"samples": 30, "trials": 2}})
    result = run_scenario(s, engine="in-process", out_dir=tmp_path / "o", memory_file="")
    assert read_summary(tmp_path / "o")["status"] == "complete"
    assert result.warnings == ["the plots were not drawn: KeyError: 'trial_005'"]


def test_a_write_error_names_the_file_and_exits_1(tmp_path):
    """A file-size limit (as a full disk would) while the trial's record is written."""
    out = tmp_path / "o"
    script = ("import resource, signal, sys\n"
              "signal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n"
              "resource.setrlimit(resource.RLIMIT_FSIZE, (60000, 60000))\n"
              "from lic.cli import main\nsys.exit(main(sys.argv[1:]))\n")
    proc = subprocess.run([sys.executable, "-c", script, "run", "--config",
                           str(config(tmp_path, trials=2, samples=3600)), "--out", str(out),
                           "--engine", "in-process", "--no-progress", "--no-plots"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stderr and "File too large" in proc.stderr, proc.stderr
    assert str(out) in proc.stderr                 # the file is named
    assert read_summary(out)["status"] != "running"


# -- lic run's console -------------------------------------------------------------------------
def test_nothing_is_printed_before_an_already_holds_a_run_error(tmp_path):
    out = tmp_path / "o"
    assert run_fast(tmp_path, out).returncode == 0
    proc = run_fast(tmp_path, out)
    assert "already holds a run" in one_line_error(proc) and proc.stdout == ""


def test_the_table_has_units_and_one_trial_is_one_trial(tmp_path):
    proc = run_fast(tmp_path, tmp_path / "o", trials=1)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0].startswith("scenario s: 1 trial of 60 samples at 244 Hz")
    header = lines[2]
    for column in ("rms w_z1 [N]", "rms w_θ2 [N m]", "|e_z1| [mm]", "|e_θ3| [mrad]", "F_max [N]",
                   "X_s [mm]", "time [s]"):
        assert column in header
    assert len(lines[3]) == len(header)           # the row under its header


def test_a_progress_bar_off_a_terminal_prints_lines(tmp_path):
    proc = cli("run", "--config", config(tmp_path, trials=20, samples=20), "--out", tmp_path / "o",
               "--engine", "in-process", "--no-plots")
    assert proc.returncode == 0, proc.stderr
    assert "\r" not in proc.stderr
    progress = [line for line in proc.stderr.splitlines() if "trials," in line]
    assert progress[0].startswith("s: 2/20 trials") and progress[-1].startswith("s: 20/20 trials")
    assert len(progress) == 10


def test_a_scenario_file_without_name_names_the_folder_after_the_file(tmp_path):
    cfg = config(tmp_path, trials=1, samples=20, name="stiff-plane.toml")
    proc = cli("run", "--config", cfg, "--engine", "in-process", "--no-progress", "--no-plots",
               cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    folders = list((tmp_path / "results").iterdir())
    assert len(folders) == 1 and folders[0].name.startswith("stiff-plane-")


def test_jacobi_gets_the_lead_it_needs_or_a_warning(tmp_path):
    proc = cli("run", "--config", config(tmp_path, trials=1, samples=40), "--out", tmp_path / "a",
               "--master", "jacobi", "--engine", "in-process", "--no-progress", "--no-plots")
    assert proc.returncode == 0, proc.stderr
    assert "lead 2 (the jacobi master's loop delay" in proc.stdout.splitlines()[0]
    assert read_summary(tmp_path / "a")["scenario"]["controller"]["lead"] == 2
    explicit = config(tmp_path, trials=1, samples=40, extra="[controller]\nlead = 1\n", name="l.toml")
    proc = cli("run", "--config", explicit, "--out", tmp_path / "b", "--master", "jacobi",
               "--engine", "in-process", "--no-progress", "--no-plots")
    assert proc.returncode == 0, proc.stderr
    assert "warning: lead 1 is less than the jacobi master's loop delay of 2" in proc.stderr
    assert read_summary(tmp_path / "b")["scenario"]["controller"]["lead"] == 1
    proc = cli("run", "--config", config(tmp_path, trials=1, samples=40), "--out", tmp_path / "c",
               "--engine", "in-process", "--no-progress", "--no-plots")
    assert "lead" not in proc.stdout.splitlines()[0]      # Gauss-Seidel: lead 1 is right


@pytest.mark.parametrize("content, words", [
    (b"\xff\xfe[trial]\n", "is not UTF-8 text"),
    (b"[trial]\nseed = " + b"9" * 400 + b"\n", "'trial.seed' is an integer of 400 digits"),
    (b'name = "a\\u0000b"\n', "'name' must be a file name"),
    (b"a = " + b"[" * 5000 + b"]" * 5000 + b"\n", "nests"),
])
def test_bad_scenario_files_are_one_line_errors(tmp_path, content, words):
    cfg = tmp_path / "bad.toml"
    cfg.write_bytes(content)
    text = one_line_error(cli("run", "--config", cfg, "--out", tmp_path / "o", "--engine", "in-process"))
    assert words in text, text


def test_an_out_that_is_a_file_is_refused(tmp_path):
    (tmp_path / "f").write_text("x")
    text = one_line_error(run_fast(tmp_path, tmp_path / "f"))
    assert "is not a folder" in text
    text = one_line_error(run_fast(tmp_path, tmp_path / "f" / "sub"))
    assert "cannot be made a folder" in text or "is not a folder" in text
