"""Shared fixtures (the FMUs built once per test session), and the TBB library that ecospy needs.

ecospy's engine (``libecosc.so`` and the ``ecos`` executable) links against
``libtbb.so.12``. Debian ships it as ``libtbb12``; the test extra installs it from PyPI
instead (the ``tbb`` wheel, which puts it in ``<prefix>/lib``), so that the tests need no
system package. The dynamic loader does not look there by itself, so before any test module
imports ecospy this file

* loads the wheel's ``libtbb.so.12`` into the test process with global symbols (ecospy's
  library then finds it already loaded), and
* prepends its folder to ``LD_LIBRARY_PATH``, which every subprocess inherits (the ``ecos``
  command-line engine the loader tests start).
"""
from __future__ import annotations

import ctypes
import importlib.metadata
import os
from pathlib import Path

import pytest

from lic.build import build_fmus

TBB_SONAME = "libtbb.so.12"


def tbb_library() -> Path | None:
    """Path of ``libtbb.so.12`` installed by the PyPI ``tbb`` wheel, or None without it."""
    try:
        dist = importlib.metadata.distribution("tbb")
    except importlib.metadata.PackageNotFoundError:
        return None
    for file in dist.files or ():
        if file.name == TBB_SONAME:
            path = Path(dist.locate_file(file)).resolve()
            if path.exists():
                return path
    return None


def use_wheel_tbb() -> Path | None:
    """Make the ``tbb`` wheel's library the one ecospy and its subprocesses load.

    Returns
    -------
    Path or None
        The library loaded, or None when the wheel is not installed (then ecospy needs a
        system ``libtbb.so.12``).
    """
    path = tbb_library()
    if path is None:
        return None
    ctypes.CDLL(str(path), mode=os.RTLD_GLOBAL)
    folder = str(path.parent)
    paths = [p for p in os.environ.get("LD_LIBRARY_PATH", "").split(os.pathsep) if p]
    if folder not in paths:
        os.environ["LD_LIBRARY_PATH"] = os.pathsep.join([folder, *paths])
    return path


TBB = use_wheel_tbb()


@pytest.fixture(scope="session")
def fmus(tmp_path_factory):
    """``{"controller": Path, "plant": Path}`` of freshly built FMUs."""
    return build_fmus(tmp_path_factory.mktemp("fmus"))


@pytest.fixture(scope="session")
def fmus3(tmp_path_factory):
    """``{"controller": Path, "plant": Path}`` of freshly built FMI 3.0 FMUs."""
    return build_fmus(tmp_path_factory.mktemp("fmus3"), fmi_version=3)
