"""No abort, no segfault, no invalid memory access when a host that used the FMUs exits.

pythonfmu's C++ library finalized Python from a static destructor at process exit
(``finalizePythonInterpreter``: reads of freed memory, ``corrupted double-linked list``
aborts of Python hosts) and could never be unloaded (``STB_GNU_UNIQUE`` symbols). The
native layer is plain C: it holds nothing that runs at exit, Python is never finalized
by it, and the library is unloaded with the FMU. Here (few runs; the counts of 20 and
more are in docs/hosts.md):

- ``fmpy simulate`` with the venv's ``bin`` first on ``PATH``, three times: exit 0;
- an fmpy script (``tests/c_host/load_and_free.py``) that loads and frees both FMUs three
  times: exit 0, and after every ``freeInstance`` neither the FMU's binary nor any
  pythonfmu library is mapped (``/proc/self/maps``);
- the C host, three times: exit 0;
- ``lic sweep --analyze`` on two Dask workers: exit 0, no allocator message;
- valgrind (when installed): the C host and the fmpy script show no invalid read, write or
  free (``tests/c_host/valgrind.supp`` suppresses one glibc dynamic-loader report, see there).
"""
from __future__ import annotations

import os
from pathlib import Path
import re
import shutil
import subprocess
import sys

import pytest

from test_loader import _clean_env, c_host, controller_dir, controller_md, host_trials, run_host  # noqa: F401

HERE = Path(__file__).resolve()
BIN = Path(sys.executable).parent
SUPPRESSIONS = HERE.parent / "c_host" / "valgrind.supp"
LOAD_AND_FREE = HERE.parent / "c_host" / "load_and_free.py"   # an fmpy host script
ALLOCATOR = re.compile(r"corrupted|double free|free\(\): |malloc\(\)|Segmentation|Aborted|core dumped")


def run(cmd, env=None, cwd=None, timeout=600):
    return subprocess.run([str(c) for c in cmd], env=env or _clean_env(), cwd=cwd, capture_output=True,
                          text=True, timeout=timeout)


def test_fmpy_simulate_exits_cleanly(fmus, tmp_path):
    env = _clean_env(PATH=f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}")
    for k in range(3):
        proc = run(["fmpy", "simulate", fmus["controller"], "--output-interval", repr(1 / 244),
                    "--output-file", tmp_path / f"{k}.csv"], env=env, cwd=tmp_path)
        assert proc.returncode == 0 and not ALLOCATOR.search(proc.stderr), (proc.returncode, proc.stderr[-2000:])


def test_loading_and_freeing_both_fmus_three_times_unloads_them(fmus, tmp_path):
    proc = run([sys.executable, LOAD_AND_FREE, fmus["controller"], fmus["plant"]], cwd=tmp_path)
    assert proc.returncode == 0, (proc.returncode, proc.stdout[-2000:], proc.stderr[-3000:])
    assert "freed all" in proc.stdout and not ALLOCATOR.search(proc.stderr)


def test_the_c_host_exits_cleanly(c_host, controller_dir, controller_md):
    for _ in range(3):
        proc = run_host(c_host, controller_dir, controller_md, trials=2, steps=50)
        assert proc.returncode == 0 and not ALLOCATOR.search(proc.stderr), proc.stdout + proc.stderr


def test_a_sweep_with_analysis_on_two_workers_exits_cleanly(fmus, tmp_path):
    spec = tmp_path / "sweep.toml"
    spec.write_text('name = "exit-check"\n[scenario]\ntrial = { trials = 2, samples = 300 }\n'
                    '[grid]\n"controller.beta[1]" = [0.5, 1.0]\n')
    proc = run([sys.executable, "-m", "lic.cli", "sweep", spec, "--workers", "2", "--keep-runs", "--analyze",
                "--out", tmp_path / "out", "--build-dir", Path(fmus["plant"]).parent], cwd=tmp_path, timeout=900)
    assert proc.returncode == 0 and not ALLOCATOR.search(proc.stdout + proc.stderr), \
        (proc.returncode, proc.stdout[-2000:], proc.stderr[-3000:])


def valgrind(cmd, log, cwd):
    if shutil.which("valgrind") is None:
        pytest.skip("valgrind is not installed")
    proc = run(["valgrind", f"--suppressions={SUPPRESSIONS}", f"--log-file={log}", *cmd],
               env=_clean_env(PYTHONMALLOC="malloc"), cwd=cwd, timeout=1200)
    text = Path(log).read_text()
    invalid = re.findall(r"== (Invalid (?:read|write|free)[^\n]*\n(?:==\d+==\s+(?:at|by)[^\n]*\n){1,6})", text)
    return proc, invalid, text


def test_valgrind_finds_no_invalid_access_in_the_c_host(c_host, controller_dir, controller_md, tmp_path):
    md, vr = controller_md
    cmd = [c_host, controller_dir, md.coSimulation.modelIdentifier, md.guid, 2, 20,
           repr(float(md.defaultExperiment.stepSize)), vr["trial"],
           ",".join(str(vr[f"m[{i}]"]) for i in (1, 2, 3)), vr["samples"]]
    proc, invalid, text = valgrind(cmd, tmp_path / "vg.log", tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert [i for i, _ in host_trials(proc.stdout)] == [0, 1]
    assert "ERROR SUMMARY" in text and invalid == [], "\n".join(invalid[:3])


def test_valgrind_finds_no_invalid_access_in_an_fmpy_host(fmus, tmp_path):
    proc, invalid, text = valgrind([sys.executable, LOAD_AND_FREE, fmus["controller"], fmus["plant"], "1", "5"],
                                   tmp_path / "vg.log", tmp_path)
    assert proc.returncode == 0 and "freed all" in proc.stdout, proc.stdout + proc.stderr[-3000:]
    assert "ERROR SUMMARY" in text and invalid == [], "\n".join(invalid[:3])
