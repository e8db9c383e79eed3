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
from .scenario import Scenario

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

    def rms_impedance_error(self) -> np.ndarray:
        """RMS impedance error (36) per trial and joint, shape (trials, 3)."""
        return np.array([m["rms_impedance_error"] for m in self.metrics])


def run_scenario(scenario: Scenario, *, trials: int | None = None, engine: str = "fmu",
                 build_dir: str | os.PathLike = "build", out_dir: str | os.PathLike | None = None,
                 progress: bool = False, keep_records: bool = True, learning_schedule=None,
                 memory_file: str = "", controller_name: str | None = None,
                 on_trial=None) -> ExperimentResult:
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
        Write the results folder there (:func:`lic.results.write_results`).
    progress : bool
        Show a progress bar over trials.
    keep_records : bool
        Keep every trial's time series in the result (they are written to ``out_dir``
        as they finish either way).
    learning_schedule : sequence of bool, optional
        Learning on/off per trial (default: the scenario's setting).
    memory_file : str
        Controller memory file ("" for none).
    controller_name : str, optional
        Instance name of the controller (its memory key); default: unique per run.
    on_trial : callable, optional
        Called as ``on_trial(record, metrics)`` after every trial.
    """
    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {ENGINES}, got {engine!r}")
    trials = scenario.trials if trials is None else int(trials)
    heights = scenario.with_overrides({"trial": {"trials": trials}}).contact_heights()
    reference = reference_on_grid(scenario)
    name = controller_name or f"controller-{os.getpid()}-{time.monotonic_ns()}"
    writer = None
    if out_dir is not None:
        from .results import ResultsWriter
        writer = ResultsWriter(out_dir, scenario, engine)
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=trials, unit="trial", desc=scenario.name, leave=False)
    records, metrics = [], []
    start = time.perf_counter()

    def finish(rec):
        m = trial_metrics(scenario, rec, reference)
        metrics.append(m)
        if keep_records:
            records.append(rec)
        if writer is not None:
            writer.add_trial(rec, m)
        if on_trial is not None:
            on_trial(rec, m)
        if bar is not None:
            bar.update(1)
            bar.set_postfix(rms_w_z=f"{m['rms_impedance_error'][0]:.3g}")

    def learning_of(k):
        return scenario.learning if learning_schedule is None else bool(learning_schedule[k])

    try:
        if engine == "fmu":
            from .master import CoSimulation
            paths = build_fmus(build_dir)
            with CoSimulation(paths["controller"], paths["plant"], controller_name=name,
                              algorithm=scenario.master, memory_file=memory_file) as cosim:
                for k in range(trials):
                    finish(cosim.run_trial(scenario, k, heights[k], learning=learning_of(k)))
            from lic_controller.memory import default_store
            profile = default_store.peek(name)
            default_store.forget(name)
        else:
            from lic_controller.memory import MemoryStore
            from .reference_run import make_controller, run_trial_in_process
            store = MemoryStore()
            controller = None
            for k in range(trials):
                if controller is None:
                    controller = make_controller(scenario, store=store, key=name,
                                                 memory_file=memory_file, learning=learning_of(k))
                else:
                    controller.learning = learning_of(k)
                    controller.next_trial()
                finish(run_trial_in_process(scenario, controller, k, heights[k]))
            profile = store.peek(name)
    finally:
        if bar is not None:
            bar.close()
    result = ExperimentResult(scenario, records, metrics, profile.feedforward.copy(), engine,
                              time.perf_counter() - start)
    if writer is not None:
        result.out_dir = writer.finish(result)
    return result
