"""Where a killed (or stopped) run goes on: its summary against its memory file's counter.

The controller commits a trial to its memory file before the results folder records it
(see :mod:`lic.results`), so the memory file's ``trials`` counter says which trials are
learned; the summary says which are recorded. :func:`lic.experiment.resume_run` acts on it.
"""
from __future__ import annotations

from .layout import ResultsError


def resume_point(summary: dict, memory_trials: int) -> dict:
    """Where a run goes on, from its summary and its memory file's ``trials`` counter.

    Returns ``{"next_trial", "recorded", "lost", "dropped"}``: the index of the first trial
    to run, the trials whose results are kept, the trials whose learning is committed but
    whose results were lost (the run was killed between the memory commit and the summary),
    and the entries the memory file does not confirm (dropped).
    """
    start = int(summary.get("memory_trials_at_start", 0))
    committed = int(memory_trials) - start
    if committed < 0:
        raise ResultsError(f"the memory file has {memory_trials} trials, fewer than the "
                           f"{start} it had when this run started: it is not this run's memory")
    recorded = sorted(m["trial"] for m in summary.get("trials", []) if m["trial"] < committed)
    dropped = sorted(m["trial"] for m in summary.get("trials", []) if m["trial"] >= committed)
    lost = sorted(set(range(committed)) - set(recorded))
    return {"next_trial": committed, "recorded": recorded, "lost": lost, "dropped": dropped}
