"""Keeping the Python bundled in pythonfmu FMUs from shadowing the host's packages.

pythonfmu's library puts an FMU's ``resources`` folder *first* on ``sys.path`` when it
instantiates the FMU, whoever the importer is (our master, ecospy, libcosimpy). The folder
holds copies of pythonfmu (without its platform binaries) and of the model's cores, so every
later import in this process -- and in every process spawned from it, which inherits
``sys.path`` (Dask's worker processes) -- would take those copies instead of the installed
packages; building an FMU with the copied pythonfmu then fails.
"""
from __future__ import annotations

from contextlib import contextmanager
import os
import sys


def is_fmu_resources(folder: str) -> bool:
    """Is ``folder`` the ``resources`` folder of an extracted pythonfmu FMU?"""
    return os.path.basename(os.path.normpath(folder)) == "resources" and \
        os.path.isfile(os.path.join(folder, "slavemodule.txt"))


def demote(folder: str) -> None:
    """Move ``folder`` from wherever it is on ``sys.path`` to the end (the FMU's own
    modules stay importable, after the host's)."""
    folder = os.path.normpath(folder)
    kept = [p for p in sys.path if os.path.normpath(p) != folder]
    if len(kept) != len(sys.path):
        sys.path[:] = kept + [folder]


@contextmanager
def without_fmu_resources():
    """``sys.path`` without any FMU's resources folder inside the block (for spawning
    processes that must import the installed packages); restored afterwards."""
    saved = list(sys.path)
    sys.path[:] = [p for p in saved if not is_fmu_resources(p)]
    try:
        yield
    finally:
        sys.path[:] = saved
