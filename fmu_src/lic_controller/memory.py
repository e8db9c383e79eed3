"""Where the learned feedforward ``m_k`` lives between trials.

pythonfmu's ``fmi2Reset`` builds a new Python object of the slave class, and an importer may
free an instance and instantiate a new one for every run. The learned profile therefore
lives outside the slave object, in a :class:`MemoryStore` that is a module-level object of
this package (one per process), keyed by the FMU instance name: two instances with
different names never share a profile; an instance re-created under the same name (after
``fmi2Reset`` or ``fmi2FreeInstance`` + ``fmi2Instantiate``) finds its profile again.

With a memory file the profile also survives the process: the file is written atomically
(temporary file, flush, fsync, rename) after every committed trial and records the format
version, the grid, the gains it was learned with and a SHA-256 checksum of its content. It
is JSON (no pickle). Around it:

* ``FILE.bak`` -- the previous version of the file, kept on every commit (a hard link to
  the old content, swapped in atomically, so ``FILE`` itself never goes missing);
* ``FILE.lock`` -- an ``fcntl.flock`` lock held while a controller of this process uses the
  file: a second process (or a second controller key in this process) is refused; it is
  removed when released (a killed process leaves it, harmless: the kernel dropped the lock);
* ``FILE.<date>-<time>.bak`` -- where :meth:`MemoryStore.start_fresh` moves the old file.

``FILE`` may be a symbolic link: the file it points to is read and replaced atomically (the
link stays; ``.bak``, ``.lock`` and the temporary files are beside the target). A dangling
link, a link loop, a directory, a FIFO, a device or a file over :data:`MAX_FILE_BYTES` is
refused with :class:`MemoryFileError` before anything is read.

A truncated, corrupted or mismatched file is refused with :class:`MemoryFileError` and
never overwritten: the user restores the backup or starts fresh explicitly.

**One linear history per file.** Processes may take turns on one file (each holds the lock
only while a controller instance uses it, e.g. libcosim re-instantiating per run). Every
:meth:`MemoryStore.load` therefore compares the file with the version this process last
read or wrote (device, inode, size and modification time: every write is a new inode) and
takes the file's profile when it changed, so a trial always starts from the last commit;
a file that changed without continuing this process's history (fewer trials: a restored
backup, another process's fresh start) is taken too, with a warning
(:meth:`MemoryStore.load_notice`). A commit finds the file as it was loaded, or is refused.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import errno
import fcntl
import json
import math
import os
import shutil
import stat
import tempfile
import time

import numpy as np

from .memory_json import checksum as _checksum, document_text
from .parameters import LearningGains, TrialGrid

FILE_FORMAT = "lic-learned-profile"
FILE_VERSION = 1


class MemoryFileError(RuntimeError):
    """A memory file cannot be used (unreadable, corrupted, learned on another grid, or in use)."""


BACKUP_SUFFIX = ".bak"
LOCK_SUFFIX = ".lock"
MAX_FILE_BYTES = 1 << 30
"""The largest memory file read [bytes] (1 GiB: a profile of 10,000,000 samples x 3 joints
written as JSON is about 0.8 GB); a larger one is refused before it is read."""
MAX_ABS_FEEDFORWARD = 1e12
"""The largest ``|m_k[j]|`` a memory file may hold [N, N m]; beyond it the file is refused
(no robot's feedforward comes near; such values only overflow the plant)."""
KILL_AT = "LIC_TEST_KILL_AT"
"""Environment variable used only by the tests: ``NAME`` or ``NAME@n`` ends the process
(``os._exit``) at the ``n``-th time (default the first) it reaches the kill point ``NAME``."""
SIGNAL_AT = "LIC_TEST_SIGNAL_AT"
"""Environment variable used only by the tests: ``NAME@n`` sends the process SIGINT (or
``NAME@n:SIGTERM``) there instead."""
KILL_TRACE = "LIC_TEST_KILL_TRACE"
"""Environment variable used only by the tests: a file to which every kill point reached
is appended, one name a line."""
_KILL_COUNTS: dict = {}


def kill_point(name: str) -> None:
    """A named step of writing a file, where the tests can end the process (:data:`KILL_AT`)
    or signal it (:data:`SIGNAL_AT`). Nothing happens unless a test variable is set."""
    at, trace, sig = (os.environ.get(KILL_AT), os.environ.get(KILL_TRACE),
                      os.environ.get(SIGNAL_AT))
    if not (at or trace or sig):
        return
    if trace:
        with open(trace, "a", encoding="utf-8") as fh:
            fh.write(name + "\n")
    _KILL_COUNTS[name] = _KILL_COUNTS.get(name, 0) + 1
    for spec, action in ((at, "kill"), (sig, "signal")):
        if not spec:
            continue
        point, _, rest = spec.partition("@")
        count, _, signame = rest.partition(":")
        if point == name and _KILL_COUNTS[name] == (int(count) if count else 1):
            if action == "kill":
                os._exit(137)
            import signal
            os.kill(os.getpid(), getattr(signal, signame or "SIGINT"))


def _target(path: str) -> str:
    """The file ``path`` names: the target of a symbolic link (followed), else ``path``."""
    path = str(path)
    return os.path.realpath(path) if os.path.islink(path) else path


def backup_path(path: str) -> str:
    """``FILE.bak``: the version of ``path`` before its last write (beside a link's target)."""
    return _target(path) + BACKUP_SUFFIX


def check_memory_path(path: str) -> str:
    """The file a memory-file path names, checked before anything reads or writes it.

    A symbolic link is followed; a dangling link, a link loop, and anything but a regular
    file (a directory, a FIFO, a device) or a file over :data:`MAX_FILE_BYTES` raise
    :class:`MemoryFileError`. A missing file is fine (learning starts from ``m_0 = 0``).

    Returns
    -------
    str
        The path of the file itself (the link's target for a link).
    """
    path = str(path)
    if "\x00" in path:
        raise MemoryFileError(f"memory file {path!r}: a path cannot hold a NUL character")
    if os.path.islink(path):
        try:
            real = os.path.realpath(path, strict=True)
        except OSError as exc:
            why = "a link loop" if exc.errno == errno.ELOOP else "its target does not exist"
            raise MemoryFileError(
                f"memory file {path!r} is a symbolic link to {os.readlink(path)!r} that cannot "
                f"be followed ({why}); point it at a memory file or remove it") from None
    else:
        real = path
    try:
        info = os.stat(real)
    except FileNotFoundError:
        return real
    except OSError as exc:
        raise MemoryFileError(f"memory file {path!r}: cannot read ({exc.strerror})") from None
    if not stat.S_ISREG(info.st_mode):
        kind = ("a directory" if stat.S_ISDIR(info.st_mode) else "a FIFO" if stat.S_ISFIFO(info.st_mode)
                else "a device" if stat.S_ISCHR(info.st_mode) or stat.S_ISBLK(info.st_mode)
                else "a socket" if stat.S_ISSOCK(info.st_mode) else "not a regular file")
        raise MemoryFileError(f"memory file {path!r} is {kind}, not a memory file; "
                              f"give a regular file (or a new path) as the memory file")
    if info.st_size > MAX_FILE_BYTES:
        raise MemoryFileError(f"memory file {path!r} has {info.st_size} bytes, more than a memory "
                              f"file may have ({MAX_FILE_BYTES}); it is not a memory file")
    return real


def recovery_hint(path: str) -> str:
    """What the user can do about an unusable memory file (part of every refusal).

    Restoring ``FILE.bak`` is suggested only when that file reads as a valid profile.
    """
    bak = backup_path(path)
    restore = ""
    if os.path.exists(bak):
        try:
            read_profile_file(bak, hint=False)
            restore = f"the previous version is in {bak!r} (restore it: mv {bak!r} {str(path)!r}); or "
        except MemoryFileError:
            pass
    return (f"{restore}start fresh explicitly (lic run --fresh, or the FMU parameter "
            f"fresh_start = true), which moves {str(path)!r} aside; the file is left untouched")


@dataclass
class LearnedProfile:
    """The learned feedforward of one controller and its provenance.

    Attributes
    ----------
    feedforward : ndarray, shape (N, n)
        ``m_k[j]``, the feedforward of the next trial [N or N m].
    step_size : float
        Sample period ``h`` of the grid [s].
    trials : int
        Trials run to their end on this profile (with or without learning).
    updates : int
        Learning updates (14) applied, i.e. ``k`` of ``m_k``.
    gains : dict
        The gains the profile was learned with (``k1, a, alpha, beta, lead``).
    """

    feedforward: np.ndarray
    step_size: float
    trials: int = 0
    updates: int = 0
    gains: dict = field(default_factory=dict)

    @property
    def samples(self) -> int:
        return self.feedforward.shape[0]

    @classmethod
    def zeros(cls, grid: TrialGrid, n: int, gains: LearningGains | None = None) -> "LearnedProfile":
        return cls(np.zeros((grid.samples, n)), grid.step_size, 0, 0,
                   gains_record(gains) if gains is not None else {})

    def copy(self) -> "LearnedProfile":
        return LearnedProfile(self.feedforward.copy(), self.step_size, self.trials, self.updates,
                              dict(self.gains))

    def matches(self, grid: TrialGrid, n: int) -> bool:
        return self.feedforward.shape == (grid.samples, n) and self.step_size == grid.step_size

    # -- file form ------------------------------------------------------------------------
    def to_document(self) -> dict:
        """The memory file's JSON document: the fields, then ``sha256`` (:func:`_checksum`)."""
        body = self._fields()
        body["feedforward"] = self.feedforward.tolist()
        body["sha256"] = _checksum(body)
        return body

    def to_text(self) -> str:
        """The memory file's text: ``json.dumps(self.to_document(), separators=(",", ":"))``,
        character for character, with the feedforward encoded once
        (:func:`~lic_controller.memory_json.document_text`)."""
        return document_text(self._fields(), "feedforward", self.feedforward.tolist())

    def _fields(self) -> dict:
        """The document's fields but the feedforward and the checksum, in the file's order."""
        return {"format": FILE_FORMAT, "version": FILE_VERSION, "step_size": self.step_size,
                "samples": int(self.samples), "joints": int(self.feedforward.shape[1]),
                "trials": int(self.trials), "updates": int(self.updates), "gains": self.gains}

    def gains_differ(self, gains: LearningGains) -> bool:
        """True if the profile records gains other than ``gains`` (it was learned with others)."""
        return bool(self.gains) and self.gains != gains_record(gains)

    def gains_differences(self, gains: LearningGains) -> list[str]:
        """What differs between the law the profile was learned with and ``gains``, one
        sentence per key (``k1``, ``beta``, ``lead``, ``q_cutoff``, ...); empty if nothing does
        or the profile records no gains. See :func:`gains_differences`."""
        return gains_differences(self.gains, gains_record(gains)) if self.gains else []

    @classmethod
    def from_document(cls, doc: dict, source: str = "memory file") -> "LearnedProfile":
        if not isinstance(doc, dict) or doc.get("format") != FILE_FORMAT:
            raise MemoryFileError(f"{source}: not a learned-profile file (format != {FILE_FORMAT!r})")
        if doc.get("version") != FILE_VERSION:
            raise MemoryFileError(f"{source}: unsupported version {doc.get('version')!r} "
                                  f"(this controller reads version {FILE_VERSION})")
        stored = doc.get("sha256")
        body = {k: v for k, v in doc.items() if k != "sha256"}
        if stored != _checksum(body):
            raise MemoryFileError(f"{source}: checksum mismatch (file corrupted or edited)")
        try:
            ff = np.asarray(doc["feedforward"], dtype=float)
            step_size, samples, joints = doc["step_size"], doc["samples"], doc["joints"]
            trials, updates, gains = doc["trials"], doc["updates"], doc["gains"]
        except (KeyError, TypeError, ValueError) as exc:
            raise MemoryFileError(f"{source}: malformed content ({exc!r})") from None
        for name, value in (("samples", samples), ("joints", joints), ("trials", trials),
                            ("updates", updates)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise MemoryFileError(f"{source}: {name} = {value!r} is not a count")
        if isinstance(step_size, bool) or not isinstance(step_size, (int, float)) \
                or not math.isfinite(step_size) or step_size <= 0.0:
            raise MemoryFileError(f"{source}: step_size = {step_size!r} is not a positive number")
        if not isinstance(gains, dict) or updates > trials:
            raise MemoryFileError(f"{source}: malformed gains or counters")
        if ff.ndim != 2 or ff.shape != (samples, joints) or not np.all(np.isfinite(ff)):
            raise MemoryFileError(f"{source}: feedforward has shape {ff.shape} (the file says "
                                  f"({samples}, {joints})) or non-finite values")
        return cls(ff, float(step_size), trials, updates, dict(gains))


def gains_record(gains: LearningGains) -> dict:
    return gains.record()


_NO_Q = "none (no Q-filter)"


def gains_differences(recorded: dict, current: dict, recorded_as: str = "the profile records",
                      current_as: str = "this controller") -> list[str]:
    """``recorded`` (a profile's ``gains``) against ``current`` (:meth:`LearningGains.record`):
    ``"NAME: the profile records VALUE, this controller VALUE"`` for every key that differs
    (the gains first, then the Q-filter's ``q_cutoff``, ``q_order``, which a record has only
    where Q is on: a key only one of them has differs from "none (no Q-filter)").
    ``recorded_as`` and ``current_as`` name the two sides."""
    def show(record, key):
        if key in record:
            return repr(record[key])
        return _NO_Q if key.startswith("q_") else "none"

    out = []
    for key in sorted(set(recorded) | set(current), key=lambda k: (k.startswith("q_"), k)):
        old, new = show(recorded, key), show(current, key)
        if old != new:
            out.append(f"{key}: {recorded_as} {old}, {current_as} {new}")
    return out


def read_profile_file(path: str, hint: bool = True) -> LearnedProfile:
    """Read and verify a memory file; raises :class:`MemoryFileError`.

    The path is checked first (:func:`check_memory_path`: no FIFO, device, dangling link or
    oversized file is opened). With ``hint`` the error says how to recover (restore
    ``FILE.bak`` or start fresh).
    """
    try:
        real = check_memory_path(path)
        try:
            fd = os.open(real, os.O_RDONLY | os.O_NONBLOCK)   # a FIFO swapped in never blocks
            with os.fdopen(fd, "rb") as fh:
                if not stat.S_ISREG(os.fstat(fh.fileno()).st_mode):
                    raise MemoryFileError(f"memory file {path!r} is not a regular file")
                raw = fh.read(MAX_FILE_BYTES + 1)
        except OSError as exc:
            raise MemoryFileError(f"memory file {path!r}: cannot read ({exc.strerror})") from None
        if len(raw) > MAX_FILE_BYTES:
            raise MemoryFileError(f"memory file {path!r} has more than {MAX_FILE_BYTES} bytes")
        try:
            doc = json.loads(raw.decode("utf-8"))
        except (ValueError, RecursionError) as exc:   # JSON, UTF-8, over-long integers
            raise MemoryFileError(f"memory file {path!r}: not valid JSON, truncated or corrupted "
                                  f"({type(exc).__name__}: {exc})") from None
        try:
            profile = LearnedProfile.from_document(doc, source=f"memory file {path!r}")
        except (OverflowError, ValueError, TypeError) as exc:   # a number beyond float
            raise MemoryFileError(f"memory file {path!r}: malformed content ({exc})") from None
        if profile.feedforward.size and np.max(np.abs(profile.feedforward)) > MAX_ABS_FEEDFORWARD:
            raise MemoryFileError(f"memory file {path!r}: feedforward values beyond "
                                  f"+-{MAX_ABS_FEEDFORWARD:g} (N, N m); it was not learned on "
                                  f"a robot")
        return profile
    except MemoryFileError as exc:
        if hint:
            raise MemoryFileError(f"{exc}; {recovery_hint(path)}") from None
        raise


def _fsync_directory(directory: str) -> None:
    try:
        dir_fd = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)
    except OSError:
        pass


def _temporary_prefix(target: str) -> str:
    """The name prefix of this memory file's temporary files (``.m.json.tmp-``): only its
    own, so that the holder of its lock can remove those a killed process left."""
    return f".{os.path.basename(target)}.tmp-"


def _keep_backup(path: str, directory: str) -> None:
    """Make ``FILE.bak`` the current content of ``path`` (atomically; ``path`` stays)."""
    fd, tmp = tempfile.mkstemp(prefix=_temporary_prefix(path), suffix=".bak", dir=directory)
    os.close(fd)
    os.unlink(tmp)
    try:
        try:
            os.link(path, tmp)               # same inode: no copy, nothing half-written
        except OSError:
            shutil.copyfile(path, tmp)       # a file system without hard links
            with open(tmp, "rb") as fh:
                os.fsync(fh.fileno())
        os.replace(tmp, path + BACKUP_SUFFIX)
        if os.path.lexists(tmp):   # FILE.bak was already FILE (a crash between the two
            os.unlink(tmp)         # renames): rename() of two links to one file does nothing
    except BaseException:
        if os.path.lexists(tmp):
            os.unlink(tmp)
        raise


def write_profile_file(path: str, profile: LearnedProfile, backup: bool = True) -> None:
    """Write ``profile`` to ``path`` atomically: temporary file, flush, fsync, rename.

    With ``backup`` the previous content of ``path`` (if any) becomes ``path.bak`` first; at
    every moment ``path`` holds either the old or the new complete document. A symbolic
    link is followed: its target is replaced, the link stays. A disk or permission error is
    an ``OSError`` that names the file.
    """
    target = os.path.abspath(_target(path))
    directory = os.path.dirname(target)
    tmp = None
    try:
        os.makedirs(directory, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=_temporary_prefix(target), suffix=".json", dir=directory)
        os.fchmod(fd, 0o644)
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(profile.to_text())
            fh.flush()
            os.fsync(fh.fileno())
        kill_point("memory.written")
        if backup and os.path.exists(target):
            _keep_backup(target, directory)
            kill_point("memory.backup")
        os.replace(tmp, target)
        tmp = None
        kill_point("memory.replaced")
    except OSError as exc:
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)
        if exc.filename:
            raise
        raise OSError(exc.errno, f"{exc.strerror} (writing the memory file)", str(path)) from None
    except BaseException:
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)
        raise
    _fsync_directory(directory)


def move_aside(path: str) -> str | None:
    """Rename ``path`` to ``path.<date>-<time>.bak`` (never overwriting); returns the new name.

    ``None`` if there was no file.
    """
    if not os.path.exists(path):
        return None
    stamp = time.strftime("%Y%m%d-%H%M%S")
    target, i = f"{path}.{stamp}{BACKUP_SUFFIX}", 1
    while os.path.lexists(target):
        target, i = f"{path}.{stamp}-{i}{BACKUP_SUFFIX}", i + 1
    os.rename(path, target)
    _fsync_directory(os.path.dirname(os.path.abspath(path)))
    return target


@dataclass
class _FileLock:
    fd: int
    key: str
    path: str


_FILE_LOCKS: dict[str, _FileLock] = {}
"""Memory files this process holds, by real path (shared by every MemoryStore)."""


def acquire_lock_file(lock: str) -> int:
    """``fcntl.flock(lock, LOCK_EX | LOCK_NB)`` on the file ``lock`` (created); its open
    descriptor, the process id written in it.

    The kernel drops the lock when the process dies. The file is the one at ``lock`` when
    the lock is taken (a holder that removes it on release, :func:`release_lock_file`, does
    not leave two processes each holding a lock of its own). Raises ``BlockingIOError`` if
    another process holds it (its pid is the exception's ``filename2``), another
    ``OSError`` if the file cannot be opened or locked.
    """
    for _ in range(100):
        fd = os.open(lock, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644)
        try:
            if not stat.S_ISREG(os.fstat(fd).st_mode):
                raise OSError(errno.EINVAL, "not a regular file", lock)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError as exc:
                other = os.pread(fd, 64, 0).decode("ascii", "replace").strip() or "unknown"
                raise BlockingIOError(exc.errno, exc.strerror, lock, None, other) from None
            try:
                same = os.stat(lock, follow_symlinks=False).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                os.ftruncate(fd, 0)
                os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
                return fd
        except BaseException:
            os.close(fd)
            raise
        os.close(fd)          # the holder removed the file as we locked it: take the new one
    raise OSError(errno.EAGAIN, "the lock file keeps changing", lock)


def release_lock_file(fd: int, lock: str) -> None:
    """Remove the lock file ``lock`` (if it is still the one ``fd`` holds) and release it."""
    try:
        try:
            if os.stat(lock, follow_symlinks=False).st_ino == os.fstat(fd).st_ino:
                os.unlink(lock)
        except OSError:
            pass
        fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


def _remove_leftovers(target: str) -> None:
    """Temporary files of ``target`` that a killed process left (only its own names)."""
    directory, prefix = os.path.dirname(os.path.abspath(target)), _temporary_prefix(target)
    try:
        names = os.listdir(directory)
    except OSError:
        return
    for name in names:
        if name.startswith(prefix):
            try:
                os.unlink(os.path.join(directory, name))
            except OSError:
                pass


def lock_memory_file(path: str, key: str) -> None:
    """Claim ``path`` for the controller ``key`` of this process (idempotent for ``key``).

    The path is checked first (:func:`check_memory_path`), then ``FILE.lock`` is locked
    (:func:`acquire_lock_file`); the kernel drops the lock when the process dies, so a
    killed run never leaves a stale lock, and :func:`unlock_memory_files` removes the file.
    Holding it, the temporary files a killed writer of ``FILE`` left are removed. Raises
    :class:`MemoryFileError` if another process, or another key of this process, holds the
    file, or if the path or its lock file cannot be used.
    """
    real = os.path.realpath(path)
    held = _FILE_LOCKS.get(real)
    if held is not None:
        if held.key == key:
            return
        raise MemoryFileError(
            f"memory file {path!r} is already used by controller {held.key!r} in this process; "
            f"two controllers must not learn into one memory file (give {key!r} its own file)")
    check_memory_path(path)
    lock = real + LOCK_SUFFIX
    try:
        os.makedirs(os.path.dirname(real), exist_ok=True)
        fd = acquire_lock_file(lock)
    except BlockingIOError as exc:
        raise MemoryFileError(
            f"memory file {path!r} is in use by another process (pid {exc.filename2}, lock "
            f"{lock!r}); wait until it ends or use another memory file") from None
    except OSError as exc:
        raise MemoryFileError(f"memory file {path!r}: cannot lock {lock!r} ({exc.strerror}); "
                              f"the lock must be a regular file beside the memory file") from None
    _FILE_LOCKS[real] = _FileLock(fd, key, path)
    _remove_leftovers(real)


def unlock_memory_files(key: str) -> None:
    """Release every memory file that ``key`` holds in this process (the lock files removed)."""
    for real, held in list(_FILE_LOCKS.items()):
        if held.key == key:
            del _FILE_LOCKS[real]
            release_lock_file(held.fd, real + LOCK_SUFFIX)


def _identity(path: str):
    """``(device, inode, size, mtime_ns)`` of ``path``, ``None`` if it does not exist."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return None
    return st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns


class MemoryStore:
    """Learned profiles of this process, by key (the FMU instance name)."""

    def __init__(self):
        self._profiles: dict[str, LearnedProfile] = {}
        self._fresh: set[tuple[str, str]] = set()
        self._seen: dict[tuple[str, str], tuple | None] = {}  # (key, real path) -> _identity
        self._notices: dict[str, str] = {}

    def load(self, key: str, grid: TrialGrid, n: int, gains: LearningGains,
             memory_file: str = "") -> LearnedProfile:
        """The profile to use for the next trial of ``key`` (a copy).

        With a memory file, ``key`` claims it (:func:`lock_memory_file`) and the profile is
        the file's whenever the file changed since this process last read or wrote it (or
        this process has none); otherwise the one in this process; else ``m_0 = 0``. A file
        that changed without continuing this process's profile (not more trials) is taken
        with a warning (:meth:`load_notice`). A profile on another grid is refused with
        :class:`MemoryFileError`, never silently replaced.
        """
        profile = self._profiles.get(key)
        from_file = False
        if memory_file:
            lock_memory_file(memory_file, key)
            seen_key = (key, os.path.realpath(memory_file))
            current = _identity(memory_file)
            if current is not None and (profile is None or self._seen.get(seen_key, False) != current):
                on_file = read_profile_file(memory_file)
                if profile is not None and on_file.trials <= profile.trials:
                    self._notices[key] = (
                        f"memory file {memory_file!r} changed since this process last used it and "
                        f"does not continue its history (the file has {on_file.trials} trials, "
                        f"{on_file.updates} updates; this process had {profile.trials}, "
                        f"{profile.updates}): a restored backup or another writer's history; "
                        f"learning goes on from the file's profile")
                profile, from_file = on_file, True
                self._seen[seen_key] = current
        if profile is None:
            return LearnedProfile.zeros(grid, n, gains)
        if profile.matches(grid, n):
            if from_file:  # only a profile that fits is kept in the process
                self._profiles[key] = profile
        else:
            where = f"memory file {memory_file!r}" if memory_file else "this process"
            hint = recovery_hint(memory_file) if memory_file else \
                "forget it explicitly (MemoryStore.forget) to start fresh"
            raise MemoryFileError(
                f"learned profile of {key!r} in {where} was learned on a grid of "
                f"{profile.samples} samples of {profile.step_size!r} s for "
                f"{profile.feedforward.shape[1]} joints; this trial has {grid.samples} samples "
                f"of {grid.step_size!r} s for {n} joints; {hint}")
        return profile.copy()

    def load_notice(self, key: str) -> str | None:
        """A warning of the last :meth:`load` of ``key`` (taken: the next call gives ``None``)."""
        return self._notices.pop(key, None)

    def commit(self, key: str, profile: LearnedProfile, memory_file: str = "") -> None:
        """Make ``profile`` the one of ``key``; write the memory file first, if any.

        The previous file becomes ``memory_file.bak``. Refused with :class:`MemoryFileError`
        (nothing written, the process's profile unchanged) if the file changed since this
        process loaded or wrote it: a writer that ignored the lock; its update is not lost.
        """
        if memory_file:
            lock_memory_file(memory_file, key)
            seen_key = (key, os.path.realpath(memory_file))
            current = _identity(memory_file)
            if current is not None and self._seen.get(seen_key) != current:
                raise MemoryFileError(
                    f"memory file {memory_file!r} changed while controller {key!r} used it (another "
                    f"writer that did not take the lock {memory_file + LOCK_SUFFIX!r}); this trial "
                    f"is not committed and the file is left as it is, so neither update is lost")
            write_profile_file(memory_file, profile, backup=True)
            self._seen[seen_key] = _identity(memory_file)
        self._profiles[key] = profile.copy()

    def start_fresh(self, key: str, memory_file: str = "") -> str | None:
        """Forget the profile of ``key`` and move ``memory_file`` aside: the next trial has ``m_0 = 0``.

        Returns where the old file went (``FILE.<date>-<time>.bak``) or ``None``. Refused with
        :class:`MemoryFileError` if another process uses the file.
        """
        self._profiles.pop(key, None)
        moved = None
        if memory_file:
            lock_memory_file(memory_file, key)
            moved = move_aside(memory_file)
            self._fresh.add((key, os.path.realpath(memory_file)))
            self._seen[(key, os.path.realpath(memory_file))] = None
        return moved

    def started_fresh(self, key: str, memory_file: str) -> bool:
        """Whether :meth:`start_fresh` already ran for ``key`` and ``memory_file`` in this process."""
        return (key, os.path.realpath(memory_file)) in self._fresh

    def release(self, key: str) -> None:
        """Release the memory files ``key`` holds (the in-process profile stays)."""
        unlock_memory_files(key)

    def peek(self, key: str) -> LearnedProfile | None:
        """The committed profile of ``key`` (not a copy), or ``None``."""
        return self._profiles.get(key)

    def forget(self, key: str) -> None:
        """Drop the in-process profile of ``key`` and release its files (left on disk)."""
        self._profiles.pop(key, None)
        self._notices.pop(key, None)
        for seen_key in [k for k in self._seen if k[0] == key]:
            del self._seen[seen_key]
        unlock_memory_files(key)

    def keys(self):
        return list(self._profiles)


default_store = MemoryStore()
"""The process-wide store that the controller FMU uses."""
