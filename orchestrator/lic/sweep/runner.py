"""A whole sweep: plan, skip the runs already finished, execute the rest on a Dask
cluster, write the table as runs finish, plot.

:func:`run_sweep` is the Python API of ``lic sweep``; the sweep folder holds
``sweep.parquet`` / ``sweep.csv`` (:mod:`~lic.sweep.table`), ``sweep.json`` (the plan),
``sweep.png`` (:mod:`~lic.sweep.plot`) and, with ``keep_runs``, ``runs/<run_id>/`` (each
run's ``lic run`` folder).
"""
from __future__ import annotations

from dataclasses import dataclass, field
import os
from pathlib import Path
import time

from ..results.lock import lock_results
from .cluster import ignore_interrupt_plugin, local_cluster
from .execute import execute_run
from .outcome import FINISHED, error_row, one_line
from .plan import plan_runs
from .plot import PLOT_FILE, plot_sweep
from .spec import SweepSpec
from .table import resumable_rows, table_frame, table_row, write_table

PLAN_FILE = "sweep.json"
"""The plan: the spec's name, base scenario, parameters and every run's id and values."""

RUNS_DIR = "runs"
"""With ``keep_runs``: each run's ``lic run`` results folder, ``runs/<run_id>/``."""

WRITE_INTERVAL_S = 1.0
"""While runs finish, ``sweep.parquet`` is rewritten at most this often [s]; it is always
written at the end, on Ctrl-C and on any error (``sweep.csv`` then too)."""


@dataclass
class SweepResult:
    """What a sweep produced.

    Attributes
    ----------
    table : pandas.DataFrame
        One row per planned run (the README's "Parameter sweeps" lists the columns).
    out_dir : Path
    executed : list of str
        Run ids executed by this call (the others were resumed from the table).
    skipped : list of str
        Run ids already finished in ``out_dir`` (with what ``keep_runs`` and ``analyze`` ask
        for), not run again.
    again : list of str
        Run ids finished in ``out_dir`` but run again (they are in ``executed`` too) because
        they lack what this call asks for: their results folder (``keep_runs``) or their
        analysis columns (``analyze``).
    interrupted : bool
        True if the sweep stopped early (Ctrl-C); the table has what finished.
    plot : Path or None
    """

    table: object
    out_dir: Path
    executed: list = field(default_factory=list)
    skipped: list = field(default_factory=list)
    again: list = field(default_factory=list)
    interrupted: bool = False
    plot: Path | None = None

    @property
    def failed(self) -> int:
        """Number of runs whose status is not ``"ok"`` (diverged or error)."""
        return int((self.table["status"] != "ok").sum()) if len(self.table) else 0


def run_sweep(spec: SweepSpec, out_dir, *, workers: int | None = None,
              scheduler: str | None = None, client=None, keep_runs: bool = False,
              analyze: bool = False, progress: bool = True, build_dir=None,
              engine: str | None = None) -> SweepResult:
    """Run (or resume) a sweep and write its table and plot into ``out_dir``.

    Parameters
    ----------
    spec : SweepSpec
        From :func:`load_spec` or :func:`spec_from_dict`.
    out_dir : path
        Sweep folder: ``sweep.parquet``, ``sweep.csv``, ``sweep.json`` (the plan),
        ``sweep.png`` and, with ``keep_runs``, ``runs/<run_id>/`` (``lic run`` folders).
        Runs already finished there are skipped, unless they lack what ``keep_runs`` or
        ``analyze`` asks for: those are run again (``SweepResult.again``).
    workers : int, optional
        Worker processes of the local cluster (default: one per CPU).
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://host:8786``) instead of a local cluster.
    client : distributed.Client, optional
        Use this client (neither a local cluster nor ``scheduler`` is started).
    keep_runs : bool
        Write each run's results folder (on a cluster: the path must be shared).
    analyze : bool
        Add the :mod:`lic.analysis` columns (skipped if that module is absent).
    progress : bool
        Progress bar over runs.
    build_dir : path, optional
        FMUs built here by the client (if needed) are copied to each worker (it must be
        readable by the workers); default: each worker builds its own.
    engine : {"fmu", "in-process"}, optional
        Overrides the spec's engine.

    Raises
    ------
    KeyboardInterrupt
        After cancelling the pending runs and writing what finished.
    """
    out_dir = Path(out_dir)
    lock = lock_results(out_dir, "lic sweep")  # noqa: F841 - the folder's, until this returns
    plan = plan_runs(spec)
    parameters = spec.parameters
    rows = resumable_rows(out_dir, plan)
    finished = [r.run_id for r in plan if r.run_id in rows and rows[r.run_id]["status"] in FINISHED]
    again = [i for i in finished if not _has_what_is_asked(rows[i], out_dir, keep_runs, analyze)]
    skipped = [i for i in finished if i not in again]
    pending = [r for r in plan if r.run_id not in skipped]
    _write_plan(out_dir, spec, plan)
    options = {"engine": engine or spec.engine, "divergence_bound": spec.divergence_bound,
               "build_dir": str(Path(build_dir).resolve()) if build_dir else None,
               "runs_dir": str((out_dir / RUNS_DIR).resolve()) if keep_runs else None,
               "analyze": bool(analyze)}
    if build_dir and options["engine"] == "fmu":
        from ..build import build_fmus
        build_fmus(build_dir)  # up to date before workers share it
    result = SweepResult(None, out_dir, skipped=skipped, again=again)
    if pending:
        try:
            _execute(pending, rows, options, out_dir, parameters, result, len(plan),
                     workers=workers, scheduler=scheduler, client=client, progress=progress)
        except BaseException as exc:  # Ctrl-C, a lost scheduler, ...: keep what finished
            result.interrupted = isinstance(exc, KeyboardInterrupt)
            _finish(result, rows, plan, spec)
            raise
    _finish(result, rows, plan, spec)
    return result


def _has_what_is_asked(row: dict, out_dir: Path, keep_runs: bool, analyze: bool) -> bool:
    """A finished row keeps its place in a resumed sweep only if it has what the call asks
    for: its ``lic run`` folder (``keep_runs``) and its analysis columns (``analyze``)."""
    if keep_runs and not (out_dir / RUNS_DIR / str(row["run_id"]) / "summary.json").exists():
        return False
    if analyze and not any(key.startswith("analysis.") and not _missing(value)
                           for key, value in row.items()):
        return False
    return True


def _missing(value) -> bool:
    """An empty cell of a table read back (None, NaN)."""
    return value is None or (isinstance(value, float) and value != value)


def _write_plan(out_dir: Path, spec: SweepSpec, plan) -> None:
    from ..results.atomic import write_json_atomic
    write_json_atomic(out_dir / PLAN_FILE, {
        "name": spec.name,
        "source": str(spec.source) if spec.source else None,
        "parameters": list(spec.parameters),
        "divergence_bound": spec.divergence_bound,
        "engine": spec.engine,
        "base": spec.base,
        "runs": [{"run_id": r.run_id, "index": r.index, "values": r.values} for r in plan],
    })


def _execute(pending, rows, options, out_dir, parameters, result, total, *, workers, scheduler,
             client, progress):
    from distributed import Client, as_completed
    from tqdm import tqdm

    cluster = own_client = None
    if client is None:
        if scheduler:
            client = own_client = Client(scheduler)
        else:
            cluster = local_cluster(workers)
            client = own_client = Client(cluster)
            client.register_plugin(ignore_interrupt_plugin())
    token = f"{os.getpid()}-{time.monotonic_ns()}"
    by_key, futures = {}, []
    bar = tqdm(total=total, initial=total - len(pending), unit="run", desc="sweep",
               disable=not progress)
    if progress and getattr(client, "dashboard_link", None):
        tqdm.write(f"dask dashboard: {client.dashboard_link}")
    try:
        for run in pending:
            future = client.submit(execute_run, run, options, key=f"lic-run-{run.run_id}-{token}",
                                   pure=False)
            by_key[future.key] = run
            futures.append(future)
        failed, last_write = 0, 0.0
        for future in as_completed(futures):
            run = by_key[future.key]
            if future.status == "finished":
                outcome = future.result()
            else:
                exc = future.exception()
                outcome = error_row(run, one_line(f"{type(exc).__name__}: {exc}"))
            future.release()
            rows[run.run_id] = table_row(run, outcome)
            result.executed.append(run.run_id)
            if time.monotonic() - last_write >= WRITE_INTERVAL_S:
                write_table(out_dir, list(rows.values()), parameters, csv=False)
                last_write = time.monotonic()
            failed += outcome["status"] != "ok"
            bar.update(1)
            bar.set_postfix(failed=failed)
    except KeyboardInterrupt:
        client.cancel([f for f in futures if not f.done()], force=True)
        raise
    finally:
        bar.close()
        if own_client is not None:
            own_client.close()
        if cluster is not None:
            cluster.close()


def _finish(result: SweepResult, rows: dict, plan, spec: SweepSpec) -> None:
    parameters = spec.parameters
    order = {r.run_id: r.index for r in plan}
    kept = [rows[i] for i in order if i in rows]
    write_table(result.out_dir, kept, parameters)
    result.table = table_frame(kept, parameters)
    try:
        result.plot = plot_sweep(result.table, parameters, result.out_dir / PLOT_FILE,
                                 name=spec.name)
    except Exception as exc:  # noqa: BLE001 - a plot never loses the table
        import warnings
        warnings.warn(f"sweep plot not written: {exc}", stacklevel=2)
