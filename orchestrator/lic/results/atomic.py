"""Files that appear whole or not at all: write a temporary name beside, fsync, rename.

A reader (or a crash) sees the old file or the new one, whole; the folder is fsynced after
the rename so that the new name survives a power loss.
"""
from __future__ import annotations

import json
import os
from pathlib import Path
import tempfile

import h5py


def _fsync_dir(directory: Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
    except OSError:
        pass


def write_atomic(path, write, suffix: str = ".tmp") -> None:
    """Create ``path`` by ``write(tmp)`` on a temporary name beside it, then fsync, rename
    and fsync the folder: a reader (or a crash) sees the old file or the new one, whole.

    Parameters
    ----------
    path : path
        The file to create or replace.
    write : callable
        ``write(tmp)`` writes the whole new content to the path ``tmp`` (a str).
    suffix : str
        Suffix of the temporary name (some writers choose the format by it).
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=suffix, dir=path.parent)
    umask = os.umask(0)
    os.umask(umask)
    os.fchmod(fd, 0o666 & ~umask)  # as a plain open() would create it, not mkstemp's 0600
    os.close(fd)
    try:
        write(tmp)
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    _fsync_dir(path.parent)


def write_json_atomic(path: Path, document) -> None:
    """Write JSON to ``path`` atomically (:func:`write_atomic`)."""
    text = json.dumps(document, indent=2)
    write_atomic(path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"), ".json")


def write_h5_atomic(path: Path, fill) -> None:
    """Create the HDF5 file ``path`` by ``fill(h5)`` atomically (:func:`write_atomic`)."""
    def write(tmp):
        with h5py.File(tmp, "w") as h5:
            fill(h5)
    write_atomic(path, write, ".h5")
