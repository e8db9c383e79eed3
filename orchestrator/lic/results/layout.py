"""The names in a results folder (see :mod:`lic.results`), which trials keep their time
series, and the error of a bad folder."""
from __future__ import annotations

import math

SUMMARY = "summary.json"
"""Scenario, run description, status, counters (and every trial's measures in a run of at
most :data:`SUMMARY_TRIALS_MAX` trials)."""

METRICS = "trials.jsonl"
"""Every recorded trial's measures, one JSON object a line, appended as trials finish."""

TIME_SERIES = "trials.h5"
"""The time series of the kept trials (:func:`keeps_series`), the reference ``X_d`` and the
final learned profile."""

TRIAL_DIR = "trials"
"""One HDF5 file per kept trial while the run goes on (``trials.h5`` links to them)."""

LOCK = ".lock"
"""The results folder's lock (:mod:`lic.results.lock`); removed when released."""

SUMMARY_TRIALS_MAX = 1000
"""A run of at most this many planned trials lists every trial's measures in
``summary.json`` too (``trials``); a longer one only in :data:`METRICS`."""

SUMMARY_INTERVAL_S = 1.0
"""While trials finish, ``summary.json`` is rewritten at most this often [s] (:data:`METRICS`
has every trial at once); it is always rewritten at the start, on an abort, an interrupt and
at the end."""

SERIES_TARGET = 100
"""By default a run keeps the time series of about this many evenly spaced trials
(:func:`default_series_every`), besides the first, the last and the 1-2-5 trials."""


class ResultsError(RuntimeError):
    """A results folder cannot be written or resumed (exists already, not a run, ...)."""


def trial_name(trial: int) -> str:
    """The HDF5 group (and per-trial file stem) of trial ``trial``: ``trial_007``."""
    return f"trial_{trial:03d}"


def default_series_every(planned_trials: int) -> int:
    """``K`` of :func:`keeps_series` by default: 1 (every trial) up to
    :data:`SERIES_TARGET` trials, else ``ceil(planned / SERIES_TARGET)``."""
    return max(1, math.ceil(int(planned_trials) / SERIES_TARGET))


def keeps_series(trial: int, every: int, planned_trials: int) -> bool:
    """Whether trial ``trial`` keeps its full time series in ``trials.h5``.

    Kept: every ``every``-th trial (``0, K, 2K, ...``, so the first), the last planned one,
    and the 1-2-5 trials ``1, 2, 5, 10, 20, 50, 100, ...`` (the learning transient on a log
    scale). Every other trial keeps only its measures (:data:`METRICS`). At most
    ``planned / K + 3 log10(planned) + 2`` trials are kept.
    """
    if trial % every == 0 or trial == planned_trials - 1:
        return True
    if trial <= 0:
        return False
    digits = str(trial)
    return digits[0] in "125" and set(digits[1:]) <= {"0"}


REFERENCE = "reference"
"""The group of ``trials.h5`` that holds the reference on the grid (``time``, ``X_d``,
``Xdot_d``, ``Xddot_d``), written once per run."""
