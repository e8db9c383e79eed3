"""The names in a results folder (see :mod:`lic.results`) and the error of a bad folder."""
from __future__ import annotations

SUMMARY = "summary.json"
"""Scenario, grid, per-trial measures and the run's status."""

TIME_SERIES = "trials.h5"
"""Every trial's time series (and the final learned profile)."""

TRIAL_DIR = "trials"
"""One HDF5 file per finished trial while the run goes on (``trials.h5`` links to them)."""


class ResultsError(RuntimeError):
    """A results folder cannot be written or resumed (exists already, not a run, ...)."""


def trial_name(trial: int) -> str:
    """The HDF5 group (and per-trial file stem) of trial ``trial``: ``trial_007``."""
    return f"trial_{trial:03d}"
