"""Sweeps of learning runs (lic.sweep, ``lic sweep``) on a real Dask LocalCluster.

The sweeps are tiny (3 trials of 240 samples) so that a run costs ~0.1 s.
"""
from __future__ import annotations

import json
import os

import numpy as np
import pytest
from distributed import Client, WorkerPlugin

from lic import sweep
from lic.build import build_fmus
from lic.cli import main
from lic.experiment import run_scenario
from lic.scenario import scenario_from_dict

TINY = {"trial": {"trials": 3, "samples": 240}}


@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory):
    """A build folder with both FMUs, built once (shared by the workers)."""
    path = tmp_path_factory.mktemp("fmus")
    build_fmus(path)
    return path


@pytest.fixture(scope="module")
def client():
    """A real LocalCluster: two single-threaded worker processes on loopback."""
    cluster = sweep.local_cluster(2)
    with Client(cluster) as c:
        yield c
    cluster.close()


def tiny_spec(kinds: dict, **top) -> sweep.SweepSpec:
    return sweep.spec_from_dict({"name": "t", "scenario": TINY, **kinds, **top})


# ----------------------------------------------------------------------------- spec, plan

@pytest.mark.parametrize("key, words", [
    ("control.beta", ["'control'", "allowed", "controller"]),
    ("controller.betta", ["'betta'", "allowed", "beta"]),
    ("controller", ["section", "beta"]),
    ("controller.beta[4]", ["out of range", "1 .. 3"]),
    ("controller.beta[0]", ["out of range", "1 .. 3"]),
    ("controller.lead[1]", ["not a per-joint vector"]),
    ("controller beta", ["malformed"]),
])
def test_bad_keys_are_refused_with_the_allowed_values(key, words):
    with pytest.raises(sweep.SweepSpecError) as err:
        tiny_spec({"grid": {key: [1.0]}})
    for word in words:
        assert word in str(err.value)


def test_spec_errors_name_what_is_allowed(tmp_path):
    with pytest.raises(sweep.SweepSpecError, match="allowed: name, base"):
        sweep.spec_from_dict({"grids": {}})
    with pytest.raises(sweep.SweepSpecError, match="varies nothing"):
        sweep.spec_from_dict({"scenario": TINY})
    with pytest.raises(sweep.SweepSpecError, match="samples"):
        sweep.spec_from_dict({"random": {"robot.m1": {"uniform": [1.0, 2.0]}}})
    with pytest.raises(sweep.SweepSpecError, match="linspace takes"):
        sweep.spec_from_dict({"grid": {"robot.m1": {"linspace": [1.0, 2.0]}}})
    with pytest.raises(sweep.SweepSpecError, match="cannot read base scenario"):
        sweep.spec_from_dict({"base": "missing.toml", "grid": {"robot.m1": [1.0]}}, base_dir=tmp_path)


def test_grid_is_the_product_and_joint_entries_set_one_joint():
    spec = tiny_spec({"grid": {"controller.beta[1]": [1.0, 1.5],
                               "environment.contact_stiffness": {"linspace": [1000.0, 3000.0, 3]}}})
    plan = sweep.plan_runs(spec)
    assert len(plan) == 6
    assert spec.parameters == ("controller.beta[1]", "environment.contact_stiffness")
    assert [r.values["environment.contact_stiffness"] for r in plan[:3]] == [1000.0, 2000.0, 3000.0]
    assert plan[0].data["controller"]["beta"] == [1.0, 1.0, 1.0]
    assert plan[3].data["controller"]["beta"] == [1.5, 1.0, 1.0]
    assert plan[0].data["trial"]["samples"] == 240
    assert len({r.run_id for r in plan}) == 6


def test_run_ids_are_stable_and_ignore_int_versus_float():
    a = sweep.plan_runs(tiny_spec({"grid": {"controller.k1[1]": [100, 120]}}))
    b = sweep.plan_runs(tiny_spec({"grid": {"controller.k1[1]": [100.0, 120.0]}}))
    c = sweep.plan_runs(tiny_spec({"grid": {"controller.k1[1]": [100.0, 121.0]}}))
    assert [r.run_id for r in a] == [r.run_id for r in b]
    assert a[0].run_id == c[0].run_id and a[1].run_id != c[1].run_id
    assert all(len(r.run_id) == 12 for r in a)


def test_unquoted_dotted_keys_and_lists_of_runs():
    spec = tiny_spec({"grid": {"robot": {"m1": [1.0, 2.0]}},
                      "list": [{"controller.beta[2]": 0.5}, {"environment": {"contact_height": -0.01}}]})
    plan = sweep.plan_runs(spec)
    assert len(plan) == 4
    assert spec.parameters == ("robot.m1", "controller.beta[2]", "environment.contact_height")
    assert plan[0].data["controller"]["beta"] == [1.5, 0.5, 1.0]
    assert plan[1].data["environment"]["contact_height"] == -0.01


def test_random_samples_are_seeded_and_in_range():
    kinds = {"random": {"samples": 5, "seed": 3, "controller.k1[1]": {"uniform": [50.0, 150.0]},
                        "environment.contact_stiffness": {"loguniform": [1e3, 1e4]},
                        "controller.lead": {"integers": [1, 3]}}}
    one, two = (sweep.plan_runs(tiny_spec(kinds)) for _ in range(2))
    assert [r.values for r in one] == [r.values for r in two]
    kinds["random"]["seed"] = 4
    other = sweep.plan_runs(tiny_spec(kinds))
    assert [r.values for r in one] != [r.values for r in other]
    for r in one:
        assert 50.0 <= r.values["controller.k1[1]"] <= 150.0
        assert 1e3 <= r.values["environment.contact_stiffness"] <= 1e4
        assert r.values["controller.lead"] in (1, 2, 3)


def test_spec_file_with_a_base_scenario_relative_to_it(tmp_path):
    (tmp_path / "base.toml").write_text("[trial]\ntrials = 2\nsamples = 200\n")
    (tmp_path / "spec.toml").write_text('base = "base.toml"\n[scenario]\ntrial = { seed = 5 }\n'
                                        '[grid]\n"robot.m3" = [1.0, 1.2]\n')
    spec = sweep.load_spec(tmp_path / "spec.toml")
    assert spec.name == "spec"
    plan = sweep.plan_runs(spec)
    assert plan[1].data["trial"] == {**plan[1].data["trial"], "trials": 2, "samples": 200, "seed": 5}
    assert plan[1].data["robot"]["m3"] == 1.2


def test_outcome_columns():
    rms = np.array([[10.0, 1.0, 1.0], [12.0, 0.5, 0.09], [0.5, 0.2, 0.05]])
    out = sweep.run_outcome(rms, bound=100.0)
    assert out["trials_run"] == 3
    assert out["rms_first_z1"] == 10.0 and out["rms_last_z1"] == 0.5
    assert out["converged_trial_z1"] == 2 and out["converged_trial_theta2"] == -1
    assert out["converged_trial_theta3"] == 1
    assert out["max_growth_z1"] == pytest.approx(1.2)
    assert out["max_growth_theta2"] == pytest.approx(0.5)
    assert not out["diverged"]
    assert sweep.run_outcome(rms, bound=11.0)["diverged"]
    assert sweep.run_outcome(np.array([[1.0, 1.0, np.nan]]))["diverged"]


# ----------------------------------------------------------------------------- on the cluster

def test_sweep_equals_runs_one_by_one_and_records_a_failing_item(client, fmu_dir, tmp_path):
    spec = tiny_spec({"grid": {"controller.beta[1]": [1.0, 2.5, 1.5]}})
    result = sweep.run_sweep(spec, tmp_path, client=client, build_dir=fmu_dir, progress=False)
    table = result.table.set_index("run_id")
    plan = sweep.plan_runs(spec)
    assert list(result.table["run_id"]) == [r.run_id for r in plan]
    assert sorted(result.executed) == sorted(r.run_id for r in plan)
    assert result.failed == 1
    bad = table.loc[plan[1].run_id]
    assert bad["status"] == "error"
    assert "ParameterError" in bad["error"] and "beta" in bad["error"] and "(0, 2)" in bad["error"]
    for run in (plan[0], plan[2]):
        row = table.loc[run.run_id]
        assert row["status"] == "ok" and not row["diverged"] and row["error"] == ""
        alone = run_scenario(scenario_from_dict(run.data), engine="in-process", keep_records=False)
        expected = sweep.run_outcome(alone.rms_impedance_error())
        for column, value in expected.items():
            if isinstance(value, float):
                assert row[column] == pytest.approx(value, rel=1e-9, abs=1e-12), column
            else:
                assert row[column] == value, column
        assert row["controller.beta[1]"] == run.values["controller.beta[1]"]
    on_disk = sweep.read_table(tmp_path)
    assert list(on_disk["run_id"]) == list(result.table["run_id"])
    assert (tmp_path / sweep.TABLE_CSV).exists() and (tmp_path / sweep.PLOT_FILE).exists()
    assert json.loads((tmp_path / sweep.PLAN_FILE).read_text())["parameters"] == ["controller.beta[1]"]


def test_resume_skips_finished_runs(client, fmu_dir, tmp_path):
    first = tiny_spec({"grid": {"controller.beta[1]": [1.0, 1.5, 2.5]}})
    done = sweep.run_sweep(first, tmp_path, client=client, build_dir=fmu_dir, progress=False)
    ids = {r.values["controller.beta[1]"]: r.run_id for r in sweep.plan_runs(first)}
    assert sorted(done.executed) == sorted(ids.values())
    # as after Ctrl-C: the same command again runs only what did not finish (the error)
    again = sweep.run_sweep(first, tmp_path, client=client, build_dir=fmu_dir, progress=False)
    assert again.executed == [ids[2.5]]
    assert sorted(again.skipped) == sorted([ids[1.0], ids[1.5]])
    before = done.table.set_index("run_id")
    after = again.table.set_index("run_id")
    for run_id in again.skipped:
        assert after.loc[run_id, "wall_time_s"] == before.loc[run_id, "wall_time_s"]
        assert after.loc[run_id, "worker"] == before.loc[run_id, "worker"]
    # a larger spec into the same folder runs only the new run
    larger = tiny_spec({"grid": {"controller.beta[1]": [1.0, 1.2, 1.5]}})
    more = sweep.run_sweep(larger, tmp_path, client=client, build_dir=fmu_dir, progress=False)
    new = {r.run_id for r in sweep.plan_runs(larger)} - set(ids.values())
    assert more.executed == sorted(new)
    assert set(more.skipped) == {ids[1.0], ids[1.5]}
    assert list(more.table["controller.beta[1]"]) == [1.0, 1.2, 1.5]
    assert (more.table["status"] == "ok").all()


def test_divergence_stops_a_run_and_is_recorded(client, fmu_dir, tmp_path):
    spec = tiny_spec({"grid": {"controller.beta[1]": [1.0, 1.5]}}, divergence_bound=1e-3)
    result = sweep.run_sweep(spec, tmp_path, client=client, build_dir=fmu_dir, progress=False)
    assert result.failed == 2
    assert (result.table["status"] == "diverged").all() and result.table["diverged"].all()
    assert (result.table["trials_run"] == 1).all()  # stopped at the first trial above the bound
    assert result.table["error"].str.contains("divergence_bound").all()


def test_a_kept_run_stopped_for_divergence_is_an_aborted_finished_folder(client, fmu_dir, tmp_path):
    """The run a sweep stops early is not left looking live or killed ("running", a lock,
    per-trial files): its folder says aborted, diverged, why, and is consolidated."""
    from lic.results import read_summary
    spec = tiny_spec({"grid": {"controller.beta[1]": [1.0]}}, divergence_bound=1e-3)
    result = sweep.run_sweep(spec, tmp_path, client=client, build_dir=fmu_dir, progress=False,
                             keep_runs=True)
    run_dir = tmp_path / "runs" / result.table["run_id"][0]
    summary = read_summary(run_dir)
    assert summary["status"] == "aborted", summary["status"]
    assert summary["aborted"]["kind"] == "diverged" and summary["aborted"]["trial"] == 0
    assert "divergence_bound" in summary["aborted"]["reason"]
    assert summary["aborted"]["committed_trials"] == 1       # the recorded trial was committed
    assert not (run_dir / "trials").exists() and not list(run_dir.glob("*.lock"))


def test_a_killed_worker_is_recorded_and_the_rest_complete(fmu_dir, tmp_path):
    spec = tiny_spec({"grid": {"controller.beta[1]": [1.0, 1.2, 1.5]}})
    victim = sweep.plan_runs(spec)[1].run_id

    class KillOnStart(WorkerPlugin):
        """Ends the worker process when the victim run starts executing (a crash)."""

        def __init__(self, run_id):
            self.run_id = run_id

        def transition(self, key, start, finish, **kwargs):
            if finish == "executing" and self.run_id in str(key):
                os._exit(3)

    cluster = sweep.local_cluster(2)
    try:
        with Client(cluster) as c:
            c.register_plugin(KillOnStart(victim))
            result = sweep.run_sweep(spec, tmp_path, client=c, build_dir=fmu_dir, progress=False)
    finally:
        cluster.close()
    table = result.table.set_index("run_id")
    assert result.failed == 1
    assert table.loc[victim, "status"] == "error"
    assert "KilledWorker" in table.loc[victim, "error"]
    assert (table.drop(index=victim)["status"] == "ok").all()


# ----------------------------------------------------------------------------- command

def test_lic_sweep_command(tmp_path, capsys):
    spec = tmp_path / "spec.toml"
    spec.write_text('name = "cli"\n[scenario]\ntrial = { trials = 2, samples = 240 }\n[grid]\n'
                    '"controller.beta[1]" = [1.0, 2.5]\n"controller.k1[1]" = [100.0, 120.0]\n')
    out = tmp_path / "out"
    status = main(["sweep", str(spec), "--out", str(out), "--workers", "2", "--keep-runs",
                   "--analyze", "--no-progress"])
    assert status == 1  # two of the four runs have beta = 2.5
    text = capsys.readouterr().out
    assert "4 run(s) executed" in text and "2 of 4 not ok" in text
    table = sweep.read_table(out)
    assert list(table["status"]).count("ok") == 2
    for file in (sweep.TABLE_PARQUET, sweep.TABLE_CSV, sweep.PLOT_FILE, sweep.PLAN_FILE):
        assert (out / file).exists(), file
    for run_id in table.loc[table["status"] == "ok", "run_id"]:
        summary = json.loads((out / sweep.RUNS_DIR / run_id / "summary.json").read_text())
        assert len(summary["trials"]) == 2
    try:
        import lic.analysis  # noqa: F401
    except ModuleNotFoundError:
        pass
    else:
        ok = table[table["status"] == "ok"]
        assert ok["analysis.z1.free.spectral_radius"].between(0.0, 2.0).all()
        assert ok["analysis.z1.free.verdict"].notna().all()
    # resumed: nothing to run for the ok rows
    assert main(["sweep", str(spec), "--out", str(out), "--workers", "1", "--no-progress"]) == 1
    assert "2 run(s) executed, 2 resumed" in capsys.readouterr().out


def test_lic_sweep_bad_spec_exits_2(tmp_path, capsys):
    spec = tmp_path / "bad.toml"
    spec.write_text('[grid]\n"controller.gamma" = [1.0]\n')
    assert main(["sweep", str(spec), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "controller.gamma" in err and "allowed" in err
