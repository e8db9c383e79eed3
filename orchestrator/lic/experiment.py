"""Repeated trials of a scenario: the Python API behind ``lic run``.

A learning run is a sequence of named steps (:class:`LearningRun`): **prepare** (the memory
file checked and locked, the results folder started, the progress bar), then for every
trial **run a trial** on the engine (:mod:`lic.engines`; the controller **commits** the
trial's update (14) to its memory at the trial's last sample) and **record** it (the
metrics of :mod:`lic.metrics`, the results folder, the caller's callback), and **finish**
(the memory file released, the folder consolidated and plotted). :func:`run_scenario` runs
them in that order with the options of one :class:`RunOptions`; :func:`resume_run` goes on
with a killed run.

>>> from lic.scenario import default_scenario
>>> from lic.experiment import run_scenario
>>> result = run_scenario(default_scenario(), trials=3)          # doctest: +SKIP
>>> result.metrics[-1]["rms_impedance_error"]                   # doctest: +SKIP
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
import os
from pathlib import Path
import time
from typing import Callable, Sequence

import numpy as np

from .engines import ENGINES as _ENGINE_CLASSES
from .engines import FmuEngine, InProcessEngine, TrialStopped
from .metrics import reference_on_grid, trial_metrics
from .scenario import Scenario

ENGINES = tuple(_ENGINE_CLASSES)
"""The engine names: ``("fmu", "in-process")``."""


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


@dataclass(frozen=True)
class RunOptions:
    """How a scenario's trials are run (:func:`run_scenario`).

    Attributes
    ----------
    trials : int, optional
        Number of trials (default: ``scenario.trials``).
    engine : {"fmu", "in-process"}
        ``"fmu"``: the two FMUs through fmpy (:class:`lic.master.CoSimulation`);
        ``"in-process"``: the same cores without FMI (:mod:`lic.reference_run`).
    build_dir : path
        Where the FMUs are built (rebuilt only when their sources changed).
    out_dir : path, optional
        Write the results folder there (:class:`lic.results.ResultsWriter`) and plot it.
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
    force : bool
        Go on from a memory file learned with other gains or another Q-filter, with a
        warning (the controller's ``accept_other_gains``), instead of refusing it.
    """

    trials: int | None = None
    engine: str = "fmu"
    build_dir: str | os.PathLike = "build"
    out_dir: str | os.PathLike | None = None
    progress: bool = False
    keep_records: bool = True
    learning_schedule: Sequence[bool] | None = None
    memory_file: str = ""
    controller_name: str | None = None
    on_trial: Callable | None = None
    fresh: bool = False
    first_trial: int = 0
    resume: bool = False
    overwrite: bool = True
    force: bool = False


_OPTION_NAMES = frozenset(f.name for f in fields(RunOptions))


class LearningRun:
    """One learning run of ``scenario``, step by step (see the module docstring).

    ``prepare()``, then ``run_trial(k)`` and ``record(...)`` for every ``k`` in
    :attr:`trial_indices` until a trial is stopped, then ``close()`` (always) and
    ``finish()``; :func:`run_scenario` does exactly that.

    Parameters
    ----------
    scenario : Scenario
    options : RunOptions
    """

    def __init__(self, scenario: Scenario, options: RunOptions):
        if options.engine not in ENGINES:
            raise ValueError(f"engine must be one of {ENGINES}, got {options.engine!r}")
        self.scenario, self.options = scenario, options
        self.trials = scenario.trials if options.trials is None else int(options.trials)
        self.heights = scenario.with_overrides({"trial": {"trials": self.trials}}).contact_heights()
        self.reference = reference_on_grid(scenario)
        self.name = options.controller_name or f"controller-{os.getpid()}-{time.monotonic_ns()}"
        if options.engine == FmuEngine.name:
            self.engine = FmuEngine(scenario, self.name, options.memory_file, options.build_dir,
                                    accept_other_gains=options.force)
        else:
            self.engine = InProcessEngine(scenario, self.name, options.memory_file,
                                          accept_other_gains=options.force)
        self.store = self.engine.store
        self.writer = self.bar = self.profile = None
        self.records, self.metrics = [], []
        self.failure = None
        self.warnings: list[str] = []
        self.start = time.perf_counter()

    @property
    def trial_indices(self) -> range:
        """The trials this run steps: ``first_trial .. trials - 1``."""
        return range(self.options.first_trial, self.trials)

    def learning_of(self, k: int) -> bool:
        """Whether trial ``k`` learns (the schedule, else the scenario's setting)."""
        schedule = self.options.learning_schedule
        return self.scenario.learning if schedule is None else bool(schedule[k])

    # -- prepare ------------------------------------------------------------------------
    def prepare(self) -> None:
        """The memory file checked and locked, the results folder started, the progress bar.

        The memory file is read here, so that a bad file is refused with a plain
        ``MemoryFileError`` before any FMU starts; the FMU instance finds this profile by name.
        """
        o, scenario = self.options, self.scenario
        if o.fresh:
            self.store.start_fresh(self.name, o.memory_file)
        self.profile = self.store.load(self.name, scenario.grid, scenario.target.n,
                                       scenario.gains, o.memory_file)
        differ = self.profile.gains_differences(scenario.gains)
        if differ and not o.force:   # refused here, before an FMU starts (the controller would)
            from lic_controller.memory import MemoryFileError
            raise MemoryFileError(
                f"memory file {o.memory_file!r} was learned with other gains than this run's "
                f"({'; '.join(differ)}); give another memory file, start fresh (--fresh), or "
                f"go on from it anyway (--force)")
        self.warnings = [f"going on from a memory learned with other gains: {d}" for d in differ]
        if o.out_dir is not None:
            from .results import ResultsWriter
            self.writer = ResultsWriter(o.out_dir, scenario, o.engine, memory_file=o.memory_file,
                                        memory_trials_at_start=self.profile.trials - o.first_trial,
                                        planned_trials=self.trials, resume=o.resume,
                                        keep_trials=o.first_trial, overwrite=o.overwrite)
            if o.resume:
                self.metrics.extend(self.writer.summary["trials"])
        if o.progress:
            from tqdm import tqdm
            self.bar = tqdm(total=self.trials, initial=o.first_trial, unit="trial",
                            desc=scenario.name, leave=False)

    # -- run a trial (the controller commits it at its last sample) ---------------------
    def run_trial(self, k: int):
        """Trial ``k`` on the engine: ``(record, saturated samples)``, or ``None`` when it
        was stopped (then :attr:`failure` says why and nothing of it is committed)."""
        try:
            return self.engine.run_trial(k, self.heights[k], self.learning_of(k))
        except TrialStopped as stop:
            self.failure = stop.failure(k)
            return None

    def committed(self):
        """The profile the memory holds now (the last committed trial's)."""
        return self.store.peek(self.name) or self.profile

    # -- record -------------------------------------------------------------------------
    def record(self, rec, saturated: int) -> dict:
        """The trial's metrics, kept, written to the results folder, passed to ``on_trial``."""
        o = self.options
        m = trial_metrics(self.scenario, rec, self.reference)
        m["saturated_samples"] = int(saturated)
        self.metrics.append(m)
        if o.keep_records:
            self.records.append(rec)
        if self.writer is not None:
            committed = self.store.peek(self.name)
            self.writer.add_trial(rec, m, committed.trials if committed is not None else None)
        if o.on_trial is not None:
            o.on_trial(rec, m)
        if self.bar is not None:
            self.bar.update(1)
            self.bar.set_postfix(rms_w_z=f"{m['rms_impedance_error'][0]:.3g}")
        return m

    # -- finish -------------------------------------------------------------------------
    def close(self) -> None:
        """The progress bar closed and the memory file's lock released (also on errors)."""
        if self.bar is not None:
            self.bar.close()
        self.engine.release()

    def finish(self, committed) -> ExperimentResult:
        """The result; the results folder marked aborted (if a trial was stopped),
        consolidated and plotted."""
        result = ExperimentResult(self.scenario, self.records, self.metrics,
                                  committed.feedforward.copy(), self.options.engine,
                                  time.perf_counter() - self.start, failure=self.failure)
        result.extra["committed_trials"] = committed.trials
        result.extra["warnings"] = list(self.warnings)
        if self.writer is not None:
            if self.failure is not None:
                self.writer.abort(self.failure["trial"], self.failure["reason"],
                                  self.failure["kind"])
            result.out_dir = self.writer.finish(result)
            if self.writer.summary["trials"]:
                from .plots import plot_results
                result.extra["plots"] = plot_results(result.out_dir)  # the PNGs written
        return result


def run_scenario(scenario: Scenario, options: RunOptions | None = None,
                 **overrides) -> ExperimentResult:
    """Run a scenario's repeated trials.

    Parameters
    ----------
    scenario : Scenario
        What to run (:func:`lic.scenario.load_scenario`).
    options : RunOptions, optional
        How (default: ``RunOptions()``).
    **overrides
        Fields of :class:`RunOptions` by name (``trials=3, engine="in-process"``), applied
        over ``options``.

    A trial stopped by a bad signal or by the divergence bound is not committed: the run
    stops there and ``result.failure`` says why (``summary.json``: ``status = "aborted"``).
    """
    unknown = sorted(set(overrides) - _OPTION_NAMES)
    if unknown:
        raise TypeError(f"run_scenario() got an unexpected keyword argument {unknown[0]!r}")
    options = replace(options or RunOptions(), **overrides)
    run = LearningRun(scenario, options)
    try:
        run.prepare()
        with run.engine:
            for k in run.trial_indices:
                trial = run.run_trial(k)
                if trial is None:
                    break
                run.record(*trial)
        committed = run.committed()
    finally:
        run.close()
    return run.finish(committed)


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

    from .results import ResultsError, read_scenario, read_summary, resume_point

    summary = read_summary(out_dir)
    memory_file = summary.get("memory_file", "")
    if not memory_file:
        raise ResultsError(f"the run in {str(out_dir)!r} had no memory file: its learning "
                           f"cannot be resumed (run it again)")
    scenario = read_scenario(summary)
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
