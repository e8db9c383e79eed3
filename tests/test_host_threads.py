"""A C host that instantiates the FMUs on several threads at once does not crash.

Each FMU's binary is its own copy of the native layer, with its own statics; the first
``fmi2Instantiate`` of each finds or starts Python. A parallel master (libcosim starts and
steps its slaves on worker threads) instantiated the controller and the plant at the same
moment, and both libraries started Python: ``Py_InitializeEx`` twice at once ("Fatal Python
error: error reading frozen getpath.py", or SIGSEGV) in most runs. The layer now takes a
lock of the process (flock on ``/proc/self``) while it finds or starts Python.

``tests/c_host/fmi2_parallel_host.c`` runs rounds in which one new thread per FMU, released
together by a barrier, loads its FMU's library, instantiates, steps, frees and unloads it;
the first round starts Python from both libraries at once. Several fresh processes, since
the race is in the first round of each: without the lock 8 of 8 processes died here.
"""
from __future__ import annotations

from pathlib import Path
import subprocess
import zipfile

import pytest

import fmu_loader
from test_loader import _clean_env

ROOT = Path(__file__).resolve().parents[1]
SOURCE = ROOT / "tests" / "c_host" / "fmi2_parallel_host.c"
PROCESSES = 8


@pytest.fixture(scope="module")
def parallel_host(tmp_path_factory):
    import fmpy
    compiler = fmu_loader.find_compiler()
    assert compiler, "the host tests need a C compiler"
    out = tmp_path_factory.mktemp("parallel-host") / "fmi2_parallel_host"
    subprocess.run([compiler, "-O1", "-Wall", "-I", str(Path(fmpy.__file__).parent / "c-code"), "-o",
                    str(out), str(SOURCE), "-ldl", "-lpthread"], check=True)
    return out


def fmu_arguments(fmu, dest):
    """``FMU_DIR MODEL_ID GUID`` of ``fmu`` unpacked into ``dest``."""
    from fmpy import read_model_description
    with zipfile.ZipFile(fmu) as z:
        z.extractall(dest)
    md = read_model_description(str(fmu))
    return [str(dest), md.coSimulation.modelIdentifier, md.guid]


def test_both_fmus_instantiated_on_two_threads_at_once(parallel_host, fmus, tmp_path):
    args = [*fmu_arguments(fmus["controller"], tmp_path / "controller"),
            *fmu_arguments(fmus["plant"], tmp_path / "plant")]
    for k in range(PROCESSES):
        proc = subprocess.run([str(parallel_host), "3", "50", repr(1 / 244), *args], env=_clean_env(),
                              capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, (k, proc.returncode, proc.stdout[-1500:], proc.stderr[-1500:])
        assert proc.stdout.splitlines()[-3:] == ["round 0 ok", "round 1 ok", "round 2 ok"]


def test_four_instances_of_two_fmus_unpacked_three_times_on_four_threads(parallel_host, fmus, tmp_path):
    """Two controllers of one library (named apart), and two plants of two unpacked copies
    of the same FMU (two libraries with the same file name)."""
    controller = fmu_arguments(fmus["controller"], tmp_path / "controller")
    args = [*controller, *controller, *fmu_arguments(fmus["plant"], tmp_path / "plant-a"),
            *fmu_arguments(fmus["plant"], tmp_path / "plant-b")]
    for k in range(PROCESSES // 2):
        proc = subprocess.run([str(parallel_host), "2", "50", repr(1 / 244), *args], env=_clean_env(),
                              capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, (k, proc.returncode, proc.stdout[-1500:], proc.stderr[-1500:])
        assert proc.stdout.splitlines()[-2:] == ["round 0 ok", "round 1 ok"]
