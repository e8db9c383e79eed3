"""One run of a sweep, as it executes on a Dask worker: its FMUs, the learning run, its row.

:func:`execute_run` runs one :class:`~lic.sweep.plan.PlannedRun` with
:func:`lic.experiment.run_scenario` (stopping early when the RMS impedance error (36)
exceeds the divergence bound) and returns its table row; it never raises for a failing
run. :func:`worker_fmus` gives each worker process its own FMU folder;
:func:`analysis_columns` adds the predictions of :mod:`lic.analysis` beside the outcome.
"""
from __future__ import annotations

import os
from pathlib import Path
import tempfile
import threading
import time

import numpy as np

from ..scenario import scenario_from_dict
from .outcome import DEFAULT_DIVERGENCE_BOUND, JOINT_NAMES, one_line, run_outcome
from .plan import PlannedRun
from .table import cell

_WORKER_FMUS: dict = {}

_WORKER_LOCK = threading.Lock()


def worker_fmus(shared_dir=None) -> Path:
    """The folder of this worker process's FMUs, made on first use and then reused.

    The folder is ``lic-fmus`` in the Dask worker's local directory (in the temporary folder
    outside a worker). With ``shared_dir`` (FMUs the client built), the worker copies them
    from there; otherwise it builds them (:func:`lic.build.build_fmus`). Each worker has its
    own folder, so no two processes ever write the same FMU file.
    """
    import shutil

    from ..build import build_fmus
    with _WORKER_LOCK:
        key = (os.getpid(), str(shared_dir))
        if key not in _WORKER_FMUS:
            try:
                from distributed import get_worker
                root = Path(get_worker().local_directory)
            except (ImportError, ValueError):
                root = Path(tempfile.gettempdir()) / f"lic-worker-{os.getpid()}"
            local = root / "lic-fmus"
            local.mkdir(parents=True, exist_ok=True)
            if shared_dir is not None:
                for file in Path(shared_dir).iterdir():
                    if file.suffix in (".fmu", ".sha256") and file.is_file():
                        shutil.copyfile(file, local / file.name)
            build_fmus(local)  # nothing to do when the copies are up to date
            _WORKER_FMUS[key] = local
        return _WORKER_FMUS[key]


def execute_run(run: PlannedRun, options: dict) -> dict:
    """Run one planned run and return its table row (never raises for a failing run).

    Parameters
    ----------
    run : PlannedRun
    options : dict
        ``engine``, ``divergence_bound``, ``build_dir`` (None: per worker), ``runs_dir``
        (write the run's ``lic run`` results folder into ``runs_dir/<run_id>``, or None),
        ``analyze`` (add :mod:`lic.analysis` columns when that module exists).
    """
    from lic_controller.memory import default_store

    from ..experiment import StopRun, run_scenario

    start = time.perf_counter()
    row = {"run_id": run.run_id, "index": run.index, "status": "ok", "error": "",
           "worker": _worker_name()}
    bound = options.get("divergence_bound", DEFAULT_DIVERGENCE_BOUND)
    engine = options.get("engine", "fmu")
    rms: list = []
    name = f"sweep-{run.run_id}-{os.getpid()}-{time.monotonic_ns()}"

    def on_trial(record, metrics):
        w = np.asarray(metrics["rms_impedance_error"], dtype=float)
        rms.append(w)
        if not np.all(np.isfinite(w)) or np.any(w > bound):
            raise StopRun(f"RMS impedance error {w.tolist()} is not finite or exceeds "
                          f"divergence_bound = {bound:g}")   # the run's folder: aborted

    scenario = None
    try:
        scenario = scenario_from_dict(run.data)
        build_dir = worker_fmus(options.get("build_dir")) if engine == "fmu" else "build"
        runs_dir = options.get("runs_dir")
        out_dir = Path(runs_dir) / run.run_id if runs_dir else None
        try:
            result = run_scenario(scenario, engine=engine, build_dir=build_dir, out_dir=out_dir,
                                  keep_records=False, controller_name=name, on_trial=on_trial)
        finally:
            default_store.forget(name)
        failure = getattr(result, "failure", None)  # a trial stopped by the controller
        if failure:
            reason = one_line(str(failure.get("reason", "")))
            kind = failure.get("kind", "fault")
            diverged = kind == "diverged" or "finite" in reason.lower()
            row.update(status="diverged" if diverged else "error",
                       error=f"{kind} at trial {failure.get('trial')}: {reason}")
    except Exception as exc:  # noqa: BLE001 - every failure becomes a row
        message = one_line(f"{type(exc).__name__}: {exc}")
        diverged = "finite" in message.lower() and bool(rms)
        row.update(status="diverged" if diverged else "error", error=message)
    row.update(run_outcome(np.array(rms) if rms else np.zeros((0, 3)), bound))
    if row["status"] == "diverged":
        row["diverged"] = True
    row["wall_time_s"] = time.perf_counter() - start
    if options.get("analyze") and scenario is not None:
        row.update(analysis_columns(scenario))
    return row


def _worker_name() -> str:
    try:
        from distributed import get_worker
        return str(get_worker().address)
    except (ImportError, ValueError):
        return f"pid-{os.getpid()}"


ANALYSIS_FIELDS = ("spectral_radius", "lifted_norm", "monotonic_bound", "transient_growth",
                   "transient_peak_trial", "verdict", "closed_loop_stable")
"""Entries of :func:`lic.analysis.analyze` per joint and mode that become table columns."""


def analysis_columns(scenario) -> dict:
    """Predicted convergence from :mod:`lic.analysis`, as columns prefixed ``analysis.``.

    Empty when that module does not exist. With :func:`lic.analysis.analyze` the columns
    are ``analysis.<joint>.<mode>.<field>`` for the fields of :data:`ANALYSIS_FIELDS`
    (``joint`` in z1, theta2, theta3; ``mode`` free or contact), computed for the scenario's
    number of trials, so that they stand beside the observed ``max_growth_*`` and
    ``converged_trial_*``. A failing analysis gives an ``analysis.error`` column.
    """
    import importlib
    try:
        analysis = importlib.import_module("lic.analysis")
    except ModuleNotFoundError as exc:
        if exc.name == "lic.analysis":
            return {}
        raise
    try:
        if callable(getattr(analysis, "sweep_columns", None)):
            return {f"analysis.{k}": v
                    for k, v in _flatten_result(analysis.sweep_columns(scenario)).items()}
        report = analysis.analyze(scenario, trials=scenario.trials)
    except Exception as exc:  # noqa: BLE001 - the run's own outcome is kept
        return {"analysis.error": f"{type(exc).__name__}: {exc}"}
    out = {}
    for joint, modes in report.get("joints", {}).items():
        for mode, entry in modes.items():
            for name in ANALYSIS_FIELDS:
                if name in entry:
                    out[f"analysis.{joint}.{mode}.{name}"] = cell(entry[name])
    return out


def _flatten_result(result, prefix: str = "") -> dict:
    import dataclasses
    if dataclasses.is_dataclass(result) and not isinstance(result, type):
        result = {f.name: getattr(result, f.name) for f in dataclasses.fields(result)}
    elif hasattr(result, "_asdict"):
        result = result._asdict()
    if not isinstance(result, dict):
        return {prefix.rstrip(".") or "value": cell(result)}
    out = {}
    for key, value in result.items():
        if isinstance(value, dict) or dataclasses.is_dataclass(value):
            out.update(_flatten_result(value, f"{prefix}{key}."))
            continue
        arr = np.asarray(value) if isinstance(value, (list, tuple, np.ndarray)) else None
        if arr is not None and arr.shape == (3,) and np.issubdtype(arr.dtype, np.number):
            for j, joint in enumerate(JOINT_NAMES):
                out[f"{prefix}{key}_{joint}"] = arr[j].item()
        else:
            out[f"{prefix}{key}"] = cell(value)
    return out
