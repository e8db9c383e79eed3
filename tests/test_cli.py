"""The ``lic`` command line: one name for one thing, no abbreviations, one-line errors with a
"did you mean", what the commands say (build up to date, a build announced, the sweep's
table), and the refusals (``--at-time`` past the trial)."""
from __future__ import annotations

import argparse
import json
import subprocess
import sys

import pytest
from lic_controller.parameters import ParameterError

from lic.analysis import analyze
from lic.cli import build_parser, main
from lic.scenario import DEFAULT_SCENARIO, default_scenario
from lic.sweep import RUNS_DIR, read_table
from lic.sweep.plot import KEY_UNITS, key_label


def _subparsers():
    parser = build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return parser, action.choices


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err and "usage:" not in err, err
    return err


def test_every_command_is_listed_and_takes_no_abbreviations():
    parser, commands = _subparsers()
    assert set(commands) == {"build", "run", "analyze", "sweep", "plot", "export-ssp"}
    assert not parser.allow_abbrev
    assert not [name for name, p in commands.items() if p.allow_abbrev]


@pytest.mark.parametrize("argv, nearest", [
    (["run", "--trails", "5"], "--trials"),
    (["run", "--tri", "2"], "--trials"),              # an abbreviation is not accepted
    (["sweep", "spec.toml", "--keep-run"], "--keep-runs"),
    (["analyze", "--horizn", "3"], "--horizon"),
    (["build", "--build-dri", "b"], "--build-dir"),
    (["rnu"], "'run'"),
    (["run", "--engine", "fmx"], "'fmu'"),
])
def test_a_mistyped_command_or_option_exits_2_with_the_nearest_spelling(capsys, argv, nearest):
    assert main(argv) == 2
    err = _one_line_error(capsys)
    assert f"did you mean {nearest}?" in err
    command = argv[0] if argv[0] in _subparsers()[1] else None
    assert err.startswith(f"lic {command}: error:" if command else "lic: error:")


def test_help_and_version_exit_0(capsys):
    assert main(["--version"]) == 0
    assert main(["plot", "--help"]) == 0
    assert "--trials LIST" in capsys.readouterr().out


def test_help_and_a_scara_run_import_neither_the_analysis_nor_the_plots_nor_pinocchio(tmp_path):
    """Start-up pays only for the command that runs: ``lic --help`` and every sub-command's
    parser import no scipy (which python-control, bound lazily by :mod:`lic.lazy`, would
    import), matplotlib or pinocchio; a SCARA run without plots imports none of them either
    (pinocchio is for robot scenarios)."""
    cfg = tmp_path / "short.toml"
    cfg.write_text("[trial]\ntrials = 1\nsamples = 120\n")
    script = f"""
import sys
from lic.cli import main
heavy = ("scipy", "matplotlib", "pinocchio")
assert main(["--help"]) == 0 and main(["analyze", "--help"]) == 0
print("HELP", [m for m in heavy if m in sys.modules])
assert main(["run", "--config", {str(cfg)!r}, "--engine", "in-process", "--no-plots",
             "--no-progress", "--out", {str(tmp_path / "run")!r}]) == 0
print("RUN", [m for m in heavy if m in sys.modules])
"""
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert "HELP []" in out.stdout and "RUN []" in out.stdout, out.stdout


def test_lic_build_uses_build_dir_says_up_to_date_and_keeps_the_old_spelling(tmp_path, capsys):
    build = tmp_path / "build"
    assert main(["export-ssp", "--build-dir", str(build), "--out", str(tmp_path / "x.ssp")]) == 0
    captured = capsys.readouterr()
    assert "building LearningImpedanceController.fmu and ScaraPlant.fmu" in captured.err
    assert main(["build", "--build-dir", str(build)]) == 0
    out = capsys.readouterr().out
    assert out.count("(up to date)") == 2 and "building" not in out
    assert main(["build", "--out", str(build)]) == 0
    captured = capsys.readouterr()
    assert "--out is deprecated, use --build-dir" in captured.err
    assert captured.out.count("(up to date)") == 2
    (build / "ScaraPlant.fmu").unlink()
    assert main(["build", "--build-dir", str(build)]) == 0
    out = capsys.readouterr().out
    assert "building ScaraPlant.fmu into" in out
    assert "ScaraPlant.fmu  (built)" in out and "LearningImpedanceController.fmu  (up to date)" in out
    assert main(["build", "--help"]) == 0
    assert "--out" not in capsys.readouterr().out      # the old spelling is not offered


def test_no_build_is_announced_for_the_in_process_engine(tmp_path, capsys):
    cfg = tmp_path / "short.toml"
    cfg.write_text("[trial]\ntrials = 1\nsamples = 120\n")
    build = tmp_path / "never-built"
    assert main(["run", "--config", str(cfg), "--engine", "in-process", "--build-dir", str(build),
                 "--out", str(tmp_path / "run"), "--no-progress"]) == 0
    assert "building" not in capsys.readouterr().err and not build.exists()


def test_analyze_horizon_replaces_trials_which_still_works_with_a_note(capsys):
    args = build_parser().parse_args(["analyze", "--trials", "4"])
    assert args.horizon == 4 and "--trials is deprecated, use --horizon" in capsys.readouterr().err
    assert build_parser().parse_args(["analyze"]).horizon == 10
    assert main(["analyze", "--horizon", "0"]) == 2
    assert "'--horizon' = 0" in _one_line_error(capsys)


@pytest.mark.parametrize("value", ["100", "-0.5", "nan"])
def test_at_time_outside_the_trial_is_refused_with_the_range(capsys, value):
    assert main(["analyze", "--at-time", value]) == 2
    err = _one_line_error(capsys)
    assert "'--at-time'" in err and "0 <= T <= 14.75 s" in err
    with pytest.raises(ParameterError, match=r"'at_time' = 100.*14\.75"):
        analyze(default_scenario(), at_time=100.0)


def test_analyze_names_joints_theta_in_json_and_θ_in_the_table(capsys):
    cfg_args = ["analyze", "--horizon", "2"]
    assert main(cfg_args) == 0
    table = capsys.readouterr().out
    rows = [line.split()[0] for line in table.splitlines()[2:] if line[:1] in "zθ"]
    assert {"z1", "θ2", "θ3", "θ2+θ3"} <= set(rows) and "theta2" not in table
    assert main([*cfg_args, "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert set(doc["joints"]) == {"z1", "theta2", "theta3"} and "theta2+theta3" not in table


def test_every_numeric_scenario_key_has_a_unit_on_the_sweep_plot():
    numeric = [f"{section}.{key}" for section, keys in DEFAULT_SCENARIO.items()
               if isinstance(keys, dict) for key, value in keys.items()
               if not isinstance(value, (bool, str))]
    assert not [k for k in numeric if k not in KEY_UNITS]
    assert key_label("controller.beta[1]") == "controller.beta[1] (z1) [-]"
    assert key_label("controller.k1[2]") == "controller.k1[2] (θ2) [N m s/rad]"
    assert key_label("environment.contact_stiffness") == "environment.contact_stiffness [N/m]"


def test_lic_sweep_prints_its_table_and_applies_keep_runs_and_analyze_to_finished_runs(
        tmp_path, capsys):
    spec = tmp_path / "spec.toml"
    spec.write_text('name = "flags"\n[scenario]\ntrial = { trials = 2, samples = 240 }\n'
                    '[grid]\n"controller.beta[1]" = [1.0, 1.5]\n')
    out = tmp_path / "out"
    base = ["sweep", str(spec), "--out", str(out), "--workers", "1", "--no-progress"]
    assert main(base) == 0
    text = capsys.readouterr().out
    assert "a local cluster of 1 worker ->" in text and "worker(s)" not in text
    header = next(line for line in text.splitlines() if "run_id" in line)
    assert "controller.beta[1]" in header and "rms w θ2 [N m]" in header
    assert sum(line.split()[2:3] == ["ok"] for line in text.splitlines()) == 2
    assert "2 run(s) executed, 0 resumed" in text

    assert main([*base, "--keep-runs", "--analyze"]) == 0      # the same folder, more asked
    text = capsys.readouterr().out
    assert "2 run(s) executed (2 of them finished before, run again for --keep-runs and " \
           "--analyze), 0 resumed" in text
    table = read_table(out)
    for run_id in table["run_id"]:
        assert (out / RUNS_DIR / run_id / "summary.json").exists()
    assert table["analysis.z1.free.verdict"].notna().all()

    assert main([*base, "--keep-runs", "--analyze"]) == 0      # now nothing is missing
    assert "0 run(s) executed, 2 resumed" in capsys.readouterr().out


def test_lic_run_called_from_python_gives_the_callers_signal_mask_back(tmp_path, capsys):
    """``lic`` holds SIGINT/SIGTERM once a run's files are complete, until its process exits;
    ``main(argv)`` from Python (a test, a notebook) must not leave them blocked for the rest
    of the caller's life (a forked child would inherit the mask and ignore Ctrl-C)."""
    import signal
    before = signal.pthread_sigmask(signal.SIG_BLOCK, set())
    config = tmp_path / "s.toml"
    config.write_text("[trial]\nsamples = 20\ntrials = 1\n")
    code = main(["run", "--config", str(config), "--out", str(tmp_path / "o"),
                 "--engine", "in-process", "--no-progress", "--no-plots"])
    assert code == 0, capsys.readouterr().err
    assert signal.pthread_sigmask(signal.SIG_BLOCK, set()) == before
