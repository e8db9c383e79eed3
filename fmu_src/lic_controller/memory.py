"""Where the learned feedforward ``m_k`` lives between trials.

pythonfmu's ``fmi2Reset`` builds a new Python object of the slave class, and an importer may
free an instance and instantiate a new one for every run. The learned profile therefore
lives outside the slave object, in a :class:`MemoryStore` that is a module-level object of
this package (one per process), keyed by the FMU instance name: two instances with
different names never share a profile; an instance re-created under the same name (after
``fmi2Reset`` or ``fmi2FreeInstance`` + ``fmi2Instantiate``) finds its profile again.

With a memory file the profile also survives the process: the file is written atomically
(temporary file, flush, fsync, rename) after every committed trial and records the grid,
the gains it was learned with and a SHA-256 checksum of its content. It is JSON (no pickle).
"""
from __future__ import annotations

from dataclasses import dataclass, field
import hashlib
import json
import os
import tempfile

import numpy as np

from .parameters import LearningGains, TrialGrid

FILE_FORMAT = "lic-learned-profile"
FILE_VERSION = 1


class MemoryFileError(RuntimeError):
    """A memory file cannot be used (unreadable, corrupted, or learned on another grid)."""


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
        body = {
            "format": FILE_FORMAT,
            "version": FILE_VERSION,
            "step_size": self.step_size,
            "samples": int(self.samples),
            "joints": int(self.feedforward.shape[1]),
            "trials": int(self.trials),
            "updates": int(self.updates),
            "gains": self.gains,
            "feedforward": self.feedforward.tolist(),
        }
        body["sha256"] = _checksum(body)
        return body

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
            profile = cls(ff, float(doc["step_size"]), int(doc["trials"]), int(doc["updates"]),
                          dict(doc["gains"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise MemoryFileError(f"{source}: malformed content ({exc})") from None
        if ff.ndim != 2 or ff.shape != (doc["samples"], doc["joints"]) or not np.all(np.isfinite(ff)):
            raise MemoryFileError(f"{source}: feedforward has shape {ff.shape} or non-finite values")
        return profile


def gains_record(gains: LearningGains) -> dict:
    return {"k1": gains.k1.tolist(), "a": gains.a.tolist(), "alpha": gains.alpha.tolist(),
            "beta": gains.beta.tolist(), "lead": int(gains.lead)}


def _checksum(body: dict) -> str:
    text = json.dumps(body, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def read_profile_file(path: str) -> LearnedProfile:
    """Read and verify a memory file; raises :class:`MemoryFileError`."""
    try:
        with open(path, "r", encoding="utf-8") as fh:
            doc = json.load(fh)
    except OSError as exc:
        raise MemoryFileError(f"memory file {path!r}: cannot read ({exc.strerror})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise MemoryFileError(f"memory file {path!r}: not valid JSON, truncated or corrupted "
                              f"({exc})") from None
    return LearnedProfile.from_document(doc, source=f"memory file {path!r}")


def write_profile_file(path: str, profile: LearnedProfile) -> None:
    """Write ``profile`` to ``path`` atomically: temporary file, flush, fsync, rename."""
    path = os.path.abspath(path)
    directory = os.path.dirname(path)
    os.makedirs(directory, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=".json", dir=directory)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            json.dump(profile.to_document(), fh, separators=(",", ":"))
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    try:
        dir_fd = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)
    except OSError:
        pass


class MemoryStore:
    """Learned profiles of this process, by key (the FMU instance name)."""

    def __init__(self):
        self._profiles: dict[str, LearnedProfile] = {}

    def load(self, key: str, grid: TrialGrid, n: int, gains: LearningGains,
             memory_file: str = "") -> LearnedProfile:
        """The profile to use for the next trial of ``key`` (a copy).

        Looks in this process first, then in ``memory_file`` (if given and present), else
        starts from ``m_0 = 0``. A profile on another grid is refused with
        :class:`MemoryFileError`, never silently replaced.
        """
        profile = self._profiles.get(key)
        if profile is None and memory_file and os.path.exists(memory_file):
            profile = read_profile_file(memory_file)
            self._profiles[key] = profile
        if profile is None:
            return LearnedProfile.zeros(grid, n, gains)
        if not profile.matches(grid, n):
            raise MemoryFileError(
                f"learned profile of {key!r} was learned on a grid of {profile.samples} samples "
                f"of {profile.step_size!r} s for {profile.feedforward.shape[1]} joints; this trial "
                f"has {grid.samples} samples of {grid.step_size!r} s for {n} joints "
                f"(forget it explicitly to start fresh)")
        return profile.copy()

    def commit(self, key: str, profile: LearnedProfile, memory_file: str = "") -> None:
        """Make ``profile`` the one of ``key``; write the memory file first, if any."""
        if memory_file:
            write_profile_file(memory_file, profile)
        self._profiles[key] = profile.copy()

    def peek(self, key: str) -> LearnedProfile | None:
        """The committed profile of ``key`` (not a copy), or ``None``."""
        return self._profiles.get(key)

    def forget(self, key: str) -> None:
        """Drop the in-process profile of ``key`` (files are left alone)."""
        self._profiles.pop(key, None)

    def keys(self):
        return list(self._profiles)


default_store = MemoryStore()
"""The process-wide store that the controller FMU uses."""
