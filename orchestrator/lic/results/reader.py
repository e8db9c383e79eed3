"""Reading a results folder (see :mod:`lic.results`): its summary, its trials, its scenario.

The one way into a finished or running folder for whatever only reads it: the plots
(:mod:`lic.plots`, ``lic plot``), ``lic run --resume`` and the tests. Nothing here writes.
Besides the recorded signals: the reference ``X_d`` (:func:`read_reference`) and the
learned profile the run ended with (:func:`read_final_profile`).
"""
from __future__ import annotations

import json
from pathlib import Path

import h5py

from ..scenario import Scenario, scenario_from_dict
from .layout import SUMMARY, TIME_SERIES, ResultsError, trial_name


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


def recorded_trials(summary: dict) -> list[int]:
    """The indices of the trials a summary records, in order."""
    return [t["trial"] for t in summary["trials"]]


def read_scenario(summary: dict) -> Scenario:
    """The scenario a summary was run with."""
    return scenario_from_dict(summary["scenario"])


def read_trial(out_dir, trial: int) -> dict:
    """The time series of one trial as a dict of arrays."""
    with h5py.File(Path(out_dir) / TIME_SERIES, "r") as h5:
        g = h5[trial_name(trial)]
        return {name: g[name][()] for name in g}


def read_reference(out_dir, summary: dict | None = None):
    """The reference ``X_d`` of a run on its sample grid ``t_j = j h``, shape ``(N, n)``
    [m, rad].

    The plots read ``X_d`` only through this function, wherever the folder keeps it; a folder
    that does not hold it gets it from its scenario (``summary.json``) through the same
    reference the controller core follows (``lic_controller.reference.ReferenceTrajectory``,
    the scenario's ``[trajectory]``).

    Parameters
    ----------
    out_dir : path
        The results folder.
    summary : dict, optional
        Its summary, if already read (:func:`read_summary`).
    """
    from ..metrics import reference_on_grid

    summary = read_summary(out_dir) if summary is None else summary
    return reference_on_grid(read_scenario(summary))[0]


def read_final_profile(out_dir):
    """The learned feedforward after the run's last trial (``m`` (14) the next trial would
    start from), shape ``(N, n)`` [N, N m]; ``None`` while the run goes on (the profile is
    written when the run finishes) or when the folder holds none."""
    path = Path(out_dir) / TIME_SERIES
    try:
        with h5py.File(path, "r") as h5:
            return h5["final_profile"][()] if "final_profile" in h5 else None
    except FileNotFoundError:
        return None
