"""The lock of a results folder: one writer at a time, taken before anything is read there.

``lic run``, ``lic run --resume`` and ``lic sweep`` take it on their folder before they read
or write anything in it, and hold it until they end: a second process on the same folder
is refused with :class:`~lic.results.layout.ResultsError` (exit status 2) before it touches
the folder. It is an ``fcntl.flock`` on ``DIR/.lock`` (the primitive of the memory file's
lock, :func:`lic_controller.memory.acquire_lock_file`): the kernel drops it when the process
dies, and a clean release removes the file. Within one process the lock is re-entrant
(``resume_run`` holds it and the run it starts takes it again).
"""
from __future__ import annotations

from dataclasses import dataclass
import os
from pathlib import Path

from lic_controller.memory import acquire_lock_file, release_lock_file

from .layout import LOCK, ResultsError


@dataclass
class _Held:
    fd: int
    path: str
    what: str
    count: int = 1


_HELD: dict[str, _Held] = {}
"""Results folders this process holds, by real path."""


class ResultsLock:
    """A held lock of a results folder; :meth:`release` (or the end of a ``with``) lets go.

    Parameters
    ----------
    out_dir : path
        The folder (created if missing; a path that exists and is not a folder is refused).
    what : str
        Who holds it (``"lic run"``, ``"lic sweep"``), for the refusal of another process.
    """

    def __init__(self, out_dir, what: str = "lic run"):
        self.released = True                     # until it is held
        out = Path(out_dir)
        if out.exists() and not out.is_dir():
            raise ResultsError(f"{str(out)!r} exists and is not a folder; give a folder "
                               f"(new or a results folder) as the results folder")
        try:
            out.mkdir(parents=True, exist_ok=True)
        except (FileExistsError, NotADirectoryError):
            raise ResultsError(f"{str(out)!r} cannot be made a folder (a file is in its "
                               f"path)") from None
        self.real = os.path.realpath(out)
        held = _HELD.get(self.real)
        if held is not None:
            held.count += 1
            self.released = False
            return
        lock = os.path.join(self.real, LOCK)
        try:
            fd = acquire_lock_file(lock)
        except BlockingIOError as exc:
            raise ResultsError(f"the results folder {str(out)!r} is in use by another process "
                               f"(pid {exc.filename2}); wait until it ends, or choose another "
                               f"folder") from None
        except OSError as exc:
            if exc.filename is None:
                raise OSError(exc.errno, exc.strerror, lock) from None
            raise
        _HELD[self.real] = _Held(fd, lock, what)
        self.released = False

    def release(self) -> None:
        """Let go (once); the last holder in this process removes the lock file."""
        if self.released:
            return
        self.released = True
        held = _HELD.get(self.real)
        if held is None:
            return
        held.count -= 1
        if held.count == 0:
            del _HELD[self.real]
            release_lock_file(held.fd, held.path)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()

    def __del__(self):
        self.release()


def lock_results(out_dir, what: str = "lic run") -> ResultsLock:
    """Take the lock of the results folder ``out_dir`` (:class:`ResultsLock`).

    Held until :meth:`ResultsLock.release` or until the returned object is dropped, so
    ``lock = lock_results(out)`` at the top of a function holds it while the function runs.
    """
    return ResultsLock(out_dir, what)
