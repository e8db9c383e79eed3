"""The results folder of a learning run.

* ``summary.json`` -- scenario, grid and per-trial measures; rewritten atomically after
  every trial, so it always describes the trials that finished. It also says which memory
  file the run learned into and how many trials that file had committed when the run
  started (``memory_trials_at_start``), so that ``lic run --resume`` knows where to go on;
  ``status`` is ``"running"``, ``"complete"`` or ``"aborted"`` (``aborted`` says why);
* ``trials.h5`` -- HDF5 (h5py): a group ``trial_000`` ... per trial with datasets ``time``
  (N,), ``X, Xdot, Xddot, F, T, m, z, w`` (N, 3) (``w`` is the impedance error (36)), and
  ``final_profile`` (N, 3), the learned feedforward. While the run goes on, each trial is its
  own file ``trials/trial_007.h5`` (written to a temporary name, fsynced and renamed) and
  ``trials.h5`` is a small index of HDF5 external links to them, itself replaced atomically:
  a run killed at any moment leaves every finished trial readable. At the end the trials are
  copied into one self-contained ``trials.h5`` (again atomically) and ``trials/`` is removed;
* ``*.png`` -- the plots of :mod:`lic.plots`.

The order after each trial is: the controller commits the trial to its memory file (inside
the last ``doStep``), then the trial's HDF5 file, then ``summary.json``. A crash can
therefore leave the memory file one trial ahead of the summary, never behind; resume trusts
the memory file's ``trials`` counter (:func:`resume_point`).
"""
from __future__ import annotations

import json
import os
from pathlib import Path
import shutil
import tempfile

import h5py
import numpy as np

from .metrics import reference_on_grid, trial_impedance_error
from .scenario import Scenario
from .trial import SIGNALS

SUMMARY = "summary.json"
TIME_SERIES = "trials.h5"
TRIAL_DIR = "trials"


class ResultsError(RuntimeError):
    """A results folder cannot be written or resumed (exists already, not a run, ...)."""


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


def _write_h5_atomic(path: Path, fill) -> None:
    """Create the HDF5 file ``path`` by ``fill(h5)`` atomically (:func:`write_atomic`)."""
    def write(tmp):
        with h5py.File(tmp, "w") as h5:
            fill(h5)
    write_atomic(path, write, ".h5")


def _grid_attributes(h5, grid) -> None:
    """The file-level attributes of ``trials.h5``: the grid and the signals it holds."""
    h5.attrs["step_size"] = grid.step_size
    h5.attrs["samples"] = grid.samples
    h5.attrs["signals"] = ",".join(SIGNALS + ("w",))


def trial_name(trial: int) -> str:
    return f"trial_{trial:03d}"


class ResultsWriter:
    """Writes a results folder trial by trial.

    Parameters
    ----------
    out_dir : path
        The folder (created). Refused with :class:`ResultsError` if it already holds a run,
        unless ``resume``.
    scenario : Scenario
    engine : str
    memory_file : str
        The controller's memory file ("" for none), recorded for resume.
    memory_trials_at_start : int
        The memory's ``trials`` counter when the run started.
    planned_trials : int, optional
        Trials the run is to have (default: ``scenario.trials``).
    resume : bool
        Go on with the run in ``out_dir``: keep its first ``keep_trials`` trials.
    keep_trials : int
        With ``resume``: trials (by index ``0 .. keep_trials-1``) to keep; later entries
        (written after a crash that the memory file does not confirm) are dropped.
    overwrite : bool
        Without ``resume``: replace a run already in ``out_dir`` (else :class:`ResultsError`).
    """

    def __init__(self, out_dir, scenario: Scenario, engine: str, memory_file: str = "",
                 memory_trials_at_start: int = 0, planned_trials: int | None = None,
                 resume: bool = False, keep_trials: int = 0, overwrite: bool = True):
        self.dir = Path(out_dir)
        self.scenario = scenario
        self.reference = reference_on_grid(scenario)
        self.h5_path = self.dir / TIME_SERIES
        self.trial_dir = self.dir / TRIAL_DIR
        if resume:
            self.summary = read_summary(self.dir)
            self.summary["trials"] = [m for m in self.summary["trials"] if m["trial"] < keep_trials]
            self.summary["status"] = "running"
            self.summary.pop("aborted", None)
            self.summary.pop("final", None)
            self.summary["resumed"] = self.summary.get("resumed", []) + [keep_trials]
            self._adopt_time_series(keep_trials)
        else:
            if (self.dir / SUMMARY).exists():
                if not overwrite:
                    raise ResultsError(f"{str(self.dir)!r} already holds a run (summary.json); "
                                       f"go on with it (lic run --resume {self.dir}) or choose "
                                       f"another --out")
                shutil.rmtree(self.trial_dir, ignore_errors=True)
            self.dir.mkdir(parents=True, exist_ok=True)
            self.summary = {
                "scenario": scenario.data,
                "engine": engine,
                "master": scenario.master,
                "step_size": scenario.grid.step_size,
                "samples": scenario.grid.samples,
                "planned_trials": int(scenario.trials if planned_trials is None else planned_trials),
                "memory_file": os.path.abspath(memory_file) if memory_file else "",
                "memory_trials_at_start": int(memory_trials_at_start),
                "status": "running",
                "trials": [],
            }
        self.trial_dir.mkdir(exist_ok=True)
        self._write_index()
        write_json_atomic(self.dir / SUMMARY, self.summary)

    # -- time series --------------------------------------------------------------------
    def _trial_files(self) -> dict[int, Path]:
        files = {}
        if self.trial_dir.is_dir():
            for p in self.trial_dir.glob("trial_*.h5"):
                try:
                    files[int(p.stem.split("_", 1)[1])] = p
                except ValueError:
                    pass
        return files

    def _adopt_time_series(self, keep_trials: int) -> None:
        """On resume: per-trial files for the kept trials (a finished run's file is split)."""
        self.trial_dir.mkdir(exist_ok=True)
        kept = {m["trial"] for m in self.summary["trials"]}
        if self.h5_path.exists() and not self._trial_files():
            # a run that had finished: its trials.h5 is self-contained; split it again
            with h5py.File(self.h5_path, "r") as h5:
                for k in sorted(kept):
                    name = trial_name(k)
                    if name in h5:
                        _write_h5_atomic(self.trial_dir / f"{name}.h5",
                                         lambda out, g=h5[name]: _copy_group(g, out))
        for k, p in self._trial_files().items():
            if k not in kept:
                p.unlink()
        for p in self.trial_dir.glob(".tmp-*"):
            p.unlink()

    def _write_index(self) -> None:
        files = self._trial_files()
        grid = self.scenario.grid

        def fill(h5):
            _grid_attributes(h5, grid)
            for k in sorted(files):
                h5[trial_name(k)] = h5py.ExternalLink(f"{TRIAL_DIR}/{files[k].name}", "/")

        _write_h5_atomic(self.h5_path, fill)

    def add_trial(self, record, metrics: dict, committed_trials: int | None = None) -> None:
        """Write one finished trial: its HDF5 file, the index, then the summary.

        ``committed_trials`` is the memory's ``trials`` counter after this trial.
        """
        w = trial_impedance_error(self.scenario, record, self.reference)

        def fill(g):
            g.attrs["contact_height"] = record.contact_height
            g.attrs["completed"] = bool(record.completed)
            g.create_dataset("time", data=record.time)
            for signal, data in record.signals().items():
                g.create_dataset(signal, data=data)
            g.create_dataset("w", data=w)

        _write_h5_atomic(self.trial_dir / f"{trial_name(record.trial)}.h5", fill)
        self._write_index()
        self.summary["trials"] = [m for m in self.summary["trials"] if m["trial"] != record.trial]
        self.summary["trials"].append(metrics)
        self.summary["trials"].sort(key=lambda m: m["trial"])
        if committed_trials is not None:
            self.summary["committed_trials"] = int(committed_trials)
        write_json_atomic(self.dir / SUMMARY, self.summary)

    def note_lost(self, trials) -> None:
        """Trials whose learning is in the memory file but whose results were lost."""
        lost = sorted(set(self.summary.get("lost_trials", [])) | {int(k) for k in trials})
        self.summary["lost_trials"] = lost
        write_json_atomic(self.dir / SUMMARY, self.summary)

    def abort(self, trial: int, reason: str, kind: str = "fault") -> None:
        """A trial was stopped (bad signal, divergence): nothing of it was committed."""
        self.summary["status"] = "aborted"
        self.summary["aborted"] = {"trial": int(trial), "kind": kind, "reason": reason,
                                   "committed_trials": self.summary.get("committed_trials")}
        write_json_atomic(self.dir / SUMMARY, self.summary)

    def finish(self, result) -> Path:
        """Consolidate ``trials.h5``, add the final profile and the summary's ``final``, plot."""
        files = self._trial_files()
        final_profile = result.final_profile
        grid = self.scenario.grid

        def fill(h5):
            _grid_attributes(h5, grid)
            for k in sorted(files):
                with h5py.File(files[k], "r") as src:
                    _copy_group(src, h5.create_group(trial_name(k)))
            if final_profile is not None:
                h5.create_dataset("final_profile", data=final_profile)

        _write_h5_atomic(self.h5_path, fill)
        shutil.rmtree(self.trial_dir, ignore_errors=True)
        trials = self.summary["trials"]
        if self.summary.get("status") != "aborted":
            self.summary["status"] = "complete"
        if trials:
            first, last = trials[0], trials[-1]
            self.summary["final"] = {
                "trials": len(trials),
                "rms_impedance_error_ratio": (np.array(last["rms_impedance_error"])
                                              / np.array(first["rms_impedance_error"])).tolist(),
                "wall_time_s": result.wall_time_s,
            }
        write_json_atomic(self.dir / SUMMARY, self.summary)
        if trials:
            from .plots import plot_results
            plot_results(self.dir)
        return self.dir


def _copy_group(src, dest) -> None:
    for key, value in src.attrs.items():
        dest.attrs[key] = value
    for name in src:
        dest.create_dataset(name, data=src[name][()])


def read_summary(out_dir) -> dict:
    """``summary.json`` of a results folder; :class:`ResultsError` if missing or unreadable."""
    path = Path(out_dir) / SUMMARY
    try:
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    except FileNotFoundError:
        raise ResultsError(f"{str(out_dir)!r} is not a results folder (no {SUMMARY})") from None
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ResultsError(f"{str(path)!r} cannot be read ({exc})") from None


def read_trial(out_dir, trial: int) -> dict:
    """The time series of one trial as a dict of arrays."""
    with h5py.File(Path(out_dir) / TIME_SERIES, "r") as h5:
        g = h5[trial_name(trial)]
        return {name: g[name][()] for name in g}


def resume_point(summary: dict, memory_trials: int) -> dict:
    """Where a run goes on, from its summary and its memory file's ``trials`` counter.

    Returns ``{"next_trial", "recorded", "lost", "dropped"}``: the index of the first trial
    to run, the trials whose results are kept, the trials whose learning is committed but
    whose results were lost (the run was killed between the memory commit and the summary),
    and the entries the memory file does not confirm (dropped).
    """
    start = int(summary.get("memory_trials_at_start", 0))
    committed = int(memory_trials) - start
    if committed < 0:
        raise ResultsError(f"the memory file has {memory_trials} trials, fewer than the "
                           f"{start} it had when this run started: it is not this run's memory")
    recorded = sorted(m["trial"] for m in summary.get("trials", []) if m["trial"] < committed)
    dropped = sorted(m["trial"] for m in summary.get("trials", []) if m["trial"] >= committed)
    lost = sorted(set(range(committed)) - set(recorded))
    return {"next_trial": committed, "recorded": recorded, "lost": lost, "dropped": dropped}
