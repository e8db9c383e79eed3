"""Repeated trials of a scenario: the Python API behind ``lic run``.

A learning run is a sequence of named steps (:class:`LearningRun`): **prepare** (the results
folder locked, the memory file checked and locked, the results folder started, the progress
bar), then for every trial **run a trial** on the engine (:mod:`lic.engines`; the controller
**commits** the trial's update (14) to its memory at the trial's last sample) and **record**
it (the metrics of :mod:`lic.metrics`, the results folder, the caller's callback), and
**finish** (the memory file released, the folder consolidated and plotted, then marked
complete). :func:`run_scenario` runs them in that order with the options of one
:class:`RunOptions`; :func:`resume_run` goes on with a killed run.

SIGINT and SIGTERM stop a run only at a safe point (:class:`lic.engines.SafeInterrupts`):
the running trial is not committed (or, if its commit was done, it is recorded first), the
summary says ``interrupted``, and :class:`~lic.engines.RunInterrupted` is raised.

>>> from lic.scenario import default_scenario
>>> from lic.experiment import run_scenario
>>> result = run_scenario(default_scenario(), trials=3)          # doctest: +SKIP
>>> result.metrics[-1]["rms_impedance_error"]                   # doctest: +SKIP
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
import math
import os
from pathlib import Path
import sys
import time
from typing import Callable, Sequence

import numpy as np

from .engines import ENGINES as _ENGINE_CLASSES
from .engines import FmuEngine, InProcessEngine, RunInterrupted, SafeInterrupts, TrialStopped
from .metrics import reference_on_grid, trial_metrics
from .scenario import Scenario

ENGINES = tuple(_ENGINE_CLASSES)
"""The engine names: ``("fmu", "in-process")``."""


class StopRun(Exception):
    """Raised by an ``on_trial`` callback to end the run after the trial just recorded: the
    run finishes as a stopped one (``result.failure``; ``summary.json``'s ``status`` is
    ``"aborted"`` with ``kind`` and ``reason``; the folder consolidated, its lock released).

    Parameters
    ----------
    reason : str
        Why, in one line.
    kind : str
        ``"diverged"`` (default) or another word for the summary's ``aborted.kind``.
    """

    def __init__(self, reason: str, kind: str = "diverged"):
        super().__init__(reason)
        self.reason, self.kind = reason, kind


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
    final_profile : ndarray, shape (N, n)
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
    warnings: list = field(default_factory=list)
    """What the run accepted with ``force`` (also in the summary's ``warnings``)."""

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
        Write the results folder there (:class:`lic.results.ResultsWriter`; its lock,
        :mod:`lic.results.lock`, is held for the run) and plot it.
    progress : bool
        Show progress over trials: a bar on a terminal, else a line every tenth of the run.
    keep_records : bool
        Keep every trial's time series in the result (they are written to ``out_dir``
        as they finish either way).
    learning_schedule : sequence of bool, optional
        Learning on/off per trial (default: the scenario's setting).
    memory_file : str
        Controller memory file ("" for none). It is checked (and locked) before the first
        trial: a corrupted or mismatched file raises :class:`MemoryFileError` and is left
        alone; a profile learned with other gains is refused unless ``force``.
    controller_name : str, optional
        Instance name of the controller (its memory key); default: unique per run.
    on_trial : callable, optional
        Called as ``on_trial(record, metrics)`` after every trial (recorded and committed);
        it may raise :class:`StopRun` to end the run there (``summary.json``: ``aborted``
        with its reason; e.g. a sweep's divergence criterion).
    on_start : callable, optional
        Called as ``on_start(run)`` (the :class:`LearningRun`) once the run is prepared
        (folder and memory file checked and locked), before the first trial.
    fresh : bool
        Start from ``m_0 = 0``: move ``memory_file`` aside first (``FILE.<date>-<time>.bak``).
    first_trial : int
        Index of the first trial to run (resume: the trials before it are committed).
    resume : bool
        Go on with the run in ``out_dir`` (see :func:`resume_run`).
    overwrite : bool
        Replace a run already in ``out_dir`` (``False``: refuse with ``ResultsError``).
    series_every : int, optional
        Keep the full time series of every K-th trial (and the first, last and 1-2-5
        trials) in ``trials.h5``; default: every trial up to 100 trials, else about 100
        (:func:`lic.results.layout.default_series_every`). Every trial's measures are kept.
    plots : bool
        Draw the plots of the folder at the end.
    force : bool
        Go on from a memory file learned with other gains (a warning, recorded in the
        summary) instead of refusing it.
    warnings : sequence of str
        Recorded in the summary's ``warnings``.
    fmi_version : {2, 3}
        The FMUs of the ``"fmu"`` engine: FMI 2.0 (default) or FMI 3.0 (docs/fmi3.md).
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
    on_start: Callable | None = None
    fresh: bool = False
    first_trial: int = 0
    resume: bool = False
    overwrite: bool = True
    series_every: int | None = None
    plots: bool = True
    force: bool = False
    warnings: Sequence[str] = ()
    fmi_version: int = 2


_OPTION_NAMES = frozenset(f.name for f in fields(RunOptions))


class LinesProgress:
    """Progress as a line every ``every`` trials (for a log or a pipe, where a bar's
    carriage returns would make one long line)."""

    def __init__(self, total: int, initial: int, desc: str, stream=None):
        self.total, self.n, self.desc = total, initial, desc
        self.every = max(1, math.ceil(total / 10))
        self.stream = stream or sys.stderr
        self.start, self.first = time.perf_counter(), initial

    def update(self, n: int = 1) -> None:
        self.n += n
        if self.n % self.every and self.n != self.total:
            return
        elapsed = time.perf_counter() - self.start
        done = self.n - self.first
        left = elapsed / done * (self.total - self.n) if done else float("nan")
        print(f"{self.desc}: {self.n}/{self.total} trials, {elapsed:.1f} s"
              + (f", about {left:.0f} s left" if self.n < self.total and done else ""),
              file=self.stream, flush=True)

    def set_postfix(self, **_):
        pass

    def close(self) -> None:
        pass


def check_memory_file(memory_file: str, scenario: Scenario):
    """The profile in ``memory_file`` if it fits ``scenario``'s grid, ``None`` if there is no
    file; :class:`~lic_controller.memory.MemoryFileError` (with what to do) if it is unusable.

    A profile on another grid cannot be continued: the message says so (restoring
    ``FILE.bak`` is suggested only if that one fits).
    """
    from lic_controller.memory import (MemoryFileError, backup_path, check_memory_path,
                                       read_profile_file)

    if not memory_file:
        return None
    check_memory_path(memory_file)
    if not os.path.exists(memory_file):
        return None
    profile = read_profile_file(memory_file)
    grid, n = scenario.grid, scenario.target.n
    if profile.matches(grid, n):
        return profile
    bak, restore = backup_path(memory_file), ""
    try:
        if os.path.exists(bak) and read_profile_file(bak, hint=False).matches(grid, n):
            restore = f"restore its previous version (mv {bak!r} {memory_file!r}), or "
    except MemoryFileError:
        pass
    raise MemoryFileError(
        f"memory file {memory_file!r} was learned on a grid of {profile.samples} samples of "
        f"{profile.step_size:.6g} s for {profile.feedforward.shape[1]} joints; this scenario "
        f"has {grid.samples} samples of {grid.step_size:.6g} s for {n} joints, so learning "
        f"cannot go on from it: {restore}give another memory file (--memory-file), or start "
        f"fresh (lic run --fresh moves {memory_file!r} aside)")


class LearningRun:
    """One learning run of ``scenario``, step by step (see the module docstring).

    ``prepare()``, then ``run_trial(k)`` and ``record(...)`` for every ``k`` in
    :attr:`trial_indices` until a trial is stopped, then ``close()`` (always) and
    ``finish()``; :func:`run_scenario` does exactly that, inside :attr:`interrupts`.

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
                                    accept_other_gains=options.force,
                                    fmi_version=options.fmi_version)
        else:
            self.engine = InProcessEngine(scenario, self.name, options.memory_file,
                                          accept_other_gains=options.force)
        self.store = self.engine.store
        self.interrupts = SafeInterrupts(self.engine)
        self.writer = self.bar = self.profile = self.lock = None
        self.records, self.metrics = [], []
        self.failure = None
        self.warnings = list(options.warnings)
        self.next_index = options.first_trial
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
        """The results folder locked, the memory file checked and locked, the results
        folder started, the progress bar.

        The memory file is read here, so that a bad file is refused with a plain
        ``MemoryFileError`` before any FMU starts; the FMU instance finds this profile by name.
        """
        from lic_controller.memory import MemoryFileError, gains_record

        o, scenario = self.options, self.scenario
        if o.out_dir is not None:
            from .results import lock_results
            self.lock = lock_results(o.out_dir)
        if o.fresh:
            self.store.start_fresh(self.name, o.memory_file)
        elif self.store.peek(self.name) is None:
            check_memory_file(o.memory_file, scenario)
        self.profile = self.store.load(self.name, scenario.grid, scenario.target.n,
                                       scenario.gains, o.memory_file)
        if not o.resume:
            from .results import gains_differences
            differ = gains_differences(self.profile.gains, gains_record(scenario.gains))
            if differ and not o.force:
                raise MemoryFileError(
                    f"memory file {o.memory_file!r} was learned with other settings than this "
                    f"run's ({'; '.join(differ)}); give another memory file, start fresh "
                    f"(--fresh), or go on from it anyway (--force)")
            self.warnings += [f"going on from a memory learned with other settings: {d}"
                              for d in differ]
        if o.out_dir is not None:
            from .results import ResultsWriter
            self.writer = ResultsWriter(o.out_dir, scenario, o.engine, memory_file=o.memory_file,
                                        memory_trials_at_start=self.profile.trials - o.first_trial,
                                        planned_trials=self.trials, series_every=o.series_every,
                                        resume=o.resume, keep_trials=o.first_trial,
                                        overwrite=o.overwrite, warnings=self.warnings)
            if o.resume:
                self.metrics.extend(self.writer.summary.get("trials", []))
        if o.progress:
            if sys.stderr.isatty():
                from tqdm import tqdm
                self.bar = tqdm(total=self.trials, initial=o.first_trial, unit="trial",
                                desc=scenario.name, leave=False)
            else:
                self.bar = LinesProgress(self.trials, o.first_trial, scenario.name)

    # -- run a trial (the controller commits it at its last sample) ---------------------
    def run_trial(self, k: int):
        """Trial ``k`` on the engine: ``(record, saturated samples)``, or ``None`` when it
        was stopped (then :attr:`failure` says why and nothing of it is committed)."""
        self.next_index = k
        self.interrupts.start_trial(k)
        try:
            return self.engine.run_trial(k, self.heights[k], self.learning_of(k))
        except TrialStopped as stop:
            self.interrupts.end_trial()
            self.failure = stop.failure(k)
            return None

    def committed(self):
        """The profile the memory holds now (the last committed trial's)."""
        return self.store.peek(self.name) or self.profile

    # -- record -------------------------------------------------------------------------
    def record(self, rec, saturated: int) -> dict:
        """The trial's metrics, kept, written to the results folder, passed to ``on_trial``
        (a signal waits until it is done: the trial is committed)."""
        with self.interrupts.hold():
            self.interrupts.end_trial()
            o = self.options
            m = trial_metrics(self.scenario, rec, self.reference)
            m["saturated_samples"] = int(saturated)
            self.metrics.append(m)
            if o.keep_records:
                self.records.append(rec)
            if self.writer is not None:
                try:
                    self.writer.add_trial(rec, m, self.store.peek(self.name))
                except OSError as exc:
                    self.writer.failed(rec.trial, exc)
                    raise
            self.next_index = rec.trial + 1
            if o.on_trial is not None:
                o.on_trial(rec, m)
            if self.bar is not None:
                self.bar.update(1)
                self.bar.set_postfix(rms_w_z=f"{m['rms_impedance_error'][0]:.3g}")
        return m

    # -- finish -------------------------------------------------------------------------
    def interrupted(self, exc: RunInterrupted) -> None:
        """The summary says ``interrupted`` and which trial was running (not committed) or
        was to run next (:attr:`next_index`)."""
        exc.trial = self.next_index
        if self.writer is not None:
            self.writer.interrupt(self.next_index, exc.signal_name)

    def close(self) -> None:
        """The progress bar closed and the memory file's lock released (also on errors)."""
        if self.bar is not None:
            self.bar.close()
        self.engine.release()

    def release_folder(self) -> None:
        """The results folder's lock released (and its lock file removed)."""
        if self.lock is not None:
            self.lock.release()

    def finish(self, committed) -> ExperimentResult:
        """The result; the results folder marked aborted (if a trial was stopped),
        consolidated, plotted and marked complete."""
        result = ExperimentResult(self.scenario, self.records, self.metrics,
                                  committed.feedforward.copy(), self.options.engine,
                                  time.perf_counter() - self.start, failure=self.failure,
                                  warnings=list(self.warnings))
        result.extra["committed_trials"] = committed.trials
        if self.writer is not None:
            if self.failure is not None:
                self.writer.abort(self.failure["trial"], self.failure["reason"],
                                  self.failure["kind"])
            try:
                result.out_dir = self.writer.consolidate(result.final_profile)
            except OSError as exc:
                self.writer.failed(self.next_index, exc)
                raise
            if self.options.plots and self.writer.first is not None:
                from .plots import plot_results
                try:
                    result.extra["plots"] = plot_results(result.out_dir)
                except Exception as exc:  # noqa: BLE001 - a plot never loses the results
                    result.warnings.append(f"the plots were not drawn: {type(exc).__name__}: {exc}")
            self.writer.complete(result.wall_time_s)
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

    Raises
    ------
    RunInterrupted
        SIGINT or SIGTERM (``summary.json``: ``status = "interrupted"``); the trial that
        was running is not committed, the ones before it are recorded.
    """
    unknown = sorted(set(overrides) - _OPTION_NAMES)
    if unknown:
        raise TypeError(f"run_scenario() got an unexpected keyword argument {unknown[0]!r}")
    options = replace(options or RunOptions(), **overrides)
    run = LearningRun(scenario, options)
    with run.interrupts:
        try:
            try:
                with run.interrupts.hold():
                    run.prepare()
                if options.on_start is not None:
                    options.on_start(run)
                with run.engine:
                    for k in run.trial_indices:
                        trial = run.run_trial(k)
                        if trial is None:
                            break
                        try:
                            run.record(*trial)
                        except StopRun as stop:      # the trial is recorded and committed
                            run.failure = {"trial": int(trial[0].trial), "kind": stop.kind,
                                           "reason": stop.reason}
                            break
                committed = run.committed()
            except RunInterrupted as exc:
                with run.interrupts.hold(raise_pending=False):
                    run.interrupted(exc)
                raise
            finally:
                run.close()
            with run.interrupts.hold(raise_pending=False):   # a signal here lets it finish
                return run.finish(committed)
        finally:
            run.release_folder()


def _finished_result(scenario, summary, engine, out_dir) -> ExperimentResult:
    result = ExperimentResult(scenario, [], list(summary.get("trials", [])), None, engine, 0.0,
                              out_dir=Path(out_dir))
    result.extra.update(finished=True, resumed_at=None, dropped=[], replayed=[], lost=[])
    return result


def resume_run(out_dir, *, build_dir: str | os.PathLike = "build", progress: bool = False,
               keep_records: bool = True, on_trial=None, on_start=None, force: bool = False,
               plots: bool = True) -> ExperimentResult:
    """Go on with the run in ``out_dir`` after a crash (or an abort, or an interrupt), from
    its memory file.

    The folder is locked first (a run still going on there is refused before anything is
    read). A finished run is left as it is (``result.extra["finished"]``). Otherwise the
    memory file's ``trials`` counter says which trials were committed
    (:func:`lic.results.resume_point`) and the memory file is checked against the run
    (:func:`lic.results.memory_mismatches`: its gains and other recorded settings, its
    counters, the fingerprint of the profile after the last recorded trial, an edited
    scenario); a mismatch raises :class:`~lic.results.ResultsError` unless ``force`` (then
    it is recorded in the summary's ``warnings``). The run goes on at the next trial index,
    with that trial's contact height and noise from the scenario's seed, so it ends with the
    same learned profile as an uninterrupted run. A trial whose learning was committed but
    whose record was lost (killed between the two) is replayed without learning from the
    profile before it (``FILE.bak``, or ``m_0 = 0`` for the run's first trial), which gives
    its exact time series, or else listed in ``lost_trials``.
    """
    from lic_controller.memory import (MemoryFileError, backup_path, gains_record,
                                       read_profile_file)

    from .results import (ResultsError, check_summary, lock_results, memory_mismatches,
                          read_scenario, read_summary, resume_point)

    if not Path(out_dir).is_dir():
        raise ResultsError(f"{str(out_dir)!r} is not a results folder (no such folder)")
    with lock_results(out_dir):
        summary = check_summary(read_summary(out_dir), f"{str(Path(out_dir) / 'summary.json')!r}")
        scenario = read_scenario(summary)
        engine = summary.get("engine", "fmu")
        if engine not in ENGINES:
            raise ResultsError(f"the run in {str(out_dir)!r} names an unknown engine {engine!r}")
        if summary.get("status") == "complete":
            return _finished_result(scenario, summary, engine, out_dir)
        memory_file = summary.get("memory_file", "")
        if not memory_file:
            raise ResultsError(f"the run in {str(out_dir)!r} had no memory file: its learning "
                               f"cannot be resumed (run it again)")
        planned = int(summary.get("planned_trials", scenario.trials))
        profile = check_memory_file(memory_file, scenario)
        if profile is not None:
            memory_trials = profile.trials
        else:
            memory_trials = int(summary.get("memory_trials_at_start", 0))
            if memory_trials or summary.get("trials"):
                raise ResultsError(f"the memory file {memory_file!r} of the run in "
                                   f"{str(out_dir)!r} is missing")
        point = resume_point(summary, memory_trials)
        backup = None
        try:
            if profile is not None and os.path.exists(backup_path(memory_file)):
                backup = read_profile_file(backup_path(memory_file), hint=False)
        except MemoryFileError:
            pass
        mismatch = memory_mismatches(summary, gains_record(scenario.gains), profile, point, backup)
        if mismatch and not force:
            raise ResultsError(f"the memory file {memory_file!r} does not match the run in "
                               f"{str(out_dir)!r}: {'; '.join(mismatch)}; restore the run's "
                               f"memory file, or go on anyway with --force")
        warnings = [f"resumed with a memory file that does not match: {m}" for m in mismatch]
        replayed, still_lost = [], []
        if point["lost"]:
            from .results import ResultsWriter
            writer = ResultsWriter(out_dir, scenario, engine, resume=True,
                                   keep_trials=point["next_trial"], warnings=warnings)
            warnings = []
            for k in point["lost"]:
                replay = _replay_trial(scenario, engine, build_dir, memory_file, memory_trials,
                                       k, point["next_trial"], summary)
                if replay is None:
                    still_lost.append(k)
                else:
                    writer.add_trial(*replay, committed=profile)
                    replayed.append(k)
            if still_lost:
                writer.note_lost(still_lost)
        result = run_scenario(scenario, trials=max(planned, point["next_trial"]), engine=engine,
                              build_dir=build_dir, out_dir=out_dir, progress=progress,
                              keep_records=keep_records, memory_file=memory_file,
                              on_trial=on_trial, on_start=on_start,
                              first_trial=point["next_trial"], resume=True, plots=plots,
                              warnings=warnings, force=force,
                              series_every=summary.get("series_every"))
    result.extra.update(finished=False, resumed_at=point["next_trial"], dropped=point["dropped"],
                        replayed=replayed, lost=still_lost)
    return result


def _replay_trial(scenario, engine, build_dir, memory_file, memory_trials, k, committed, summary):
    """Re-run the lost trial ``k`` (the last committed one) on the profile before it.

    That profile is ``FILE.bak`` if it holds ``memory_trials - 1`` trials, or ``m_0 = 0``
    when ``k`` is the first trial the memory ever had (``memory_trials == 1``). Returns
    ``(record, metrics)`` or ``None`` when neither is there.
    """
    import shutil
    import tempfile

    from lic_controller.memory import MemoryFileError, backup_path, read_profile_file

    if k != committed - 1:
        return None
    bak = backup_path(memory_file)
    source = None
    try:
        if os.path.exists(bak) and read_profile_file(bak, hint=False).trials == memory_trials - 1:
            source = bak
    except MemoryFileError:
        pass
    if source is None and memory_trials != 1:
        return None
    with tempfile.TemporaryDirectory(prefix="lic-replay-") as tmp:
        copy = ""
        if source is not None:
            copy = os.path.join(tmp, "memory.json")
            shutil.copyfile(source, copy)
        replay = run_scenario(scenario, trials=k + 1, engine=engine, build_dir=build_dir,
                              memory_file=copy, first_trial=k, force=True,
                              learning_schedule=[False] * (k + 1), keep_records=True)
    if replay.failure is not None or not replay.records:
        return None
    return replay.records[0], replay.metrics[0]
