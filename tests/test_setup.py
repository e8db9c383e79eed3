"""The test set-up needs no system TBB: ecospy's engine runs on the PyPI ``tbb`` wheel.

``tests/conftest.py`` loads the wheel's ``libtbb.so.12`` before ecospy and puts its folder on
``LD_LIBRARY_PATH`` for subprocesses. These tests check that the library ecospy actually
maps, in the test process and in a fresh subprocess, is the wheel's (the dynamic loader would
otherwise fail, or pick Debian's ``libtbb12`` where it is installed), and that the ``ecos``
executable starts.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

from conftest import TBB, TBB_SONAME

MAPPED_TBB = ("import pathlib, ecospy; ecospy.EcosLib.version(); "
              "print(*sorted({l.split()[-1] for l in pathlib.Path('/proc/self/maps').read_text()"
              ".splitlines() if '" + TBB_SONAME.rsplit('.', 1)[0] + "' in l}), sep='\\n')")


def _mapped_tbb(text: str) -> set[Path]:
    return {Path(line).resolve() for line in text.splitlines() if line.strip()}


def test_the_test_extra_provides_tbb():
    assert TBB is not None, "the PyPI 'tbb' wheel (test extra) is not installed"
    assert TBB.name.startswith(TBB_SONAME)


def test_ecospy_in_the_test_process_uses_the_wheel_tbb():
    import ecospy

    assert str(ecospy.EcosLib.version()).startswith("v")
    maps = Path("/proc/self/maps").read_text().splitlines()
    mapped = {Path(line.split()[-1]).resolve() for line in maps if "libtbb.so" in line}
    assert mapped == {TBB}


def test_a_subprocess_finds_the_wheel_tbb():
    """A subprocess inherits only the environment: LD_LIBRARY_PATH must lead to the wheel."""
    proc = subprocess.run([sys.executable, "-c", MAPPED_TBB], env=dict(os.environ),
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert _mapped_tbb(proc.stdout) == {TBB}


def test_the_ecos_executable_starts(tmp_path):
    import ecospy

    ecos = tmp_path / "ecos"
    shutil.copy(Path(ecospy.__file__).parent / "binaries" / "ecos", ecos)
    ecos.chmod(0o755)
    proc = subprocess.run([str(ecos), "--version"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().startswith("v")
