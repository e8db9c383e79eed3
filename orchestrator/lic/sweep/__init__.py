"""Parameter sweeps of whole learning runs on a Dask cluster: the Python API of ``lic sweep``.

A *sweep spec* (TOML) names a base scenario and the scenario values to vary; every
combination is a *run*, one :func:`lic.experiment.run_scenario` (all trials of a learning
run) through the FMUs. Runs execute as tasks on a ``dask.distributed`` cluster -- a
:class:`~distributed.LocalCluster` of worker processes on this machine by default, or any
cluster by scheduler address -- and every finished run becomes one row of the results
table, rewritten atomically as runs finish. The spec's layout is in :mod:`lic.sweep.spec`.

Keys are dotted scenario keys (``section.key``); ``key[i]`` addresses joint ``i`` of a
per-joint vector, numbered from 1 as the FMU variables are (``[1]`` = z1, ``[2]`` = θ2,
``[3]`` = θ3).

Each run has a stable id, a hash of its complete scenario (the base with the run's
overrides), so re-running a spec into the same folder skips the runs already finished.

Modules, in the order a sweep uses them
---------------------------------------
* :mod:`~lic.sweep.keys` -- dotted keys, checked and set in scenario data; :class:`SweepSpecError`;
* :mod:`~lic.sweep.forms` -- the value forms of ``[grid]``, ``[[list]]``, ``[random]``;
* :mod:`~lic.sweep.spec` -- the spec file read into a :class:`SweepSpec`;
* :mod:`~lic.sweep.plan` -- the runs and their ids (:func:`plan_runs`);
* :mod:`~lic.sweep.execute` -- one run on a worker (:func:`execute_run`) and its analysis columns;
* :mod:`~lic.sweep.outcome` -- a run's outcome columns (:func:`run_outcome`);
* :mod:`~lic.sweep.table` -- the results table (rows, parquet/csv, resume);
* :mod:`~lic.sweep.cluster` -- the local Dask cluster;
* :mod:`~lic.sweep.runner` -- :func:`run_sweep`: plan, skip, execute, table, plot;
* :mod:`~lic.sweep.plot` -- ``sweep.png``.

>>> spec = load_spec("examples/sweep-beta.toml")                   # doctest: +SKIP
>>> result = run_sweep(spec, "results/sweep-beta", workers=2)      # doctest: +SKIP
>>> result.table[["controller.beta[1]", "rms_last_z1"]]            # doctest: +SKIP
"""
from .cluster import local_cluster
from .execute import ANALYSIS_FIELDS, analysis_columns, execute_run, worker_fmus
from .forms import GRID_FORMS, RANDOM_FORMS
from .keys import ParameterKey, SweepSpecError, apply_values, parse_key
from .outcome import (CONVERGED_FRACTION, DEFAULT_DIVERGENCE_BOUND, FINISHED, JOINT_NAMES,
                      error_row, run_outcome)
from .plan import PlannedRun, plan_runs, run_id_of
from .plot import PLOT_FILE, plot_sweep
from .runner import PLAN_FILE, RUNS_DIR, WRITE_INTERVAL_S, SweepResult, run_sweep
from .spec import SPEC_KEYS, SweepSpec, load_spec, spec_from_dict
from .table import TABLE_CSV, TABLE_PARQUET, read_table, table_frame, write_table

__all__ = ["ANALYSIS_FIELDS", "CONVERGED_FRACTION", "DEFAULT_DIVERGENCE_BOUND", "FINISHED",
           "GRID_FORMS", "JOINT_NAMES", "PLAN_FILE", "PLOT_FILE", "RANDOM_FORMS", "RUNS_DIR",
           "SPEC_KEYS", "TABLE_CSV", "TABLE_PARQUET", "WRITE_INTERVAL_S", "ParameterKey",
           "PlannedRun", "SweepResult", "SweepSpec", "SweepSpecError", "analysis_columns",
           "apply_values", "error_row", "execute_run", "load_spec", "local_cluster",
           "parse_key", "plan_runs", "plot_sweep", "read_table", "run_id_of", "run_outcome",
           "run_sweep", "spec_from_dict", "table_frame", "worker_fmus", "write_table"]
