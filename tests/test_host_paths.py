"""Any unpack path works: ``%``, non-ASCII, spaces, ``#`` (fmpy, the fmpy CLI, the C host).

Hosts pass the resources folder as a percent-encoded ``file:`` URI (fmpy: ``%25`` for
``%``, ``%C3%BC`` for ``ü``); pythonfmu used it undecoded and crashed the host (SIGSEGV)
for ``%`` and non-ASCII names. Each case runs in a subprocess, so a crash is a failure,
not the end of the test session.
"""
from __future__ import annotations

from pathlib import Path
import subprocess
import sys
import zipfile

import pytest

from test_loader import _clean_env, c_host, controller_md, host_trials, run_host  # noqa: F401

BIN = Path(sys.executable).parent
NAMES = ["dir_pct%41", "tmp_\u00fc", "with space", "hash#x", "a%25b \u00fc#%"]
STEPS = """
import sys
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave
fmu, folder, name = sys.argv[1:]
md = read_model_description(fmu)
s = FMU2Slave(guid=md.guid, unzipDirectory=folder, instanceName=name,
              modelIdentifier=md.coSimulation.modelIdentifier)
s.instantiate()
s.setupExperiment(startTime=0.0)
s.enterInitializationMode()
s.exitInitializationMode()
for j in range(10):
    s.doStep(j / 244, 1 / 244)
s.terminate()
s.freeInstance()
print("ok")
"""


@pytest.mark.parametrize("role", ["controller", "plant"])
@pytest.mark.parametrize("name", NAMES)
def test_fmpy_runs_the_fmu_unpacked_anywhere(fmus, role, name, tmp_path):
    folder = tmp_path / name / "fmu"
    with zipfile.ZipFile(fmus[role]) as z:
        z.extractall(folder)
    proc = subprocess.run([sys.executable, "-c", STEPS, str(fmus[role]), str(folder), f"paths-{role}"],
                          env=_clean_env(), capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and proc.stdout.endswith("ok\n"), \
        f"exit {proc.returncode}\n{proc.stdout[-2000:]}{proc.stderr[-2000:]}"


@pytest.mark.parametrize("name", ["tmp_\u00fc", "pct%41 #"])
def test_fmpy_simulate_with_a_temporary_folder_of_any_name(fmus, name, tmp_path):
    """``fmpy simulate`` unpacks into ``$TMPDIR`` (the issue's ``TMPDIR=/tmp/tmp_ü``)."""
    tmp = tmp_path / name
    tmp.mkdir()
    proc = subprocess.run([str(BIN / "fmpy"), "simulate", str(fmus["controller"]), "--stop-time", "0.1",
                           "--output-file", str(tmp_path / "out.csv")], cwd=tmp_path,
                          env=_clean_env(TMPDIR=str(tmp)), capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, f"exit {proc.returncode}\n{proc.stdout[-2000:]}{proc.stderr[-2000:]}"
    assert len((tmp_path / "out.csv").read_text().splitlines()) > 5


@pytest.mark.parametrize("name", NAMES)
def test_the_c_host_runs_the_fmu_unpacked_anywhere(fmus, c_host, controller_md, name, tmp_path):
    folder = tmp_path / name
    with zipfile.ZipFile(fmus["controller"]) as z:
        z.extractall(folder)
    proc = run_host(c_host, folder, controller_md, trials=2, steps=20)
    assert proc.returncode == 0, f"exit {proc.returncode}\n{proc.stdout[-2000:]}{proc.stderr[-2000:]}"
    assert [i for i, _ in host_trials(proc.stdout)] == [0, 1]
