"""The results folder of a learning run: its layout, how it is written, read and resumed.

* ``summary.json`` -- scenario, run description, status and counters, rewritten atomically
  at the start, at most every :data:`~lic.results.layout.SUMMARY_INTERVAL_S` while trials
  finish, and at the end; in a run of at most
  :data:`~lic.results.layout.SUMMARY_TRIALS_MAX` planned trials also every trial's measures
  (``trials``). It says which memory file the run learned into and how many trials that
  file had committed when the run started (``memory_trials_at_start``); ``status`` is
  ``"running"``, ``"complete"``, ``"aborted"`` (``aborted`` says why) or ``"interrupted"``;
* ``trials.jsonl`` -- every recorded trial's measures, one JSON line each, appended (and
  fsynced) as the trial is recorded, with the memory's ``committed_trials`` and the
  fingerprint of the profile it held after the trial (``profile_sha256``);
* ``trials.h5`` -- HDF5 (h5py): the reference on the grid (``/reference``: ``time``,
  ``X_d``, ``Xdot_d``, ``Xddot_d``), a group ``trial_000`` ... per kept trial
  (:func:`~lic.results.layout.keeps_series`: every trial up to 100 trials; the first, the
  last, every K-th and the 1-2-5 trials of a longer run) with datasets ``time`` (N,),
  ``X, Xdot, Xddot, F, T, m, z, w`` (N, n) (``w`` is the impedance error (36)), and
  ``final_profile`` (N, n), the learned feedforward. While the run goes on, each kept trial
  is its own file ``trials/trial_007.h5`` (atomic) and ``trials.h5`` is a small index of
  HDF5 external links to them (atomic); at the end the trials are copied into one
  self-contained ``trials.h5`` (atomic) and ``trials/`` is removed;
* ``.lock`` -- the folder's lock while a process writes it (:mod:`~lic.results.lock`);
* ``*.png`` -- the plots of :mod:`lic.plots`, drawn from the folder (through
  :mod:`lic.results.reader`) by whoever wrote it (:mod:`lic.experiment`).

The order after each trial is: the controller commits the trial to its memory file (inside
the last ``doStep``), then the trial's time series (if kept), its line in ``trials.jsonl``,
then (at the bounded rate) ``summary.json``. A crash can therefore leave the memory file one
trial ahead of the records, never behind; resume trusts the memory file's ``trials``
counter (:func:`resume_point`) and replays a trial whose record was lost. At the end:
``trials.h5`` consolidated, ``trials/`` removed, the plots, and only then the summary's
status ``complete``.

Modules
-------
* :mod:`~lic.results.layout` -- the names in the folder, which trials keep their time
  series, and :class:`ResultsError`;
* :mod:`~lic.results.atomic` -- files that appear whole or not at all (temporary name,
  fsync, rename) and appended lines, used for every file here and for the sweep table;
* :mod:`~lic.results.lock` -- the folder's lock (one writer at a time);
* :mod:`~lic.results.writer` -- :class:`ResultsWriter`, trial by trial (start or go on,
  record a trial, abort, interrupt, consolidate, complete);
* :mod:`~lic.results.reader` -- :func:`read_summary`, :func:`read_metrics`,
  :func:`read_trial`, :func:`read_reference`, :func:`series_trials` and the scenario of a
  folder: all that the plots (and ``lic plot``) read;
* :mod:`~lic.results.resume` -- :func:`check_summary`, :func:`resume_point` (where a killed
  run goes on) and :func:`memory_mismatches` (whether its memory file is still its own).
"""
from .atomic import append_line, write_atomic, write_h5_atomic, write_json_atomic
from .layout import (LOCK, METRICS, SUMMARY, TIME_SERIES, TRIAL_DIR, ResultsError,
                     default_series_every, keeps_series, trial_name)
from .lock import ResultsLock, lock_results
from .reader import (read_final_profile, read_metrics, read_reference, read_reference_series,
                     read_scenario, read_summary, read_trial,
                     recorded_trials, series_trials)
from .resume import check_summary, gains_differences, memory_mismatches, resume_point
from .writer import ResultsWriter, profile_fingerprint

__all__ = ["LOCK", "METRICS", "SUMMARY", "TIME_SERIES", "TRIAL_DIR", "ResultsError",
           "ResultsLock", "ResultsWriter", "append_line", "check_summary",
           "default_series_every", "gains_differences", "keeps_series", "lock_results",
           "memory_mismatches", "profile_fingerprint", "read_final_profile", "read_metrics",
           "read_reference", "read_reference_series",
           "read_scenario", "read_summary", "read_trial", "recorded_trials", "resume_point",
           "series_trials", "trial_name", "write_atomic", "write_h5_atomic",
           "write_json_atomic"]
