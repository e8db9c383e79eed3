"""Files that appear whole or not at all: write a temporary name beside, fsync, rename; and
lines appended whole.

A reader (or a crash) sees the old file or the new one, whole; the folder is fsynced after
the rename so that the new name survives a power loss. A disk or permission error is an
``OSError`` that names the file. Each step is a kill point of the tests
(:func:`lic_controller.memory.kill_point`: ``<point>.written``, ``<point>.renamed``,
``<point>.appended``).
"""
from __future__ import annotations

import errno
import json
import os
from pathlib import Path
import re
import tempfile

import h5py

from lic_controller.memory import kill_point

TEMPORARY_PREFIX = ".tmp-"
"""The name prefix of the temporary files here; a resumed run removes those a kill left."""


def _fsync_dir(directory: Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
    except OSError:
        pass


def _named(exc: OSError, path) -> OSError:
    """``exc`` with ``path`` as its file name if it has none (``[Errno 28] ...: 'path'``)."""
    if exc.filename:
        return exc
    return OSError(exc.errno, exc.strerror, str(path))


def write_atomic(path, write, suffix: str = ".tmp", point: str | None = None) -> None:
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
    point : str, optional
        Name of this step for the kill points of the tests.
    """
    path = Path(path)
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(prefix=TEMPORARY_PREFIX, suffix=suffix, dir=path.parent)
        umask = os.umask(0)
        os.umask(umask)
        os.fchmod(fd, 0o666 & ~umask)  # as a plain open() would create it, not mkstemp's 0600
        os.close(fd)
        write(tmp)
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        if point:
            kill_point(f"{point}.written")
        os.replace(tmp, path)
        tmp = None
        if point:
            kill_point(f"{point}.renamed")
    except OSError as exc:
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)
        raise _named(exc, path) from None
    except BaseException:
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)
        raise
    _fsync_dir(path.parent)


def write_json_atomic(path: Path, document, point: str | None = None) -> None:
    """Write JSON to ``path`` atomically (:func:`write_atomic`)."""
    text = json.dumps(document, indent=2)
    write_atomic(path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"), ".json", point)


def _h5_failure(exc: Exception) -> OSError:
    """An HDF5 library error while writing (h5py raises ``OSError`` or ``RuntimeError``
    with the library's text) as an ``OSError`` with its errno and a one-line reason."""
    text = str(exc)
    found = re.search(r"error message = '([^']*)'", text)
    number = re.search(r"errno = (\d+)", text)
    code = getattr(exc, "errno", None) or (int(number.group(1)) if number else errno.EIO)
    reason = found.group(1) if found else text.splitlines()[0] if text else type(exc).__name__
    return OSError(code, f"{reason} (writing HDF5)")


def write_h5_atomic(path: Path, fill, point: str | None = None) -> None:
    """Create the HDF5 file ``path`` by ``fill(h5)`` atomically (:func:`write_atomic`)."""
    def write(tmp):
        try:
            with h5py.File(tmp, "w") as h5:
                fill(h5)
        except (OSError, RuntimeError) as exc:
            raise _h5_failure(exc) from None
    write_atomic(path, write, ".h5", point)


def append_line(path: Path, text: str, point: str | None = None) -> None:
    """Append the line ``text`` (no newline in it) to ``path`` and fsync: one ``write`` of
    the whole line, so a killed process leaves it whole or not at all (a power loss may
    leave a torn last line, which readers skip)."""
    data = (text + "\n").encode("utf-8")
    try:
        fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_CLOEXEC, 0o666)
        try:
            written = os.write(fd, data)
            while written < len(data):          # a signal may split a large write
                written += os.write(fd, data[written:])
            os.fsync(fd)
        finally:
            os.close(fd)
    except OSError as exc:
        raise _named(exc, path) from None
    if point:
        kill_point(f"{point}.appended")
