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
from .layout import METRICS, REFERENCE, SUMMARY, TIME_SERIES, ResultsError, trial_name


def read_summary(out_dir) -> dict:
    """``summary.json`` of a results folder; :class:`ResultsError` if missing or unreadable.

    Its ``trials`` are every recorded trial's measures, read from ``trials.jsonl``
    (:func:`read_metrics`), which has every trial as soon as it is recorded (the file's own
    list is rewritten at a bounded rate, and only in a run of at most
    :data:`~lic.results.layout.SUMMARY_TRIALS_MAX` trials).
    """
    path = Path(out_dir) / SUMMARY
    try:
        with open(path, encoding="utf-8") as fh:
            summary = json.load(fh)
    except FileNotFoundError:
        raise ResultsError(f"{str(out_dir)!r} is not a results folder (no {SUMMARY})") from None
    except (OSError, ValueError, RecursionError) as exc:
        raise ResultsError(f"{str(path)!r} cannot be read ({exc})") from None
    if not isinstance(summary, dict):
        raise ResultsError(f"{str(path)!r} is not a run's summary (a JSON object)")
    if (Path(out_dir) / METRICS).exists():
        summary["trials"] = read_metrics(out_dir)
    return summary


def read_metrics(out_dir) -> list[dict]:
    """Every recorded trial's measures from ``trials.jsonl``, in trial order.

    A torn last line (a power loss while it was appended) is skipped; a trial recorded twice
    (replayed after a crash) counts once, the later line.
    """
    path = Path(out_dir) / METRICS
    try:
        with open(path, "rb") as fh:
            lines = fh.read().split(b"\n")
    except FileNotFoundError:
        return []
    except OSError as exc:
        raise ResultsError(f"{str(path)!r} cannot be read ({exc.strerror})") from None
    by_trial = {}
    for number, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            entry = json.loads(line)
            trial = entry["trial"]
            if isinstance(trial, bool) or not isinstance(trial, int) or trial < 0:
                raise TypeError("trial is not an index")
        except (ValueError, KeyError, TypeError, RecursionError) as exc:
            if number >= len(lines) - 1:     # the last line: torn by a crash
                break
            raise ResultsError(f"{str(path)!r} line {number} is not a trial's record "
                               f"({type(exc).__name__}: {exc})") from None
        by_trial[trial] = entry
    return [by_trial[k] for k in sorted(by_trial)]


def recorded_trials(summary: dict) -> list[int]:
    """The indices of the trials a summary records, in order."""
    return [t["trial"] for t in summary["trials"]]


def read_scenario(summary: dict) -> Scenario:
    """The scenario a summary was run with."""
    return scenario_from_dict(summary["scenario"])


def series_trials(out_dir) -> list[int]:
    """The trials whose full time series ``trials.h5`` holds (:func:`read_trial`), in order
    (a long run keeps only some, :func:`lic.results.layout.keeps_series`)."""
    with h5py.File(Path(out_dir) / TIME_SERIES, "r") as h5:
        return sorted(int(name.split("_", 1)[1]) for name in h5
                      if name.startswith("trial_") and name.split("_", 1)[1].isdigit())


def read_reference(out_dir, summary: dict | None = None):
    """The reference ``X_d`` of a run on its sample grid ``t_j = j h``, shape ``(N, n)``
    [m, rad].

    The plots read ``X_d`` only through this function: from ``trials.h5``'s ``/reference``
    (:func:`read_reference_series` has its rates too), or, for a folder written before the
    reference was stored, from its scenario (``summary.json``) through the reference the
    controller core follows (``lic_controller.reference.ReferenceTrajectory``).

    Parameters
    ----------
    out_dir : path
        The results folder.
    summary : dict, optional
        Its summary, if already read (:func:`read_summary`).
    """
    try:
        with h5py.File(Path(out_dir) / TIME_SERIES, "r") as h5:
            if REFERENCE in h5:
                return h5[REFERENCE]["X_d"][()]
    except FileNotFoundError:
        pass
    from ..metrics import reference_on_grid

    summary = read_summary(out_dir) if summary is None else summary
    return reference_on_grid(read_scenario(summary))[0]


def read_reference_series(out_dir) -> dict:
    """The reference of the run on its sample grid: ``time`` (N,), ``X_d``, ``Xdot_d``,
    ``Xddot_d`` (N, 3) [m, rad and their rates], as in ``trials.h5``'s ``/reference``."""
    with h5py.File(Path(out_dir) / TIME_SERIES, "r") as h5:
        g = h5[REFERENCE]
        return {name: g[name][()] for name in g}


def read_trial(out_dir, trial: int) -> dict:
    """The time series of one trial as a dict of arrays, with the reference ``X_d``."""
    with h5py.File(Path(out_dir) / TIME_SERIES, "r") as h5:
        g = h5[trial_name(trial)]
        out = {name: g[name][()] for name in g}
        if REFERENCE in h5 and "X_d" not in out:
            out["X_d"] = h5[REFERENCE]["X_d"][()]
        return out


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
