"""Reading a results folder (see :mod:`lic.results`): its summary, its trials, its scenario.

The one way into a finished or running folder for whatever only reads it: the plots
(:mod:`lic.plots`), ``lic run --resume`` and the tests. Nothing here writes.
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
