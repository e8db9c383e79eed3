"""The results folder of a learning run: its layout, how it is written, read and resumed.

* ``summary.json`` -- scenario, grid and per-trial measures; rewritten atomically after
  every trial, so it always describes the trials that finished. It also says which memory
  file the run learned into and how many trials that file had committed when the run
  started (``memory_trials_at_start``), so that ``lic run --resume`` knows where to go on;
  ``status`` is ``"running"``, ``"complete"`` or ``"aborted"`` (``aborted`` says why);
* ``trials.h5`` -- HDF5 (h5py): a group ``trial_000`` ... per trial with datasets ``time``
  (N,), ``X, Xdot, Xddot, F, T, m, z, w`` (N, n) (``w`` is the impedance error (36)), and
  ``final_profile`` (N, n), the learned feedforward. While the run goes on, each trial is its
  own file ``trials/trial_007.h5`` (written to a temporary name, fsynced and renamed) and
  ``trials.h5`` is a small index of HDF5 external links to them, itself replaced atomically:
  a run killed at any moment leaves every finished trial readable. At the end the trials are
  copied into one self-contained ``trials.h5`` (again atomically) and ``trials/`` is removed;
* ``*.png`` -- the plots of :mod:`lic.plots`, drawn from the folder (through
  :mod:`lic.results.reader`) by whoever wrote it (:mod:`lic.experiment`).

The order after each trial is: the controller commits the trial to its memory file (inside
the last ``doStep``), then the trial's HDF5 file, then ``summary.json``. A crash can
therefore leave the memory file one trial ahead of the summary, never behind; resume trusts
the memory file's ``trials`` counter (:func:`resume_point`).

Modules
-------
* :mod:`~lic.results.layout` -- the names in the folder and :class:`ResultsError`;
* :mod:`~lic.results.atomic` -- files that appear whole or not at all (temporary name,
  fsync, rename), used for every file here and for the sweep table;
* :mod:`~lic.results.writer` -- :class:`ResultsWriter`, trial by trial (start or go on,
  record a trial, abort, finish);
* :mod:`~lic.results.reader` -- :func:`read_summary`, :func:`read_trial` and the scenario of
  a folder: all that the plots (and ``lic plot``) read;
* :mod:`~lic.results.resume` -- :func:`resume_point`, where a killed run goes on.
"""
from .atomic import write_atomic, write_h5_atomic, write_json_atomic
from .layout import SUMMARY, TIME_SERIES, TRIAL_DIR, ResultsError, trial_name
from .reader import read_scenario, read_summary, read_trial, recorded_trials
from .resume import resume_point
from .writer import ResultsWriter

__all__ = ["SUMMARY", "TIME_SERIES", "TRIAL_DIR", "ResultsError", "ResultsWriter",
           "read_scenario", "read_summary", "read_trial", "recorded_trials", "resume_point",
           "trial_name", "write_atomic", "write_h5_atomic", "write_json_atomic"]
