"""Where a killed (or stopped) run goes on, and whether its memory file is still its own.

The controller commits a trial to its memory file before the results folder records it
(see :mod:`lic.results`), so the memory file's ``trials`` counter says which trials are
learned; ``trials.jsonl`` says which are recorded, and each record keeps the fingerprint of
the profile the memory held after it. :func:`check_summary` refuses a summary that is not a
run's; :func:`resume_point` says where the run goes on; :func:`memory_mismatches` lists what
differs between the memory file and the run (its gains, counters, content).
:func:`lic.experiment.resume_run` acts on them.
"""
from __future__ import annotations

from lic_controller.memory import gains_differences as differences

from .layout import SUMMARY, ResultsError
from .writer import profile_fingerprint, scenario_fingerprint

_COUNTS = ("planned_trials", "memory_trials_at_start", "series_every")


COUNT_MAX = 2**63 - 1
"""The largest count a summary may hold (a 64-bit integer: HDF5 attributes, TOML)."""


def _count(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and 0 <= value <= COUNT_MAX


def check_summary(summary, where: str = SUMMARY) -> dict:
    """``summary`` if it is a run's summary, else :class:`ResultsError` naming what is wrong.

    Checks the types of what resuming reads: ``scenario`` (a table), ``engine``,
    ``memory_file``, the counts, ``status`` and every ``trials`` entry (an object with a
    trial index). The scenario's values are checked when it is loaded.
    """
    def bad(what: str):
        return ResultsError(f"{where} is not a run's summary: {what}")

    if not isinstance(summary, dict):
        raise bad(f"a JSON {type(summary).__name__}, not an object")
    if not isinstance(summary.get("scenario"), dict):
        raise bad("'scenario' is missing or not an object")
    for key in ("engine", "memory_file", "status"):
        if key in summary and not isinstance(summary[key], str):
            raise bad(f"{key!r} = {summary[key]!r} is not text")
    for key in _COUNTS:
        if key in summary and not _count(summary[key]):
            raise bad(f"{key!r} = {summary[key]!r} is not a count in [0, 2**63 - 1]")
    if summary.get("series_every", 1) == 0:
        raise bad("'series_every' = 0 is not a count >= 1")
    controller = summary["scenario"].get("controller")
    axes = controller.get("axes", 3) if isinstance(controller, dict) else 3
    if not _count(axes) or axes == 0:
        raise bad(f"its scenario's 'controller.axes' = {axes!r} is not a count >= 1")
    trials = summary.get("trials", [])
    if not isinstance(trials, list):
        raise bad("'trials' is not a list")
    for i, entry in enumerate(trials):
        if not isinstance(entry, dict) or not _count(entry.get("trial")):
            raise bad(f"trials[{i}] is not a trial's record (an object with a 'trial' index)")
        rms = entry.get("rms_impedance_error")
        if not (isinstance(rms, list) and len(rms) == axes
                and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in rms)):
            raise bad(f"trials[{i}] has no 'rms_impedance_error' of {axes} numbers (one per axis)")
    for key in ("resumed", "lost_trials", "warnings"):
        if key in summary and not isinstance(summary[key], list):
            raise bad(f"{key!r} is not a list")
    return summary


def resume_point(summary: dict, memory_trials: int) -> dict:
    """Where a run goes on, from its summary and its memory file's ``trials`` counter.

    Returns ``{"next_trial", "recorded", "lost", "dropped"}``: the index of the first trial
    to run, the trials whose results are kept, the trials whose learning is committed but
    whose results were lost (the run was killed between the memory commit and its record),
    and the entries the memory file does not confirm (dropped).
    """
    start = int(summary.get("memory_trials_at_start", 0))
    committed = int(memory_trials) - start
    if committed < 0:
        raise ResultsError(f"the memory file has {memory_trials} trials, fewer than the "
                           f"{start} it had when this run started: it is not this run's memory")
    trials = summary.get("trials", [])
    recorded = sorted(m["trial"] for m in trials if m["trial"] < committed)
    dropped = sorted(m["trial"] for m in trials if m["trial"] >= committed)
    lost = sorted(set(range(committed)) - set(recorded))
    return {"next_trial": committed, "recorded": recorded, "lost": lost, "dropped": dropped}


def gains_differences(recorded: dict, expected: dict) -> list[str]:
    """What a profile's recorded learning settings (``LearnedProfile.gains``: the gains, and
    the Q-filter when it is on) say against the run's, one sentence per key
    (:func:`lic_controller.memory.gains_differences`, the controller's own comparison); a
    profile that records nothing cannot differ."""
    if not recorded:
        return []
    return differences(recorded, expected, "the memory file records", "the run")


def memory_mismatches(summary: dict, expected_gains: dict, profile, point: dict,
                      backup=None) -> list[str]:
    """What says that ``profile`` (the memory file now) is not the memory this run learned.

    Parameters
    ----------
    summary : dict
        The run's summary (:func:`check_summary`), with every recorded trial.
    expected_gains : dict
        The run's learning settings as the controller records them
        (:func:`lic_controller.memory.gains_record` of the scenario's gains).
    profile : LearnedProfile or None
        The memory file's profile (``None``: there is none).
    point : dict
        :func:`resume_point` of the summary and the profile's counter.
    backup : LearnedProfile, optional
        ``FILE.bak``, the profile before the last commit.

    Returns
    -------
    list of str
        One line per difference: the learning settings (:func:`gains_differences`), the
        counters (more trials than the run planned; recorded trials the memory does not
        have), the fingerprint of the profile after the last recorded trial, an edited
        scenario. Empty when the memory file is the run's.
    """
    out = []
    planned = int(summary.get("planned_trials", 0))
    start = int(summary.get("memory_trials_at_start", 0))
    if "scenario_sha256" in summary and \
            summary["scenario_sha256"] != scenario_fingerprint(summary["scenario"]):
        out.append("the scenario in summary.json was changed after the run started")
    if profile is None:
        return out
    out.extend(gains_differences(profile.gains, expected_gains))
    if point["next_trial"] > planned:
        out.append(f"the memory file has {profile.trials} trials: {point['next_trial']} since "
                   f"this run started at {start}, more than the {planned} it planned")
    if point["dropped"]:
        out.append(f"trial(s) {_short(point['dropped'])} are recorded but not in the memory "
                   f"file ({profile.trials} trials): it is older than the run")
    by_trial = {m["trial"]: m for m in summary.get("trials", [])}
    last = point["next_trial"] - 1
    if last in by_trial and "profile_sha256" in by_trial[last]:
        if by_trial[last]["profile_sha256"] != profile_fingerprint(profile.feedforward):
            out.append(f"its profile is not the one this run committed after trial {last}")
    elif last - 1 in by_trial and "profile_sha256" in by_trial[last - 1] and backup is not None \
            and backup.trials == profile.trials - 1:
        if by_trial[last - 1]["profile_sha256"] != profile_fingerprint(backup.feedforward):
            out.append(f"its previous version (.bak) is not the profile this run committed "
                       f"after trial {last - 1}")
    return out


def _short(trials: list) -> str:
    return str(trials) if len(trials) <= 6 else f"[{trials[0]}, ..., {trials[-1]}]"
