"""No kill point loses a finished trial: the process is ended (``os._exit``) at every named
step of writing a file -- the memory commit, each file of a trial's record, every step of
the run's end -- on both engines, and ``lic run --resume`` then ends with exactly the files
of an uninterrupted run (the learned profile, every trial's record and time series, the
summary), with nothing left over (issue 11). The same points with SIGINT / SIGTERM instead:
the run stops ``interrupted`` with its memory and its records agreeing (or, inside the
run's end, completes), and resumes to the same files.

The kill points are :func:`lic_controller.memory.kill_point` (``LIC_TEST_KILL_AT``,
``LIC_TEST_SIGNAL_AT``); their names and order are taken from an uninterrupted run
(``LIC_TEST_KILL_TRACE``), so a new step of writing is tested without changing this file.
Runs are forked from the test process (the real code, the real files; a fork instead of a
new interpreter only saves the imports).
"""
from __future__ import annotations

from collections import Counter
import json
import os
from pathlib import Path
import traceback

import h5py
import numpy as np
import pytest

from lic.engines import RunInterrupted
from lic.experiment import resume_run, run_scenario
from lic.results import ResultsWriter
from lic.scenario import default_scenario
from lic_controller.memory import KILL_AT, KILL_TRACE, SIGNAL_AT, read_profile_file

SCENARIO = {"trial": {"samples": 120, "trials": 3}, "noise": {"force_std": 0.1}}
KILLED = 137


def _forked(work) -> int:
    """Run ``work()`` in a forked child; its exit status (``KILLED`` at a kill point)."""
    pid = os.fork()
    if pid == 0:   # the child: never returns into pytest
        code = 0
        try:
            ResultsWriter.summary_interval_s = 0.0    # the summary after every trial: same points
            work()
        except RunInterrupted as exc:
            code = exc.exit_status
        except BaseException:       # noqa: BLE001 - reported through the exit status
            traceback.print_exc()
            code = 99
        os._exit(code)
    _, status = os.waitpid(pid, 0)
    return os.waitstatus_to_exitcode(status)


def _run(out: Path, engine: str, build_dir, env: dict | None = None) -> int:
    def work():
        os.environ.update(env or {})
        run_scenario(default_scenario().with_overrides(SCENARIO), engine=engine, out_dir=out,
                     memory_file=str(out / "memory.json"), build_dir=build_dir, plots=False,
                     overwrite=False)
    return _forked(work)


def _resume(out: Path, build_dir) -> int:
    return _forked(lambda: resume_run(out, build_dir=build_dir, plots=False))


def _h5(path: Path) -> dict:
    """Every dataset (and group attribute) of an HDF5 file, by path."""
    out = {}
    with h5py.File(path, "r") as h5:
        def visit(name, obj):
            if isinstance(obj, h5py.Dataset):
                out[name] = obj[()]
            else:
                out[name + "@"] = dict(obj.attrs)
        h5.visititems(visit)
        out["@"] = {k: v for k, v in h5.attrs.items()}
    return out


def _state(out: Path) -> dict:
    """What an uninterrupted run leaves (wall times aside)."""
    memory = read_profile_file(str(out / "memory.json"))
    lines = [json.loads(line) for line in (out / "trials.jsonl").read_text().splitlines()]
    for line in lines:
        line.pop("wall_time_s")
    summary = json.loads((out / "summary.json").read_text())
    return {"memory": (memory.trials, memory.updates, memory.feedforward),
            "lines": lines, "h5": _h5(out / "trials.h5"), "status": summary["status"],
            "lost": summary.get("lost_trials", []),
            "names": sorted(p.name for p in out.iterdir() if not p.name.startswith("memory.json.bak"))}


def _same(state: dict, ref: dict, where: str) -> None:
    assert state["status"] == "complete" and state["lost"] == [], where
    assert state["names"] == ref["names"], where       # nothing left over, nothing missing
    assert state["memory"][:2] == ref["memory"][:2], where
    np.testing.assert_array_equal(state["memory"][2], ref["memory"][2], err_msg=where)
    assert state["lines"] == ref["lines"], where
    assert sorted(state["h5"]) == sorted(ref["h5"]), where
    for name, value in ref["h5"].items():
        if isinstance(value, dict):
            assert state["h5"][name].keys() == value.keys(), (where, name)
            for key in value:
                assert np.array_equal(state["h5"][name][key], value[key]), (where, name, key)
        else:
            np.testing.assert_array_equal(state["h5"][name], value, err_msg=f"{where}: {name}")


def _cases(tmp_path, engine, build):
    """The uninterrupted run's state and its kill points as ``NAME@n``."""
    trace = tmp_path / "points.txt"
    assert _run(tmp_path / "ref", engine, build, {KILL_TRACE: str(trace)}) == 0
    counts = Counter()
    cases = []
    for name in trace.read_text().split():
        counts[name] += 1
        cases.append(f"{name}@{counts[name]}")
    return _state(tmp_path / "ref"), cases


@pytest.mark.parametrize("engine", ["in-process", "fmu"])
def test_a_kill_at_any_point_then_resume_gives_the_uninterrupted_run(fmus, tmp_path, engine):
    build = fmus["controller"].parent
    ref, cases = _cases(tmp_path, engine, build)
    # every kind of step is there: the memory commit, a trial's files, the end
    kinds = {c.split("@")[0] for c in cases}
    assert {"memory.written", "memory.backup", "memory.replaced", "series.renamed",
            "index.renamed", "metrics.appended", "summary.renamed", "consolidated.renamed",
            "finish.removed"} <= kinds, kinds
    assert len(cases) >= 30
    for i, case in enumerate(cases):
        out = tmp_path / f"kill-{i}"
        assert _run(out, engine, build, {KILL_AT: case}) == KILLED, case
        if (out / "summary.json").exists():
            assert _resume(out, build) == 0, case
        else:            # killed before the folder was a run: nothing ran; run it again
            assert _run(out, engine, build) == 0, case
        _same(_state(out), ref, case)


@pytest.mark.parametrize("engine", ["in-process", "fmu"])
def test_a_signal_at_any_point_stops_the_run_with_memory_and_records_agreeing(fmus, tmp_path,
                                                                             engine):
    build = fmus["controller"].parent
    ref, cases = _cases(tmp_path, engine, build)
    stopped = 0
    for i, case in enumerate(cases):
        out = tmp_path / f"signal-{i}"
        signame = "SIGTERM" if i % 2 else "SIGINT"
        code = _run(out, engine, build, {SIGNAL_AT: f"{case}:{signame}"})
        leftovers = [p.name for p in out.iterdir() if p.name.endswith(".lock")]
        assert leftovers == [], (case, leftovers)       # a clean exit removes its locks
        if code == 0:          # the signal came while the run was ending: it completed
            assert case.split(".")[0] in ("consolidated", "finish", "summary"), case
            _same(_state(out), ref, case)
            continue
        stopped += 1
        assert code == (130 if signame == "SIGINT" else 143), case
        summary = json.loads((out / "summary.json").read_text())
        assert summary["status"] == "interrupted", case
        assert summary["interrupted"]["signal"] == signame, case
        records = (out / "trials.jsonl").read_text().count("\n") \
            if (out / "trials.jsonl").exists() else 0
        memory = read_profile_file(str(out / "memory.json")).trials \
            if (out / "memory.json").exists() else 0
        assert memory == records == summary["interrupted"]["trial"], case   # nothing lost
        assert _resume(out, build) == 0, case
        _same(_state(out), ref, case)
    assert stopped >= 20
