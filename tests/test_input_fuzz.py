"""Property-based tests (hypothesis) of ``lic run``'s inputs: whatever a scenario file holds
(arbitrary bytes, or TOML of arbitrary structure over the scenario's sections) and whatever
a results folder's ``summary.json`` holds (arbitrary JSON, or a real summary with any field
replaced), ``lic run`` / ``lic run --resume`` ends with exit status 0 or 2 and never a
traceback (issue 11).

The CLI runs in this process (``lic.cli.main`` with stderr captured: an exception that
escapes it is the traceback a user would see); some cases also through a real subprocess.
Valid scenarios run one short trial in-process, without plots.
"""
from __future__ import annotations

import contextlib
import datetime
import io
import json
import math
from pathlib import Path
import shutil
import subprocess
import sys
import tempfile

from hypothesis import HealthCheck, given, settings, strategies as st
import pytest

from lic.cli import main
from lic.scenario import DEFAULT_SCENARIO

FAST = ["--engine", "in-process", "--no-progress", "--no-plots"]
SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                      HealthCheck.too_slow])


def lic(*args) -> tuple[int, str]:
    """``lic ARGS`` in this process: ``(exit status, stderr)``; any exception but the
    ``SystemExit`` of argparse escapes (the test fails with its traceback)."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = main([str(a) for a in args])
        except SystemExit as exc:
            code = exc.code
    return code, err.getvalue()


def assert_clean(code, err):
    """Exit 0 (ran), 2 (refused, saying why), or 1 only where a valid scenario's trial was
    stopped by the run itself (a divergence bound or a plant fault: the documented exit of a
    failed trial, its one line naming the trial); never a traceback."""
    stopped = code == 1 and err.startswith("lic run: trial ") and " was stopped (" in err
    assert code in (0, 2) or stopped, (code, err)
    assert "Traceback" not in err, err
    if code == 2:
        assert err.strip(), "a refusal says why"


# -- values --------------------------------------------------------------------------------
scalars = st.one_of(
    st.none(), st.booleans(), st.integers(), st.integers(min_value=-10**500, max_value=10**500),
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8),
    st.sampled_from(["", "\x00", "a/b", "..", "gauss-seidel", "jacobi", "\udcff"]))
json_values = st.recursive(scalars, lambda inner: st.lists(inner, max_size=4)
                           | st.dictionaries(st.text(max_size=6), inner, max_size=4),
                           max_leaves=12)


def toml_value(value) -> str:
    """A TOML literal of a Python value (inline tables and arrays)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf") \
            if math.isinf(value) else repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, (datetime.date, datetime.time)):
        return value.isoformat()
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {toml_value(v)}" for k, v in value.items()) + "}"
    raise TypeError(value)


toml_scalars = st.one_of(
    st.booleans(), st.integers(min_value=-3, max_value=3), st.integers(),
    st.integers(min_value=-10**30, max_value=10**30),
    st.floats(allow_nan=True, allow_infinity=True), st.floats(min_value=-2.0, max_value=2.0),
    st.text(max_size=6), st.dates(), st.times(), st.sampled_from(["jacobi", "gauss-seidel"]))
toml_values = st.recursive(toml_scalars, lambda inner: st.lists(inner, max_size=4)
                           | st.dictionaries(st.text(min_size=1, max_size=5), inner, max_size=3),
                           max_leaves=8)


@st.composite
def scenario_tables(draw):
    """TOML over the scenario's own sections and keys (and some others), with values of any
    type; the trial stays short (``samples`` is never a large valid count)."""
    data = {}
    for section in draw(st.lists(st.sampled_from(sorted(DEFAULT_SCENARIO) + ["bogus"]),
                                 max_size=4, unique=True)):
        default = DEFAULT_SCENARIO.get(section)
        if isinstance(default, dict):
            keys = draw(st.lists(st.sampled_from(sorted(default) + ["nope"]), max_size=4,
                                 unique=True))
            table = {}
            for key in keys:
                if (section, key) in (("trial", "samples"), ("robot", "substeps")):
                    table[key] = draw(st.one_of(st.integers(min_value=-5, max_value=40),
                                                toml_scalars.filter(lambda v: not isinstance(v, int))))
                elif (section, key) == ("trial", "step_size"):
                    table[key] = draw(st.one_of(toml_scalars, st.floats(1e-3, 0.05)))
                else:
                    sample = default.get(key, 0.0)
                    like = st.just(sample)
                    if isinstance(sample, list):
                        # lists like the default's: numbers near it, or the kind of its items
                        # (controller.units defaults to [] and holds strings)
                        first = sample[0] if sample else ""
                        item = (st.sampled_from(["m", "rad", "deg", ""]) if isinstance(first, str)
                                else st.booleans() if isinstance(first, bool)
                                else st.floats(-5 * abs(first) - 1, 5 * abs(first) + 1))
                        like = st.lists(item, min_size=0 if isinstance(first, str) else 3,
                                        max_size=max(len(sample), 3))
                    table[key] = draw(st.one_of(toml_values, like))
            data[section] = table
        else:
            data[section] = draw(toml_values)
    data.setdefault("trial", {}).setdefault("samples", draw(st.integers(2, 40)))
    return "\n".join(f"{json.dumps(k)} = {toml_value(v)}" for k, v in data.items()) + "\n"


# -- scenario files --------------------------------------------------------------------------
@settings(max_examples=150, **SETTINGS)
@given(content=st.binary(max_size=200) | st.text(max_size=120).map(str.encode))
def test_any_bytes_as_a_scenario_file_exit_0_or_2(content):
    with tempfile.TemporaryDirectory() as tmp:
        cfg = Path(tmp) / "s.toml"
        cfg.write_bytes(content)
        assert_clean(*lic("run", "--config", cfg, "--out", Path(tmp) / "o", "--trials", "1", *FAST))


@settings(max_examples=120, **SETTINGS)
@given(text=scenario_tables())
def test_any_scenario_structure_exit_0_or_2(text):
    with tempfile.TemporaryDirectory() as tmp:
        cfg = Path(tmp) / "s.toml"
        cfg.write_text(text, encoding="utf-8", errors="surrogatepass")
        code, err = lic("run", "--config", cfg, "--out", Path(tmp) / "o", "--trials", "1", *FAST)
        assert_clean(code, err)


# -- summary.json ----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def template(tmp_path_factory):
    """A real run's folder, stopped after 1 of 2 trials (so that --resume has work)."""
    out = tmp_path_factory.mktemp("template") / "run"
    cfg = out.parent / "s.toml"
    cfg.write_text("[trial]\ntrials = 2\nsamples = 20\n")
    assert lic("run", "--config", cfg, "--out", out, *FAST)[0] == 0
    summary = json.loads((out / "summary.json").read_text())
    summary["status"] = "interrupted"
    (out / "summary.json").write_text(json.dumps(summary))
    return out


def _resume_with(template, document: str):
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        shutil.copytree(template, out)
        (out / "summary.json").write_text(document, encoding="utf-8", errors="surrogatepass")
        assert_clean(*lic("run", "--resume", out, "--no-progress", "--no-plots"))


@settings(max_examples=100, **SETTINGS)
@given(document=json_values)
def test_any_json_as_summary_exit_0_or_2(template, document):
    _resume_with(template, json.dumps(document))


@settings(max_examples=150, **SETTINGS)
@given(data=st.data())
def test_a_summary_with_any_field_replaced_exit_0_or_2(template, data):
    summary = json.loads((template / "summary.json").read_text())
    key = data.draw(st.sampled_from(sorted(summary) + ["extra"]))
    where = data.draw(st.sampled_from(["value", "inside"]))
    value = data.draw(json_values)
    if where == "inside" and isinstance(summary.get(key), dict) and summary[key]:
        inner = data.draw(st.sampled_from(sorted(summary[key])))
        summary[key][inner] = value
    elif where == "inside" and isinstance(summary.get(key), list) and summary[key]:
        entry = summary[key][0]
        if isinstance(entry, dict):
            entry[data.draw(st.sampled_from(sorted(entry)))] = value
        else:
            summary[key][0] = value
    elif data.draw(st.booleans()):
        summary[key] = value
    else:
        summary.pop(key, None)
    _resume_with(template, json.dumps(summary))


@pytest.mark.parametrize("key, value", [("series_every", 2**64), ("planned_trials", 2**64),
                                        ("memory_trials_at_start", -1)])
def test_a_summary_count_out_of_64_bits_is_refused_by_name(template, key, value):
    """Found by the fuzz test above: a count past 64 bits reached the HDF5 writer
    (TypeError: object dtype) instead of being refused with the summary's key."""
    summary = json.loads((template / "summary.json").read_text())
    summary[key] = value
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        shutil.copytree(template, out)
        (out / "summary.json").write_text(json.dumps(summary))
        code, err = lic("run", "--resume", out, "--no-progress", "--no-plots")[:2]
    assert code == 2 and key in err and "2**63" in err, err


@pytest.mark.parametrize("content", [
    b"\xff\xfe\x00garbage", b"[trial]\nsamples = " + b"9" * 400 + b"\n", b'name = "a\\u0000b"\n',
    b"[controller]\nbeta = 1979-05-27\n", b"[trajectory]\nz_up_time = {a = 1}\n"])
def test_bad_scenario_files_through_a_real_subprocess(tmp_path, content):
    cfg = tmp_path / "s.toml"
    cfg.write_bytes(content)
    proc = subprocess.run([sys.executable, "-m", "lic.cli", "run", "--config", str(cfg), "--out",
                           str(tmp_path / "o"), *FAST], capture_output=True, text=True, timeout=300)
    assert_clean(proc.returncode, proc.stderr)
    assert proc.returncode == 2


@pytest.mark.parametrize("document", ["[]", "{}", '{"scenario": 3}', '{"scenario": {}, "trials": [{}]}',
                                      '{"scenario": {}, "trials": [{"trial": -1}]}', "nul\x00l"])
def test_bad_summaries_through_a_real_subprocess(template, tmp_path, document):
    out = tmp_path / "run"
    shutil.copytree(template, out)
    (out / "summary.json").write_text(document)
    proc = subprocess.run([sys.executable, "-m", "lic.cli", "run", "--resume", str(out),
                           "--no-progress", "--no-plots"], capture_output=True, text=True,
                          timeout=300)
    assert_clean(proc.returncode, proc.stderr)
    assert proc.returncode == 2


@pytest.mark.parametrize("field, value", [("memory_file", "a\x00b"), ("memory_file", "/"),
                                          ("memory_file", 7), ("engine", "warp"),
                                          ("planned_trials", -1), ("series_every", 0),
                                          ("memory_trials_at_start", 10**30)])
def test_bad_summary_fields_are_refused(template, field, value):
    summary = json.loads((template / "summary.json").read_text())
    summary[field] = value
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        shutil.copytree(template, out)
        (out / "summary.json").write_text(json.dumps(summary))
        code, err = lic("run", "--resume", out, "--no-progress", "--no-plots")
        assert_clean(code, err)
        assert code == 2, err
