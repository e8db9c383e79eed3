"""Writing a results folder trial by trial (the layout and its guarantees: :mod:`lic.results`).

:class:`ResultsWriter` has one method per step of a run: it is made for a new run
(:meth:`~ResultsWriter.__init__`, or going on with one: ``resume``), records each finished
trial (:meth:`~ResultsWriter.add_trial`: the trial's file, the index, the summary),
notes lost trials and an abort, and finishes (:meth:`~ResultsWriter.finish`: one
self-contained ``trials.h5`` and the summary's ``final``). It draws no plots: the code
that writes a folder (:mod:`lic.experiment`) calls :func:`lic.plots.plot_results` after.
"""
from __future__ import annotations

import os
from pathlib import Path
import shutil

import h5py
import numpy as np

from ..metrics import reference_on_grid, trial_impedance_error
from ..scenario import Scenario
from ..trial import SIGNALS
from .atomic import write_h5_atomic, write_json_atomic
from .layout import SUMMARY, TIME_SERIES, TRIAL_DIR, ResultsError, trial_name
from .reader import read_summary


def _grid_attributes(h5, grid) -> None:
    """The file-level attributes of ``trials.h5``: the grid and the signals it holds."""
    h5.attrs["step_size"] = grid.step_size
    h5.attrs["samples"] = grid.samples
    h5.attrs["signals"] = ",".join(SIGNALS + ("w",))


def _copy_group(src, dest) -> None:
    for key, value in src.attrs.items():
        dest.attrs[key] = value
    for name in src:
        dest.create_dataset(name, data=src[name][()])


def new_summary(scenario: Scenario, engine: str, memory_file: str = "",
                memory_trials_at_start: int = 0, planned_trials: int | None = None) -> dict:
    """The ``summary.json`` of a run that has not recorded a trial yet (status ``running``)."""
    return {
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
            self._go_on(keep_trials)
        else:
            self._start(overwrite)
            self.summary = new_summary(scenario, engine, memory_file, memory_trials_at_start,
                                       planned_trials)
        self.trial_dir.mkdir(exist_ok=True)
        self._write_index()
        self._write_summary()

    # -- the steps of a run -------------------------------------------------------------
    def _start(self, overwrite: bool) -> None:
        """A new run: the folder made, or a run there replaced (``overwrite``) or refused."""
        if (self.dir / SUMMARY).exists():
            if not overwrite:
                raise ResultsError(f"{str(self.dir)!r} already holds a run (summary.json); "
                                   f"go on with it (lic run --resume {self.dir}) or choose "
                                   f"another --out")
            shutil.rmtree(self.trial_dir, ignore_errors=True)
        self.dir.mkdir(parents=True, exist_ok=True)

    def _go_on(self, keep_trials: int) -> None:
        """Resume: the summary's first ``keep_trials`` trials and their time series kept."""
        self.summary = read_summary(self.dir)
        self.summary["trials"] = [m for m in self.summary["trials"] if m["trial"] < keep_trials]
        self.summary["status"] = "running"
        self.summary.pop("aborted", None)
        self.summary.pop("final", None)
        self.summary["resumed"] = self.summary.get("resumed", []) + [keep_trials]
        self._adopt_time_series(keep_trials)

    def add_trial(self, record, metrics: dict, committed_trials: int | None = None) -> None:
        """Record one finished trial: its HDF5 file, the index, then the summary.

        ``committed_trials`` is the memory's ``trials`` counter after this trial.
        """
        self._write_trial_file(record)
        self._write_index()
        self._record_metrics(record.trial, metrics, committed_trials)
        self._write_summary()

    def note_lost(self, trials) -> None:
        """Trials whose learning is in the memory file but whose results were lost."""
        lost = sorted(set(self.summary.get("lost_trials", [])) | {int(k) for k in trials})
        self.summary["lost_trials"] = lost
        self._write_summary()

    def abort(self, trial: int, reason: str, kind: str = "fault") -> None:
        """A trial was stopped (bad signal, divergence): nothing of it was committed."""
        self.summary["status"] = "aborted"
        self.summary["aborted"] = {"trial": int(trial), "kind": kind, "reason": reason,
                                   "committed_trials": self.summary.get("committed_trials")}
        self._write_summary()

    def finish(self, result) -> Path:
        """Consolidate ``trials.h5`` with the final profile, then the summary's ``final``."""
        self._consolidate(result.final_profile)
        if self.summary.get("status") != "aborted":
            self.summary["status"] = "complete"
        if self.summary["trials"]:
            self.summary["final"] = self._final_entry(result.wall_time_s)
        self._write_summary()
        return self.dir

    # -- the files ----------------------------------------------------------------------
    def _write_summary(self) -> None:
        write_json_atomic(self.dir / SUMMARY, self.summary)

    def _record_metrics(self, trial: int, metrics: dict, committed_trials: int | None) -> None:
        """The trial's entry in the summary (replacing one of the same index), in order."""
        self.summary["trials"] = [m for m in self.summary["trials"] if m["trial"] != trial]
        self.summary["trials"].append(metrics)
        self.summary["trials"].sort(key=lambda m: m["trial"])
        if committed_trials is not None:
            self.summary["committed_trials"] = int(committed_trials)

    def _final_entry(self, wall_time_s: float) -> dict:
        """The summary's ``final``: trials, last / first RMS impedance error (36), wall time."""
        trials = self.summary["trials"]
        first, last = trials[0], trials[-1]
        return {"trials": len(trials),
                "rms_impedance_error_ratio": (np.array(last["rms_impedance_error"])
                                              / np.array(first["rms_impedance_error"])).tolist(),
                "wall_time_s": wall_time_s}

    def _trial_files(self) -> dict[int, Path]:
        files = {}
        if self.trial_dir.is_dir():
            for p in self.trial_dir.glob("trial_*.h5"):
                try:
                    files[int(p.stem.split("_", 1)[1])] = p
                except ValueError:
                    pass
        return files

    def _write_trial_file(self, record) -> None:
        """``trials/trial_007.h5``: the record's signals and its impedance error ``w`` (36)."""
        w = trial_impedance_error(self.scenario, record, self.reference)

        def fill(g):
            g.attrs["contact_height"] = record.contact_height
            g.attrs["completed"] = bool(record.completed)
            g.create_dataset("time", data=record.time)
            for signal, data in record.signals().items():
                g.create_dataset(signal, data=data)
            g.create_dataset("w", data=w)

        write_h5_atomic(self.trial_dir / f"{trial_name(record.trial)}.h5", fill)

    def _write_index(self) -> None:
        """``trials.h5`` while the run goes on: external links to the per-trial files."""
        files = self._trial_files()
        grid = self.scenario.grid

        def fill(h5):
            _grid_attributes(h5, grid)
            for k in sorted(files):
                h5[trial_name(k)] = h5py.ExternalLink(f"{TRIAL_DIR}/{files[k].name}", "/")

        write_h5_atomic(self.h5_path, fill)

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
                        write_h5_atomic(self.trial_dir / f"{name}.h5",
                                        lambda out, g=h5[name]: _copy_group(g, out))
        for k, p in self._trial_files().items():
            if k not in kept:
                p.unlink()
        for p in self.trial_dir.glob(".tmp-*"):
            p.unlink()

    def _consolidate(self, final_profile) -> None:
        """One self-contained ``trials.h5`` (every trial and the final profile); ``trials/``
        removed."""
        files = self._trial_files()
        grid = self.scenario.grid

        def fill(h5):
            _grid_attributes(h5, grid)
            for k in sorted(files):
                with h5py.File(files[k], "r") as src:
                    _copy_group(src, h5.create_group(trial_name(k)))
            if final_profile is not None:
                h5.create_dataset("final_profile", data=final_profile)

        write_h5_atomic(self.h5_path, fill)
        shutil.rmtree(self.trial_dir, ignore_errors=True)
