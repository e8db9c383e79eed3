"""Writing a results folder trial by trial (the layout and its guarantees: :mod:`lic.results`).

:class:`ResultsWriter` has one method per step of a run: it is made for a new run
(:meth:`~ResultsWriter.__init__`, or going on with one: ``resume``), records each finished
trial (:meth:`~ResultsWriter.add_trial`: its line in ``trials.jsonl``, its time series if
kept, the summary at a bounded rate), notes lost trials, an abort or an interrupt, and
finishes in two steps (:meth:`~ResultsWriter.consolidate`: one self-contained ``trials.h5``;
:meth:`~ResultsWriter.complete`: the summary's ``final`` and status). It draws no plots: the
code that writes a folder (:mod:`lic.experiment`) plots between the two steps, so that a
folder whose status is ``complete`` has everything.

The cost of recording a trial does not grow with the run: one appended line, a summary
rewritten at most every :data:`~lic.results.layout.SUMMARY_INTERVAL_S` (with every trial's
measures only up to :data:`~lic.results.layout.SUMMARY_TRIALS_MAX` trials), and the time
series of a bounded number of trials (:func:`~lic.results.layout.keeps_series`).
"""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
import shutil
import time

import h5py
import numpy as np

from lic_controller.memory import kill_point

from ..metrics import reference_on_grid, trial_impedance_error
from ..scenario import Scenario
from ..trial import SIGNALS
from .atomic import TEMPORARY_PREFIX, append_line, write_atomic, write_h5_atomic, write_json_atomic
from .layout import (METRICS, REFERENCE, SUMMARY, SUMMARY_INTERVAL_S, SUMMARY_TRIALS_MAX,
                     TIME_SERIES, TRIAL_DIR, ResultsError, default_series_every, keeps_series,
                     trial_name)
from .reader import read_metrics, read_summary

INDEX, CONSOLIDATED = "index", "consolidated"
"""``trials.h5``'s ``layout`` attribute: links to ``trials/`` while the run goes on, or one
self-contained file."""


def profile_fingerprint(feedforward) -> str:
    """SHA-256 of a learned feedforward's values (float64, little-endian, C order): what a
    trial's record says the memory held after it, checked by ``lic run --resume``."""
    data = np.ascontiguousarray(feedforward, dtype="<f8")
    return hashlib.sha256(data.tobytes()).hexdigest()


def scenario_fingerprint(data: dict) -> str:
    """SHA-256 of a scenario's data (canonical JSON): the summary's ``scenario_sha256``."""
    text = json.dumps(data, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _grid_attributes(h5, grid, layout: str, series_every: int) -> None:
    """The file-level attributes of ``trials.h5``: the grid, the signals, the layout."""
    h5.attrs["step_size"] = grid.step_size
    h5.attrs["samples"] = grid.samples
    h5.attrs["signals"] = ",".join(SIGNALS + ("w",))
    h5.attrs["layout"] = layout
    h5.attrs["series_every"] = int(series_every)


def _copy_group(src, dest) -> None:
    for key, value in src.attrs.items():
        dest.attrs[key] = value
    for name in src:
        dest.create_dataset(name, data=src[name][()])


def new_summary(scenario: Scenario, engine: str, memory_file: str = "",
                memory_trials_at_start: int = 0, planned_trials: int | None = None,
                series_every: int | None = None) -> dict:
    """The ``summary.json`` of a run that has not recorded a trial yet (status ``running``)."""
    planned = int(scenario.trials if planned_trials is None else planned_trials)
    summary = {
        "scenario": scenario.data,
        "scenario_sha256": scenario_fingerprint(scenario.data),
        "engine": engine,
        "master": scenario.master,
        "step_size": scenario.grid.step_size,
        "samples": scenario.grid.samples,
        "planned_trials": planned,
        "memory_file": os.path.abspath(memory_file) if memory_file else "",
        "memory_trials_at_start": int(memory_trials_at_start),
        "series_every": int(series_every or default_series_every(planned)),
        "status": "running",
        "trials_recorded": 0,
    }
    if planned <= SUMMARY_TRIALS_MAX:
        summary["trials"] = []
    else:
        summary["trials_file"] = METRICS
    return summary


class ResultsWriter:
    """Writes a results folder trial by trial.

    Parameters
    ----------
    out_dir : path
        The folder (created). Refused with :class:`ResultsError` if it already holds a run,
        unless ``resume`` or ``overwrite``. The caller holds its lock (:mod:`lic.results.lock`).
    scenario : Scenario
    engine : str
    memory_file : str
        The controller's memory file ("" for none), recorded for resume.
    memory_trials_at_start : int
        The memory's ``trials`` counter when the run started.
    planned_trials : int, optional
        Trials the run is to have (default: ``scenario.trials``).
    series_every : int, optional
        Keep the time series of every ``series_every``-th trial (and the first, the last and
        the 1-2-5 trials, :func:`~lic.results.layout.keeps_series`); default
        :func:`~lic.results.layout.default_series_every` (every trial up to 100 trials).
    resume : bool
        Go on with the run in ``out_dir``: keep its first ``keep_trials`` trials.
    keep_trials : int
        With ``resume``: trials (by index ``0 .. keep_trials-1``) to keep; later entries
        (written after a crash that the memory file does not confirm) are dropped.
    overwrite : bool
        Without ``resume``: replace a run already in ``out_dir`` (else :class:`ResultsError`).
    warnings : sequence of str
        Recorded in the summary's ``warnings`` (e.g. a mismatch accepted with ``--force``).
    """

    summary_interval_s = SUMMARY_INTERVAL_S
    """The summary is rewritten after a trial only if this long [s] passed since the last."""

    def __init__(self, out_dir, scenario: Scenario, engine: str, memory_file: str = "",
                 memory_trials_at_start: int = 0, planned_trials: int | None = None,
                 series_every: int | None = None, resume: bool = False, keep_trials: int = 0,
                 overwrite: bool = True, warnings=()):
        self.dir = Path(out_dir)
        self.scenario = scenario
        self.reference = reference_on_grid(scenario)
        self.h5_path = self.dir / TIME_SERIES
        self.trial_dir = self.dir / TRIAL_DIR
        self.metrics_path = self.dir / METRICS
        self._written_at = 0.0
        if resume:
            self._go_on(keep_trials)
        else:
            self._start(overwrite)
            self.summary = new_summary(scenario, engine, memory_file, memory_trials_at_start,
                                       planned_trials, series_every)
            self.first = self.last = None
            self.series = set()
        if warnings:
            self.summary["warnings"] = self.summary.get("warnings", []) + list(warnings)
        self.planned = int(self.summary["planned_trials"])
        self.every = int(self.summary["series_every"])
        self._write_summary(force=True)       # first: from here on the folder is a run
        try:
            self.trial_dir.mkdir(exist_ok=True)
            self._write_index()
        except OSError as exc:
            self.failed(int(self.summary.get("trials_recorded", 0)), exc)
            raise

    # -- the steps of a run -------------------------------------------------------------
    def _start(self, overwrite: bool) -> None:
        """A new run: the folder made, or a run there replaced (``overwrite``) or refused."""
        if (self.dir / SUMMARY).exists() or self.metrics_path.exists():
            if not overwrite:
                raise ResultsError(f"{str(self.dir)!r} already holds a run (summary.json); "
                                   f"go on with it (lic run --resume {self.dir}) or choose "
                                   f"another --out")
            for path in (self.dir / SUMMARY, self.metrics_path, self.h5_path):
                if path.exists():
                    path.unlink()
            shutil.rmtree(self.trial_dir, ignore_errors=True)
        self.dir.mkdir(parents=True, exist_ok=True)
        self._remove_temporaries()

    def _go_on(self, keep_trials: int) -> None:
        """Resume: the first ``keep_trials`` trials and their time series kept, the rest and
        whatever a kill left (temporary files, a half-removed ``trials/``) removed."""
        self.summary = read_summary(self.dir)
        self.summary.setdefault("series_every",
                                default_series_every(self.summary["planned_trials"]))
        if self.metrics_path.exists():
            entries = read_metrics(self.dir)
            untidy = self._metrics_untidy(len(entries))
        else:   # a folder written before trials.jsonl: the summary's list
            entries, untidy = list(self.summary.get("trials", [])), True
        kept = [m for m in entries if m["trial"] < keep_trials]
        if len(kept) != len(entries) or untidy:
            write_atomic(self.metrics_path, lambda tmp: Path(tmp).write_text(
                "".join(json.dumps(m) + "\n" for m in kept), encoding="utf-8"), ".jsonl")
        self.first = kept[0] if kept else None
        self.last = kept[-1] if kept else None
        if "trials_file" not in self.summary:
            self.summary["trials"] = kept
        else:
            self.summary.pop("trials", None)
        self.summary["trials_recorded"] = len(kept)
        if kept:
            self.summary["committed_trials"] = kept[-1].get("committed_trials")
        self.summary["status"] = "running"
        for key in ("aborted", "interrupted", "final"):
            self.summary.pop(key, None)
        self.summary["resumed"] = self.summary.get("resumed", []) + [keep_trials]
        self._remove_temporaries()
        self._adopt_time_series(keep_trials)

    def _metrics_untidy(self, entries: int) -> bool:
        """Whether ``trials.jsonl`` has more lines than entries (a torn or repeated line)."""
        try:
            with open(self.metrics_path, "rb") as fh:
                data = fh.read()
        except FileNotFoundError:
            return False
        return data.count(b"\n") != entries or (bool(data) and not data.endswith(b"\n"))

    def add_trial(self, record, metrics: dict, committed=None) -> None:
        """Record one finished trial: its time series (if kept), its line, the summary.

        ``committed`` is the profile the memory holds after this trial
        (:class:`~lic_controller.memory.LearnedProfile`), whose counter and fingerprint the
        record keeps for ``lic run --resume``.
        """
        k = int(record.trial)
        if keeps_series(k, self.every, self.planned):
            self._write_trial_file(record)
            self.series.add(k)
            self._write_index()
        entry = dict(metrics)
        if committed is not None:
            entry["committed_trials"] = int(committed.trials)
            entry["profile_sha256"] = profile_fingerprint(committed.feedforward)
            self.summary["committed_trials"] = int(committed.trials)
        append_line(self.metrics_path, json.dumps(entry), "metrics")
        self._record(entry)
        self._write_summary()

    def note_lost(self, trials) -> None:
        """Trials whose learning is in the memory file but whose results were lost."""
        lost = sorted(set(self.summary.get("lost_trials", [])) | {int(k) for k in trials})
        self.summary["lost_trials"] = lost
        self._write_summary(force=True)

    def abort(self, trial: int, reason: str, kind: str = "fault") -> None:
        """A trial was stopped (bad signal, divergence): nothing of it was committed."""
        self.summary["status"] = "aborted"
        self.summary["aborted"] = {"trial": int(trial), "kind": kind, "reason": reason,
                                   "committed_trials": self.summary.get("committed_trials")}
        self._write_summary(force=True)

    def failed(self, trial: int, exc: OSError) -> None:
        """Writing the folder failed (a full disk, permissions): the summary says so if it
        still can be written (``aborted`` with ``kind = "write error"``)."""
        try:
            self.abort(trial, str(exc), "write error")
        except OSError:
            pass

    def interrupt(self, trial: int, signal_name: str) -> None:
        """The run was interrupted (SIGINT, SIGTERM) while trial ``trial`` ran; that trial was
        not committed. The folder stays as it is while running (``lic run --resume``)."""
        self.summary["status"] = "interrupted"
        self.summary["interrupted"] = {"trial": int(trial), "signal": signal_name,
                                       "committed_trials": self.summary.get("committed_trials")}
        self._write_summary(force=True)

    def consolidate(self, final_profile) -> Path:
        """One self-contained ``trials.h5`` (the kept trials, the reference and the final
        profile), then ``trials/`` removed and the summary written with every trial; the
        status is left as it is (:meth:`complete`)."""
        files = self._trial_files()
        grid = self.scenario.grid

        def fill(h5):
            _grid_attributes(h5, grid, CONSOLIDATED, self.every)
            self._fill_reference(h5)
            for k in sorted(files):
                with h5py.File(files[k], "r") as src:
                    # H5Ocopy: the trial's attributes and datasets as they are, copied in
                    # the library (4x faster than through numpy, _copy_group)
                    src.copy(src["/"], h5, name=trial_name(k))
            if final_profile is not None:
                h5.create_dataset("final_profile", data=final_profile)

        write_h5_atomic(self.h5_path, fill, "consolidated")
        for k in sorted(files):
            files[k].unlink()
            kill_point("finish.removed")
        shutil.rmtree(self.trial_dir, ignore_errors=True)
        self._write_summary(force=True)     # every trial in it, for the plots
        return self.dir

    def complete(self, wall_time_s: float) -> Path:
        """The summary's ``final`` and status ``complete`` (unless aborted): the last step."""
        if self.summary.get("status") == "running":
            self.summary["status"] = "complete"
        if self.first is not None:
            self.summary["final"] = self._final_entry(wall_time_s)
        self._write_summary(force=True)
        return self.dir

    def finish(self, result) -> Path:
        """:meth:`consolidate` and :meth:`complete` (no plots between) for ``result``."""
        self.consolidate(result.final_profile)
        return self.complete(result.wall_time_s)

    # -- the files ----------------------------------------------------------------------
    def _write_summary(self, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self._written_at < self.summary_interval_s:
            return
        write_json_atomic(self.dir / SUMMARY, self.summary, "summary")
        self._written_at = now

    def _record(self, entry: dict) -> None:
        """The trial's entry: in the summary's list (a short run), first / last, count."""
        k = entry["trial"]
        if "trials" in self.summary:
            trials = self.summary["trials"]
            if trials and trials[-1]["trial"] >= k:     # a replayed trial: keep the order
                trials[:] = [m for m in trials if m["trial"] != k]
                trials.append(entry)
                trials.sort(key=lambda m: m["trial"])
            else:
                trials.append(entry)
            self.summary["trials_recorded"] = len(trials)
        else:
            self.summary["trials_recorded"] = int(self.summary.get("trials_recorded", 0)) + 1
        if self.first is None or k <= self.first["trial"]:
            self.first = entry
        if self.last is None or k >= self.last["trial"]:
            self.last = entry

    def _final_entry(self, wall_time_s: float) -> dict:
        """The summary's ``final``: trials, last / first RMS impedance error (36), wall time."""
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = (np.array(self.last["rms_impedance_error"])
                     / np.array(self.first["rms_impedance_error"]))
        return {"trials": int(self.summary["trials_recorded"]),
                "rms_impedance_error_ratio": ratio.tolist(), "wall_time_s": wall_time_s}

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

        write_h5_atomic(self.trial_dir / f"{trial_name(record.trial)}.h5", fill, "series")

    def _fill_reference(self, h5) -> None:
        """``/reference``: ``time`` and ``X_d, Xdot_d, Xddot_d`` (N, 3) on the grid."""
        g = h5.create_group(REFERENCE)
        g.create_dataset("time", data=self.scenario.grid.times())
        for name, data in zip(("X_d", "Xdot_d", "Xddot_d"), self.reference):
            g.create_dataset(name, data=data)

    def _write_index(self) -> None:
        """``trials.h5`` while the run goes on: the reference and external links to the
        per-trial files (rewritten only when a kept trial is added: bounded)."""
        files = self._trial_files()
        self.series = set(files)
        grid = self.scenario.grid

        def fill(h5):
            _grid_attributes(h5, grid, INDEX, self.every)
            self._fill_reference(h5)
            for k in sorted(files):
                h5[trial_name(k)] = h5py.ExternalLink(f"{TRIAL_DIR}/{files[k].name}", "/")

        write_h5_atomic(self.h5_path, fill, "index")

    def _remove_temporaries(self) -> None:
        """The temporary files a killed writer left here and in ``trials/``."""
        for folder in (self.dir, self.trial_dir):
            if folder.is_dir():
                for p in folder.glob(TEMPORARY_PREFIX + "*"):
                    p.unlink(missing_ok=True)

    def _adopt_time_series(self, keep_trials: int) -> None:
        """On resume: ``trials/`` holds the kept trials' files again.

        If ``trials.h5`` is self-contained (the run had consolidated, perhaps killed while
        removing ``trials/``), it is the truth: its trials are split into ``trials/`` again
        (each file atomic; ``trials.h5`` is replaced by the index only after). Else
        ``trials/`` is the truth. Files of trials from ``keep_trials`` on are removed.
        """
        self.trial_dir.mkdir(exist_ok=True)
        if self.h5_path.exists() and self._is_consolidated():
            with h5py.File(self.h5_path, "r") as h5:
                for name in h5:
                    if not name.startswith("trial_") or not name[6:].isdigit():
                        continue
                    if int(name[6:]) < keep_trials:
                        write_h5_atomic(self.trial_dir / f"{name}.h5",
                                        lambda out, g=h5[name]: _copy_group(g, out))
        for k, p in self._trial_files().items():
            if k >= keep_trials:
                p.unlink()

    def _is_consolidated(self) -> bool:
        try:
            with h5py.File(self.h5_path, "r") as h5:
                layout = h5.attrs.get("layout")
                if layout is not None:
                    return str(layout) == CONSOLIDATED
                # a folder written before the layout attribute: groups, not links
                return any(isinstance(h5.get(name, getlink=True), h5py.HardLink)
                           for name in h5 if name.startswith("trial_"))
        except OSError as exc:
            raise ResultsError(f"{str(self.h5_path)!r} cannot be read ({exc}); move it aside "
                               f"to go on without the time series recorded so far") from None
