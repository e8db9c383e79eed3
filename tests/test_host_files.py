"""Files written for other tools get the user's umask (0644 by default), like any new file.

``lic export-ssp``'s ``.ssp`` and the ``.fmu`` that ``fmu_loader.set_python`` rewrites are
written to a temporary name and renamed; ``mkstemp`` alone creates 0600, which another user
(or a tool running as another user) cannot read.
"""
from __future__ import annotations

import os
from pathlib import Path
import shutil
import stat
import subprocess
import sys

import pytest

SET_PYTHON = "import sys, fmu_loader; fmu_loader.set_python(sys.argv[1], sys.argv[2] or None)"


def umasked(umask, *cmd, cwd=None):
    """``cmd`` in a child process with ``umask``."""
    return subprocess.run(list(cmd), cwd=cwd, capture_output=True, text=True, timeout=300,
                          preexec_fn=lambda: os.umask(umask))


def mode(path):
    return stat.S_IMODE(Path(path).stat().st_mode)


@pytest.mark.parametrize("umask, expected", [(0o022, 0o644), (0o027, 0o640)], ids=["022", "027"])
def test_export_ssp_writes_with_the_umask(fmus, tmp_path, umask, expected):
    out = tmp_path / "system.ssp"
    proc = umasked(umask, sys.executable, "-m", "lic.cli", "export-ssp", "--out", str(out),
                   "--build-dir", str(Path(fmus["plant"]).parent))
    assert proc.returncode == 0, proc.stderr
    assert mode(out) == expected, oct(mode(out))


@pytest.mark.parametrize("umask, expected", [(0o022, 0o644), (0o077, 0o600)], ids=["022", "077"])
def test_set_python_rewrites_the_fmu_with_the_umask(fmus, tmp_path, umask, expected):
    fmu = tmp_path / "controller.fmu"
    shutil.copyfile(fmus["controller"], fmu)
    for python in ("/opt/some-venv", ""):            # written, then removed again
        proc = umasked(umask, sys.executable, "-c", SET_PYTHON, str(fmu), python)
        assert proc.returncode == 0, proc.stderr
        assert mode(fmu) == expected, oct(mode(fmu))
