"""Repeated trials of a scenario: the Python API behind ``lic run``.

>>> from lic.scenario import default_scenario
>>> from lic.experiment import run_scenario
>>> result = run_scenario(default_scenario(), trials=3)          # doctest: +SKIP
>>> result.metrics[-1]["rms_impedance_error"]                   # doctest: +SKIP
"""
from __future__ import annotations

from dataclasses import dataclass, field
import os
from pathlib import Path
import time

import numpy as np

from .build import build_fmus
from .metrics import reference_on_grid, trial_metrics
from .scenario import Scenario, scenario_from_dict

ENGINES = ("fmu", "in-process")


@dataclass
class ExperimentResult:
    """What a learning run produced.

    Attributes
    ----------
    scenario : Scenario
    records : list of TrialRecord
        Time series of every trial (``keep_records=True``), else empty.
    metrics : list of dict
        Per-trial measures (see :func:`lic.metrics.trial_metrics`).
    final_profile : ndarray, shape (N, 3)
        The learned feedforward after the last trial.
    engine : str
    wall_time_s : float
    """

    scenario: Scenario
    records: list
    metrics: list
    final_profile: np.ndarray
    engine: str
    wall_time_s: float
    out_dir: Path | None = None
    extra: dict = field(default_factory=dict)
    failure: dict | None = None
    """``{"trial", "kind", "reason"}`` if a trial was stopped (``kind``: ``"diverged"`` or
    ``"fault"``); that trial and the ones after it did not run, the learned profile is the
    last committed one."""

    def rms_impedance_error(self) -> np.ndarray:
        """RMS impedance error (36) per trial and joint, shape (trials, 3)."""
        return np.array([m["rms_impedance_error"] for m in self.metrics])


def run_scenario(scenario: Scenario, *, trials: int | None = None, engine: str = "fmu",
                 build_dir: str | os.PathLike = "build", out_dir: str | os.PathLike | None = None,
                 progress: bool = False, keep_records: bool = True, learning_schedule=None,
                 memory_file: str = "", controller_name: str | None = None,
                 on_trial=None, fresh: bool = False, first_trial: int = 0,
                 resume: bool = False, overwrite: bool = True) -> ExperimentResult:
    """Run a scenario's repeated trials.

    Parameters
    ----------
    scenario : Scenario
        What to run (:func:`lic.scenario.load_scenario`).
    trials : int, optional
        Number of trials (default: ``scenario.trials``).
    engine : {"fmu", "in-process"}
        ``"fmu"``: the two FMUs through fmpy (:class:`lic.master.CoSimulation`);
        ``"in-process"``: the same cores without FMI (:mod:`lic.reference_run`).
    build_dir : path
        Where the FMUs are built (rebuilt only when their sources changed).
    out_dir : path, optional
        Write the results folder there (:class:`lic.results.ResultsWriter`).
    progress : bool
        Show a progress bar over trials.
    keep_records : bool
        Keep every trial's time series in the result (they are written to ``out_dir``
        as they finish either way).
    learning_schedule : sequence of bool, optional
        Learning on/off per trial (default: the scenario's setting).
    memory_file : str
        Controller memory file ("" for none). It is checked (and locked) before the first
        trial: a corrupted or mismatched file raises :class:`MemoryFileError` and is left alone.
    controller_name : str, optional
        Instance name of the controller (its memory key); default: unique per run.
    on_trial : callable, optional
        Called as ``on_trial(record, metrics)`` after every trial.
    fresh : bool
        Start from ``m_0 = 0``: move ``memory_file`` aside first (``FILE.<date>-<time>.bak``).
    first_trial : int
        Index of the first trial to run (resume: the trials before it are committed).
    resume : bool
        Go on with the run in ``out_dir`` (see :func:`resume_run`).
    overwrite : bool
        Replace a run already in ``out_dir`` (``False``: refuse with ``ResultsError``).

    A trial stopped by a bad signal or by the divergence bound is not committed: the run
    stops there and ``result.failure`` says why (``summary.json``: ``status = "aborted"``).
    """
    from lic_controller.controller import DivergenceError, SignalError
    from lic_controller.memory import MemoryStore, default_store

    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {ENGINES}, got {engine!r}")
    trials = scenario.trials if trials is None else int(trials)
    heights = scenario.with_overrides({"trial": {"trials": trials}}).contact_heights()
    reference = reference_on_grid(scenario)
    name = controller_name or f"controller-{os.getpid()}-{time.monotonic_ns()}"
    store = default_store if engine == "fmu" else MemoryStore()
    writer = bar = None
    records, metrics = [], []
    failure = None
    start = time.perf_counter()

    def learning_of(k):
        return scenario.learning if learning_schedule is None else bool(learning_schedule[k])

    try:
        if fresh:
            store.start_fresh(name, memory_file)
        # check (and lock) the memory file here, so that a bad file is refused with a plain
        # MemoryFileError before any FMU starts; the FMU instance finds this profile by name
        profile = store.load(name, scenario.grid, scenario.target.n, scenario.gains, memory_file)
        if out_dir is not None:
            from .results import ResultsWriter
            writer = ResultsWriter(out_dir, scenario, engine, memory_file=memory_file,
                                   memory_trials_at_start=profile.trials - first_trial,
                                   planned_trials=trials, resume=resume, keep_trials=first_trial,
                                   overwrite=overwrite)
            if resume:
                metrics.extend(writer.summary["trials"])
        if progress:
            from tqdm import tqdm
            bar = tqdm(total=trials, initial=first_trial, unit="trial", desc=scenario.name,
                       leave=False)

        def finish(rec, saturated):
            m = trial_metrics(scenario, rec, reference)
            m["saturated_samples"] = int(saturated)
            metrics.append(m)
            if keep_records:
                records.append(rec)
            if writer is not None:
                committed = store.peek(name)
                writer.add_trial(rec, m, committed.trials if committed is not None else None)
            if on_trial is not None:
                on_trial(rec, m)
            if bar is not None:
                bar.update(1)
                bar.set_postfix(rms_w_z=f"{m['rms_impedance_error'][0]:.3g}")

        def failed(k, exc):
            text = str(exc)
            kind = "diverged" if isinstance(exc, DivergenceError) or "diverged at sample" in text \
                else "fault"
            return {"trial": int(k), "kind": kind, "reason": text}

        if engine == "fmu":
            from .master import CoSimulation, CoSimulationError
            paths = build_fmus(build_dir)
            with CoSimulation(paths["controller"], paths["plant"], controller_name=name,
                              algorithm=scenario.master, memory_file=memory_file) as cosim:
                # the controller's error messages (bad signal, divergence) reach the logger
                cosim.controller.slave.setDebugLogging(True, [])
                for k in range(first_trial, trials):
                    try:
                        rec = cosim.run_trial(scenario, k, heights[k], learning=learning_of(k))
                    except CoSimulationError as exc:
                        failure = failed(k, exc)
                        break
                    finish(rec, cosim.controller.get_integer("saturated_samples"))
                    del cosim.logger.messages[:-20]
        else:
            from .reference_run import make_controller, run_trial_in_process
            controller = None
            for k in range(first_trial, trials):
                if controller is None:
                    controller = make_controller(scenario, store=store, key=name,
                                                 memory_file=memory_file, learning=learning_of(k))
                else:
                    controller.learning = learning_of(k)
                    controller.next_trial()
                try:
                    rec = run_trial_in_process(scenario, controller, k, heights[k])
                except SignalError as exc:
                    failure = failed(k, exc)
                    break
                finish(rec, controller.saturated_samples)
        committed = store.peek(name) or profile
    finally:
        if bar is not None:
            bar.close()
        if engine == "fmu":
            store.forget(name)      # the instance is gone; release the memory file's lock
        else:
            store.release(name)
    result = ExperimentResult(scenario, records, metrics, committed.feedforward.copy(), engine,
                              time.perf_counter() - start, failure=failure)
    result.extra["committed_trials"] = committed.trials
    if writer is not None:
        if failure is not None:
            writer.abort(failure["trial"], failure["reason"], failure["kind"])
        result.out_dir = writer.finish(result)
    return result


def resume_run(out_dir, *, build_dir: str | os.PathLike = "build", progress: bool = False,
               keep_records: bool = True, on_trial=None) -> ExperimentResult:
    """Go on with the run in ``out_dir`` after a crash (or an abort), from its memory file.

    The memory file's ``trials`` counter says which trials were committed
    (:func:`lic.results.resume_point`): the run goes on at the next trial index, with that
    trial's contact height and noise from the scenario's seed, so it ends with the same
    learned profile as an uninterrupted run. Summary entries that the memory file does not
    confirm are dropped; a trial whose learning was committed but whose results were lost
    (killed between the two writes) is replayed without learning from ``FILE.bak`` (the
    profile before it), which gives its exact time series, or else listed in ``lost_trials``.
    """
    from lic_controller.memory import read_profile_file

    from .results import ResultsError, read_summary, resume_point

    summary = read_summary(out_dir)
    memory_file = summary.get("memory_file", "")
    if not memory_file:
        raise ResultsError(f"the run in {str(out_dir)!r} had no memory file: its learning "
                           f"cannot be resumed (run it again)")
    scenario = scenario_from_dict(summary["scenario"])
    engine = summary.get("engine", "fmu")
    planned = int(summary.get("planned_trials", scenario.trials))
    if os.path.exists(memory_file):
        memory_trials = read_profile_file(memory_file).trials
    else:
        memory_trials = int(summary.get("memory_trials_at_start", 0))
        if memory_trials or summary.get("trials"):
            raise ResultsError(f"the memory file {memory_file!r} of the run in {str(out_dir)!r} "
                               f"is missing")
    point = resume_point(summary, memory_trials)
    if point["lost"]:
        from .results import ResultsWriter
        writer = ResultsWriter(out_dir, scenario, engine, resume=True,
                               keep_trials=point["next_trial"])
        still_lost = []
        for k in point["lost"]:
            replay = _replay_trial(scenario, engine, build_dir, memory_file, memory_trials, k,
                                   point["next_trial"])
            if replay is None:
                still_lost.append(k)
            else:
                writer.add_trial(*replay, committed_trials=memory_trials)
        if still_lost:
            writer.note_lost(still_lost)
    result = run_scenario(scenario, trials=planned, engine=engine, build_dir=build_dir,
                          out_dir=out_dir, progress=progress, keep_records=keep_records,
                          memory_file=memory_file, on_trial=on_trial,
                          first_trial=point["next_trial"], resume=True)
    result.extra.update(resumed_at=point["next_trial"], dropped=point["dropped"],
                        replayed=point["lost"])
    return result


def _replay_trial(scenario, engine, build_dir, memory_file, memory_trials, k, committed):
    """Re-run the lost trial ``k`` (the last committed one) on the profile before it.

    Only possible for ``k = committed - 1`` with ``FILE.bak`` holding ``memory_trials - 1``
    trials; returns ``(record, metrics)`` or ``None``.
    """
    import shutil
    import tempfile

    from lic_controller.memory import MemoryFileError, backup_path, read_profile_file

    bak = backup_path(memory_file)
    if k != committed - 1 or not os.path.exists(bak):
        return None
    try:
        if read_profile_file(bak, hint=False).trials != memory_trials - 1:
            return None
    except MemoryFileError:
        return None
    with tempfile.TemporaryDirectory(prefix="lic-replay-") as tmp:
        copy = os.path.join(tmp, "memory.json")
        shutil.copyfile(bak, copy)
        replay = run_scenario(scenario, trials=k + 1, engine=engine, build_dir=build_dir,
                              memory_file=copy, first_trial=k,
                              learning_schedule=[False] * (k + 1), keep_records=True)
    if replay.failure is not None or not replay.records:
        return None
    return replay.records[0], replay.metrics[0]
