"""The outcome columns of one run: convergence, growth and divergence of its RMS impedance
error (36), or the error that stopped it.

:func:`run_outcome` reads the per-trial RMS of a run, :func:`error_row` is the row of a run
whose task failed; :data:`FINISHED` are the statuses a resumed sweep does not run again.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .plan import PlannedRun

JOINT_NAMES = ("z1", "theta2", "theta3")
"""Column suffixes of the per-joint outcome columns, in the order of ``X``."""

FINISHED = ("ok", "diverged")
"""Statuses of runs a resumed sweep skips (a rerun gives the same answer). Runs with
status ``"error"`` (invalid parameters, crashed worker, ...) are tried again."""

DEFAULT_DIVERGENCE_BOUND = 1.0e6
"""RMS impedance error (36) [N, N m] above which a run counts as diverged."""

CONVERGED_FRACTION = 0.1
"""A joint has converged at the first trial whose RMS impedance error is below this
fraction of trial 0's."""


def run_outcome(rms: np.ndarray, bound: float = DEFAULT_DIVERGENCE_BOUND) -> dict:
    """The outcome columns of a run from its RMS impedance errors.

    Parameters
    ----------
    rms : ndarray, shape (K, 3)
        RMS impedance error (36) of every trial run and joint [N, N m].
    bound : float
        Divergence bound [N, N m].

    Returns
    -------
    dict
        ``trials_run``; per joint ``j`` in :data:`JOINT_NAMES`: ``rms_first_j`` (trial 0),
        ``rms_last_j`` (last trial run), ``converged_trial_j`` (first trial with RMS below
        :data:`CONVERGED_FRACTION` of trial 0's, -1 if none), ``max_growth_j`` (largest
        ``rms_k / rms_0`` over trials ``k >= 1``; below 1: never grew; NaN for one trial);
        ``diverged`` (a non-finite RMS, or one above ``bound``).
    """
    rms = np.asarray(rms, dtype=float).reshape(-1, 3)
    row: dict = {"trials_run": int(rms.shape[0])}
    for j, joint in enumerate(JOINT_NAMES):
        col = rms[:, j]
        first = float(col[0]) if col.size else math.nan
        row[f"rms_first_{joint}"] = first
        row[f"rms_last_{joint}"] = float(col[-1]) if col.size else math.nan
        below = np.nonzero(col < CONVERGED_FRACTION * first)[0] if col.size else []
        row[f"converged_trial_{joint}"] = int(below[0]) if len(below) else -1
        with np.errstate(divide="ignore", invalid="ignore"):
            row[f"max_growth_{joint}"] = float(np.max(col[1:] / first)) if col.size > 1 else math.nan
    row["diverged"] = bool(rms.size and (not np.all(np.isfinite(rms)) or np.any(rms > bound)))
    return row


def one_line(text: str, limit: int = 1000) -> str:
    """An error message as one line for the table's ``error`` column (at most ``limit``)."""
    return " | ".join(line.strip() for line in text.splitlines() if line.strip())[:limit]


def error_row(run: PlannedRun, message: str) -> dict:
    """The row of a run whose task failed outside :func:`execute_run` (e.g. a killed worker)."""
    row = {"run_id": run.run_id, "index": run.index, "status": "error", "error": message,
           "worker": ""}
    row.update(run_outcome(np.zeros((0, 3))))
    row["wall_time_s"] = math.nan
    return row
