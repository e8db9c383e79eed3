"""Parameter sweeps of whole learning runs on a Dask cluster: the Python API of ``lic sweep``.

A *sweep spec* (TOML) names a base scenario and the scenario values to vary; every
combination is a *run*, one :func:`lic.experiment.run_scenario` (all trials of a learning
run) through the FMUs. Runs execute as tasks on a ``dask.distributed`` cluster -- a
:class:`~distributed.LocalCluster` of worker processes on this machine by default, or any
cluster by scheduler address -- and every finished run becomes one row of the results
table, rewritten atomically as runs finish.

Spec layout (all sections optional except one of ``grid``, ``list``, ``random``)::

    name = "beta-z"                 # sweep name (default: the spec file's stem)
    base = "my-scenario.toml"       # scenario file, relative to the spec (default: built-in)
    divergence_bound = 1e6          # RMS impedance error [N, N m] counted as divergence
    engine = "fmu"                  # or "in-process" (same cores without FMI)

    [scenario]                      # inline overrides of the base, as in a scenario file
    trial = { trials = 10 }

    [grid]                          # Cartesian product of the values
    "controller.beta[1]" = [0.5, 1.0, 1.5]
    "environment.contact_stiffness" = { geomspace = [1e3, 1e4, 4] }

    [[list]]                        # explicit runs, one table each
    "robot.m1" = 1.0
    [[list]]
    "robot.m1" = 2.0

    [random]                        # seeded random samples
    samples = 8
    seed = 0
    "controller.k1[1]" = { uniform = [50.0, 150.0] }

When several of ``grid``, ``list`` and ``random`` are given, the runs are their product.
Keys are dotted scenario keys (``section.key``); ``key[i]`` addresses joint ``i`` of a
per-joint vector, numbered from 1 as the FMU variables are (``[1]`` = z1, ``[2]`` = θ2,
``[3]`` = θ3).

Each run has a stable id, a hash of its complete scenario (the base with the run's
overrides), so re-running a spec into the same folder skips the runs already finished.

>>> spec = load_spec("examples/sweep-beta.toml")                   # doctest: +SKIP
>>> result = run_sweep(spec, "results/sweep-beta", workers=2)      # doctest: +SKIP
>>> result.table[["controller.beta[1]", "rms_last_z1"]]            # doctest: +SKIP
"""
from __future__ import annotations

import copy
from dataclasses import dataclass, field
import hashlib
import itertools
import json
import math
import os
from pathlib import Path
import re
import tempfile
import threading
import time

import numpy as np

from .results import write_atomic
from .scenario import DEFAULT_SCENARIO, ScenarioError, merge, read_toml, scenario_from_dict

JOINT_NAMES = ("z1", "theta2", "theta3")
"""Column suffixes of the per-joint outcome columns, in the order of ``X``."""

TABLE_PARQUET = "sweep.parquet"
TABLE_CSV = "sweep.csv"
PLAN_FILE = "sweep.json"
PLOT_FILE = "sweep.png"
RUNS_DIR = "runs"

FINISHED = ("ok", "diverged")
"""Statuses of runs a resumed sweep skips (a rerun gives the same answer). Runs with
status ``"error"`` (invalid parameters, crashed worker, ...) are tried again."""

WRITE_INTERVAL_S = 1.0
"""While runs finish, ``sweep.parquet`` is rewritten at most this often [s]; it is always
written at the end, on Ctrl-C and on any error (``sweep.csv`` then too)."""

DEFAULT_DIVERGENCE_BOUND = 1.0e6
"""RMS impedance error (36) [N, N m] above which a run counts as diverged."""

CONVERGED_FRACTION = 0.1
"""A joint has converged at the first trial whose RMS impedance error is below this
fraction of trial 0's."""

SPEC_KEYS = ("name", "base", "divergence_bound", "engine", "scenario", "grid", "list", "random")
GRID_FORMS = ("values", "linspace", "geomspace")
RANDOM_FORMS = ("uniform", "loguniform", "normal", "integers", "choice")
_KEY = re.compile(r"^([A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*)(?:\[(\d+)\])?$")


class SweepSpecError(ScenarioError):
    """A sweep spec is malformed (unknown key, bad value form, ...)."""


# --------------------------------------------------------------------------------------
# Spec
# --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class ParameterKey:
    """A dotted scenario key, e.g. ``controller.beta[1]``.

    Attributes
    ----------
    key : str
        As written in the spec.
    path : tuple of str
        Section and key (``("controller", "beta")``).
    index : int or None
        Joint number from 1 (``[1]`` = z1) for a per-joint entry, else ``None``.
    """

    key: str
    path: tuple
    index: int | None = None


def parse_key(key: str) -> ParameterKey:
    """Parse and check a dotted scenario key against :data:`lic.scenario.DEFAULT_SCENARIO`.

    Raises
    ------
    SweepSpecError
        Unknown section or key, a key that is a section, or a joint index out of range;
        the message names the key and what is allowed.
    """
    match = _KEY.match(key.strip()) if isinstance(key, str) else None
    if not match:
        raise SweepSpecError(f"sweep key {key!r} is malformed; expected 'section.key' or "
                             "'section.key[i]' (e.g. 'controller.beta[1]')")
    path = tuple(match.group(1).split("."))
    node = DEFAULT_SCENARIO
    for depth, part in enumerate(path):
        if not isinstance(node, dict) or part not in node:
            where = ".".join(path[:depth]) or "the scenario"
            allowed = ", ".join(sorted(node)) if isinstance(node, dict) else "nothing"
            raise SweepSpecError(f"sweep key {key!r}: unknown key {part!r} in {where}; "
                                 f"allowed: {allowed}")
        node = node[part]
    if isinstance(node, dict):
        raise SweepSpecError(f"sweep key {key!r} is a section; name one of its keys: "
                             + ", ".join(sorted(node)))
    index = None
    if match.group(2) is not None:
        if not isinstance(node, list):
            raise SweepSpecError(f"sweep key {key!r}: {'.'.join(path)!r} is not a per-joint "
                                 "vector, so it takes no [i]")
        index = int(match.group(2))
        if not 1 <= index <= len(node):
            raise SweepSpecError(f"sweep key {key!r}: joint index {index} out of range; "
                                 f"allowed: 1 .. {len(node)} (1 = z1, 2 = θ2, 3 = θ3)")
    return ParameterKey(key.strip(), path, index)


@dataclass
class SweepSpec:
    """A parsed sweep spec.

    Attributes
    ----------
    name : str
        Sweep name (prefix of the run scenarios' names).
    base : dict
        The base scenario data: defaults, then the base file, then ``[scenario]``.
    runs : list of dict
        Values of every run, ``{dotted key: value}``, in plan order.
    parameters : tuple of str
        The varied keys, in the order the spec gives them.
    divergence_bound : float
        RMS impedance error [N, N m] above which a run is diverged.
    engine : {"fmu", "in-process"}
    source : Path or None
        The spec file.
    """

    name: str
    base: dict
    runs: list
    parameters: tuple
    divergence_bound: float = DEFAULT_DIVERGENCE_BOUND
    engine: str = "fmu"
    source: Path | None = None


@dataclass(frozen=True)
class PlannedRun:
    """One run of a sweep.

    Attributes
    ----------
    run_id : str
        12 hex digits of the SHA-256 of the run's complete scenario (name excluded).
    index : int
        Position in the plan.
    values : dict
        The varied values, ``{dotted key: value}``.
    data : dict
        The complete scenario data of the run.
    """

    run_id: str
    index: int
    values: dict
    data: dict


def load_spec(path) -> SweepSpec:
    """Read a sweep spec TOML file (see the module docstring for its layout)."""
    path = Path(path)
    data = read_toml(path, "sweep spec", SweepSpecError)
    return spec_from_dict(data, base_dir=path.parent, default_name=path.stem, source=path)


def spec_from_dict(data: dict, base_dir=".", default_name: str = "sweep",
                   source: Path | None = None) -> SweepSpec:
    """Build a :class:`SweepSpec` from the spec's TOML data.

    Parameters
    ----------
    data : dict
        Parsed TOML.
    base_dir : path
        Folder that ``base`` is relative to.
    default_name : str
        Sweep name when ``name`` is absent.
    """
    unknown = sorted(set(data) - set(SPEC_KEYS))
    if unknown:
        raise SweepSpecError(f"unknown key(s) {', '.join(map(repr, unknown))} in sweep spec; "
                             f"allowed: {', '.join(SPEC_KEYS)}")
    name = data.get("name", default_name)
    if not isinstance(name, str) or not name:
        raise SweepSpecError(f"sweep 'name' must be a non-empty string, got {name!r}")
    engine = data.get("engine", "fmu")
    if engine not in ("fmu", "in-process"):
        raise SweepSpecError(f"sweep 'engine' = {engine!r} is invalid; allowed: 'fmu', 'in-process'")
    bound = data.get("divergence_bound", DEFAULT_DIVERGENCE_BOUND)
    if isinstance(bound, bool) or not isinstance(bound, (int, float)) or not bound > 0 \
            or not math.isfinite(bound):
        raise SweepSpecError(f"sweep 'divergence_bound' = {bound!r} is invalid; allowed: a "
                             "finite number > 0 [N, N m]")
    base = _base_data(data, Path(base_dir))
    kinds = []
    if "grid" in data:
        kinds.append(_grid_runs(_table(data["grid"], "grid")))
    if "list" in data:
        kinds.append(_list_runs(data["list"]))
    if "random" in data:
        kinds.append(_random_runs(_table(data["random"], "random")))
    if not kinds:
        raise SweepSpecError("sweep spec varies nothing; give a [grid], [[list]] or [random] table")
    parameters: list = []
    for runs in kinds:
        keys = list(dict.fromkeys(k for run in runs for k in run))
        clash = set(keys) & set(parameters)
        if clash:
            raise SweepSpecError(f"sweep key(s) {', '.join(sorted(clash))} appear in more than "
                                 "one of grid, list, random")
        parameters += keys
    runs = [dict(kv for part in combo for kv in part.items())
            for combo in itertools.product(*kinds)]
    return SweepSpec(name, base, runs, tuple(parameters), float(bound), engine, source)


def _table(value, where: str) -> dict:
    if not isinstance(value, dict):
        raise SweepSpecError(f"sweep [{where}] must be a table, got {value!r}")
    return value


def _base_data(data: dict, base_dir: Path) -> dict:
    """Defaults, then the base scenario file, then the inline ``[scenario]`` overrides."""
    base = copy.deepcopy(DEFAULT_SCENARIO)
    if "base" in data:
        if not isinstance(data["base"], str):
            raise SweepSpecError(f"sweep 'base' must be a file name, got {data['base']!r}")
        file = Path(data["base"])
        file = file if file.is_absolute() else base_dir / file
        base = merge(base, read_toml(file, "base scenario", SweepSpecError))
    if "scenario" in data:
        base = merge(base, _table(data["scenario"], "scenario"))
    scenario_from_dict(base)  # the base itself must be valid; errors name the parameter
    return base


def _flatten(table: dict, forms: tuple, prefix: str = "") -> dict:
    """``{dotted key: value form}``; unquoted TOML dotted keys arrive as nested tables."""
    out = {}
    for key, value in table.items():
        full = f"{prefix}{key}"
        if isinstance(value, dict) and not (set(value) & set(forms)):
            out.update(_flatten(value, forms, full + "."))
        else:
            out[full] = value
    return out


def _grid_values(key: str, value) -> list:
    if isinstance(value, list):
        values = value
    elif isinstance(value, dict):
        if len(value) != 1 or next(iter(value)) not in GRID_FORMS:
            raise SweepSpecError(f"grid entry {key!r} = {value!r}: give a list of values or one "
                                 f"of {{ {' | '.join(f'{f} = ...' for f in GRID_FORMS)} }}")
        form, args = next(iter(value.items()))
        if form == "values":
            values = args
        else:
            if not (isinstance(args, list) and len(args) == 3 and _is_int(args[2]) and args[2] >= 1
                    and all(_is_number(a) for a in args[:2])):
                raise SweepSpecError(f"grid entry {key!r}: {form} takes [start, stop, count] with "
                                     f"an integer count >= 1, got {args!r}")
            if form == "geomspace" and (args[0] <= 0 or args[1] <= 0):
                raise SweepSpecError(f"grid entry {key!r}: geomspace needs start, stop > 0, got {args!r}")
            fn = np.linspace if form == "linspace" else np.geomspace
            values = [float(v) for v in fn(args[0], args[1], int(args[2]))]
    else:
        values = [value]
    if not isinstance(values, list) or not values:
        raise SweepSpecError(f"grid entry {key!r} has no values")
    return values


def _grid_runs(grid: dict) -> list:
    entries = _flatten(grid, GRID_FORMS)
    if not entries:
        raise SweepSpecError("sweep [grid] is empty")
    columns = []
    for key, value in entries.items():
        parse_key(key)
        columns.append([(key, v) for v in _grid_values(key, value)])
    return [dict(combo) for combo in itertools.product(*columns)]


def _list_runs(items) -> list:
    if not isinstance(items, list) or not items or not all(isinstance(i, dict) for i in items):
        raise SweepSpecError("sweep 'list' must be an array of tables ([[list]] entries)")
    runs = []
    for item in items:
        run = _flatten(item, ())
        for key in run:
            parse_key(key)
        runs.append(run)
    return runs


def _random_runs(table: dict) -> list:
    table = dict(table)
    samples = table.pop("samples", None)
    seed = table.pop("seed", 0)
    if not _is_int(samples) or samples < 1:
        raise SweepSpecError(f"sweep [random] 'samples' = {samples!r} is invalid; allowed: an "
                             "integer >= 1")
    if not _is_int(seed) or seed < 0:
        raise SweepSpecError(f"sweep [random] 'seed' = {seed!r} is invalid; allowed: an integer >= 0")
    entries = _flatten(table, RANDOM_FORMS)
    if not entries:
        raise SweepSpecError("sweep [random] varies nothing")
    rng = np.random.default_rng(seed)
    columns = {}
    for key, value in entries.items():
        parse_key(key)
        columns[key] = _draw(key, value, rng, samples)
    return [{key: columns[key][i] for key in columns} for i in range(samples)]


def _draw(key: str, value, rng, n: int) -> list:
    if not (isinstance(value, dict) and len(value) == 1 and next(iter(value)) in RANDOM_FORMS):
        raise SweepSpecError(f"random entry {key!r} = {value!r}: give one of "
                             f"{{ {' | '.join(f'{f} = ...' for f in RANDOM_FORMS)} }}")
    form, args = next(iter(value.items()))
    if form == "choice":
        if not isinstance(args, list) or not args:
            raise SweepSpecError(f"random entry {key!r}: choice takes a non-empty list, got {args!r}")
        return [args[int(i)] for i in rng.integers(0, len(args), n)]
    if not (isinstance(args, list) and len(args) == 2 and all(_is_number(a) for a in args)):
        raise SweepSpecError(f"random entry {key!r}: {form} takes two numbers, got {args!r}")
    lo, hi = args
    if form == "uniform":
        return [float(v) for v in rng.uniform(lo, hi, n)]
    if form == "loguniform":
        if lo <= 0 or hi <= 0:
            raise SweepSpecError(f"random entry {key!r}: loguniform needs bounds > 0, got {args!r}")
        return [float(v) for v in np.exp(rng.uniform(math.log(lo), math.log(hi), n))]
    if form == "normal":
        if hi < 0:
            raise SweepSpecError(f"random entry {key!r}: normal takes [mean, std >= 0], got {args!r}")
        return [float(v) for v in rng.normal(lo, hi, n)]
    if not (_is_int(lo) and _is_int(hi) and lo <= hi):
        raise SweepSpecError(f"random entry {key!r}: integers takes [low, high] (inclusive), got {args!r}")
    return [int(v) for v in rng.integers(lo, hi + 1, n)]


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


# --------------------------------------------------------------------------------------
# Plan
# --------------------------------------------------------------------------------------

def apply_values(base: dict, values: dict) -> dict:
    """The scenario data of ``base`` with the run's ``values`` set (not validated).

    Whole keys are set first, then per-joint entries ``key[i]`` into the resulting vector
    (a scalar is broadcast to all joints first).
    """
    data = copy.deepcopy(base)
    keys = sorted((parse_key(k) for k in values), key=lambda p: p.index is not None)
    for p in keys:
        node = data
        for part in p.path[:-1]:
            node = node[part]
        leaf, value = p.path[-1], copy.deepcopy(values[p.key])
        if p.index is None:
            node[leaf] = value
        else:
            n = len(_default_at(p.path))
            vector = node[leaf]
            vector = list(vector) if isinstance(vector, (list, tuple)) else [vector] * n
            vector[p.index - 1] = value
            node[leaf] = vector
    return data


def _default_at(path):
    node = DEFAULT_SCENARIO
    for part in path:
        node = node[part]
    return node


def _canonical(value):
    """JSON-able copy with integers as floats (``1`` and ``1.0`` are the same scenario)."""
    if isinstance(value, dict):
        return {k: _canonical(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_canonical(v) for v in value]
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        return float(value)
    if isinstance(value, np.floating):
        return float(value)
    return value


def run_id_of(data: dict) -> str:
    """Stable id of a run: 12 hex digits of the SHA-256 of its scenario (name excluded)."""
    body = {k: v for k, v in data.items() if k != "name"}
    text = json.dumps(_canonical(body), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def plan_runs(spec: SweepSpec) -> list[PlannedRun]:
    """The runs of a spec, in order, one per distinct scenario."""
    plan, seen = [], set()
    for values in spec.runs:
        data = apply_values(spec.base, values)
        run_id = run_id_of(data)
        if run_id in seen:
            continue
        seen.add(run_id)
        data["name"] = f"{spec.name}-{run_id}"
        plan.append(PlannedRun(run_id, len(plan), dict(values), data))
    return plan


# --------------------------------------------------------------------------------------
# One run (executes on a worker)
# --------------------------------------------------------------------------------------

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

    from .build import build_fmus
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


class _Diverged(Exception):
    """Raised from the per-trial callback to stop a diverged run early."""


def run_outcome(rms: np.ndarray, bound: float = DEFAULT_DIVERGENCE_BOUND) -> dict:
    """The outcome columns of a run from its RMS impedance errors.

    Parameters
    ----------
    rms : ndarray, shape (K, 3)
        RMS impedance error (36) of every trial run and joint [N, N m].
    bound : float
        Divergence bound [N, N m].

    Returns
    -------
    dict
        ``trials_run``; per joint ``j`` in :data:`JOINT_NAMES`: ``rms_first_j`` (trial 0),
        ``rms_last_j`` (last trial run), ``converged_trial_j`` (first trial with RMS below
        :data:`CONVERGED_FRACTION` of trial 0's, -1 if none), ``max_growth_j`` (largest
        ``rms_k / rms_0`` over trials ``k >= 1``; below 1: never grew; NaN for one trial);
        ``diverged`` (a non-finite RMS, or one above ``bound``).
    """
    rms = np.asarray(rms, dtype=float).reshape(-1, 3)
    row: dict = {"trials_run": int(rms.shape[0])}
    for j, joint in enumerate(JOINT_NAMES):
        col = rms[:, j]
        first = float(col[0]) if col.size else math.nan
        row[f"rms_first_{joint}"] = first
        row[f"rms_last_{joint}"] = float(col[-1]) if col.size else math.nan
        below = np.nonzero(col < CONVERGED_FRACTION * first)[0] if col.size else []
        row[f"converged_trial_{joint}"] = int(below[0]) if len(below) else -1
        with np.errstate(divide="ignore", invalid="ignore"):
            row[f"max_growth_{joint}"] = float(np.max(col[1:] / first)) if col.size > 1 else math.nan
    row["diverged"] = bool(rms.size and (not np.all(np.isfinite(rms)) or np.any(rms > bound)))
    return row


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

    from .experiment import run_scenario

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
            raise _Diverged(f"diverged at trial {metrics['trial']}: RMS impedance error "
                            f"{w.tolist()} is not finite or exceeds divergence_bound = {bound:g}")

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
            reason = _one_line(str(failure.get("reason", "")))
            kind = failure.get("kind", "fault")
            diverged = kind == "diverged" or "finite" in reason.lower()
            row.update(status="diverged" if diverged else "error",
                       error=f"{kind} at trial {failure.get('trial')}: {reason}")
    except _Diverged as exc:
        row.update(status="diverged", error=str(exc))
    except Exception as exc:  # noqa: BLE001 - every failure becomes a row
        message = _one_line(f"{type(exc).__name__}: {exc}")
        diverged = "finite" in message.lower() and bool(rms)
        row.update(status="diverged" if diverged else "error", error=message)
    row.update(run_outcome(np.array(rms) if rms else np.zeros((0, 3)), bound))
    if row["status"] == "diverged":
        row["diverged"] = True
    row["wall_time_s"] = time.perf_counter() - start
    if options.get("analyze") and scenario is not None:
        row.update(analysis_columns(scenario))
    return row


def _one_line(text: str, limit: int = 1000) -> str:
    return " | ".join(line.strip() for line in text.splitlines() if line.strip())[:limit]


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
                    out[f"analysis.{joint}.{mode}.{name}"] = _cell(entry[name])
    return out


def _flatten_result(result, prefix: str = "") -> dict:
    import dataclasses
    if dataclasses.is_dataclass(result) and not isinstance(result, type):
        result = {f.name: getattr(result, f.name) for f in dataclasses.fields(result)}
    elif hasattr(result, "_asdict"):
        result = result._asdict()
    if not isinstance(result, dict):
        return {prefix.rstrip(".") or "value": _cell(result)}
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
            out[f"{prefix}{key}"] = _cell(value)
    return out


def _cell(value):
    """A table cell: numbers, bools and strings as they are, anything else as JSON text."""
    if isinstance(value, (bool, str)) or value is None:
        return value
    if isinstance(value, (int, float, np.integer, np.floating)):
        return value.item() if hasattr(value, "item") else value
    if isinstance(value, np.ndarray):
        value = value.tolist()
    try:
        return json.dumps(value)
    except TypeError:
        return str(value)


# --------------------------------------------------------------------------------------
# Table
# --------------------------------------------------------------------------------------

def error_row(run: PlannedRun, message: str) -> dict:
    """The row of a run whose task failed outside :func:`execute_run` (e.g. a killed worker)."""
    row = {"run_id": run.run_id, "index": run.index, "status": "error", "error": message,
           "worker": ""}
    row.update(run_outcome(np.zeros((0, 3))))
    row["wall_time_s"] = math.nan
    return row


def _row_for_table(run: PlannedRun, result: dict) -> dict:
    row = {"run_id": run.run_id, "index": run.index}
    row.update({key: _cell(value) for key, value in run.values.items()})
    row.update({k: v for k, v in result.items() if k not in ("run_id", "index")})
    row["overrides"] = json.dumps(run.values, sort_keys=True)
    return row


def table_frame(rows: list, parameters=()):
    """The results table as a pandas DataFrame, rows in plan order."""
    import pandas as pd
    first = ["run_id", "index", "status", "error", "diverged", *parameters]
    df = pd.DataFrame(rows)
    if df.empty:
        return pd.DataFrame(columns=first)
    df = df.sort_values("index", kind="stable").reset_index(drop=True)
    ordered = [c for c in first if c in df.columns]
    return df[ordered + [c for c in df.columns if c not in ordered]]


def write_table(out_dir, rows: list, parameters=(), csv: bool = True) -> Path:
    """Write ``sweep.parquet`` (and ``sweep.csv``) atomically: temporary file, fsync, rename."""
    out_dir = Path(out_dir)
    df = table_frame(rows, parameters)
    target = out_dir / TABLE_PARQUET
    write_atomic(target, lambda tmp: df.to_parquet(tmp, index=False, engine="pyarrow"), ".parquet")
    if csv:
        write_atomic(out_dir / TABLE_CSV, lambda tmp: df.to_csv(tmp, index=False), ".csv")
    return target


def read_table(out_dir):
    """The results table of a sweep folder (pandas DataFrame), or ``None`` if there is none."""
    path = Path(out_dir) / TABLE_PARQUET
    if not path.exists():
        return None
    import pandas as pd
    return pd.read_parquet(path)


# --------------------------------------------------------------------------------------
# Sweep
# --------------------------------------------------------------------------------------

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
        Run ids already finished in ``out_dir``.
    interrupted : bool
        True if the sweep stopped early (Ctrl-C); the table has what finished.
    plot : Path or None
    """

    table: object
    out_dir: Path
    executed: list = field(default_factory=list)
    skipped: list = field(default_factory=list)
    interrupted: bool = False
    plot: Path | None = None

    @property
    def failed(self) -> int:
        """Number of runs whose status is not ``"ok"`` (diverged or error)."""
        return int((self.table["status"] != "ok").sum()) if len(self.table) else 0


def local_cluster(workers: int | None = None, **kwargs):
    """A :class:`distributed.LocalCluster` of ``workers`` single-threaded worker processes
    on loopback (default: one per CPU), its dashboard on a free port. A run whose worker
    crashes is not retried (``allowed-failures = 0``): it is recorded as failed."""
    import logging

    import dask
    from distributed import LocalCluster
    n = workers or os.cpu_count() or 1
    options = dict(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                   dashboard_address="127.0.0.1:0", silence_logs=logging.ERROR)
    options.update(kwargs)
    from .host_path import without_fmu_resources
    # the worker processes inherit sys.path: none of an FMU's resources folders (lic.host_path)
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}), without_fmu_resources():
        return LocalCluster(**options)


def _ignore_interrupt_plugin():
    """A worker plugin that makes the local cluster's worker processes ignore SIGINT.

    Ctrl-C reaches the whole process group; only the client should react (cancel the pending
    runs, keep the table, close the cluster), not every worker with a traceback.
    """
    from distributed import WorkerPlugin

    class IgnoreInterrupt(WorkerPlugin):
        name = "lic-ignore-sigint"

        def setup(self, worker):
            import signal
            import threading
            if threading.current_thread() is threading.main_thread():
                signal.signal(signal.SIGINT, signal.SIG_IGN)

    return IgnoreInterrupt()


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
        Runs already finished there are skipped.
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
    out_dir.mkdir(parents=True, exist_ok=True)
    plan = plan_runs(spec)
    parameters = spec.parameters
    rows = _resumable_rows(out_dir, plan)
    skipped = [r.run_id for r in plan if r.run_id in rows and rows[r.run_id]["status"] in FINISHED]
    pending = [r for r in plan if r.run_id not in skipped]
    _write_plan(out_dir, spec, plan)
    options = {"engine": engine or spec.engine, "divergence_bound": spec.divergence_bound,
               "build_dir": str(Path(build_dir).resolve()) if build_dir else None,
               "runs_dir": str((out_dir / RUNS_DIR).resolve()) if keep_runs else None,
               "analyze": bool(analyze)}
    if build_dir and options["engine"] == "fmu":
        from .build import build_fmus
        build_fmus(build_dir)  # up to date before workers share it
    result = SweepResult(None, out_dir, skipped=skipped)
    if pending:
        try:
            _execute(pending, rows, options, out_dir, parameters, result, len(plan),
                     workers=workers, scheduler=scheduler, client=client, progress=progress)
        except BaseException as exc:  # Ctrl-C, a lost scheduler, ...: keep what finished
            result.interrupted = isinstance(exc, KeyboardInterrupt)
            _finish(result, rows, plan, parameters)
            raise
    _finish(result, rows, plan, parameters)
    return result


def _resumable_rows(out_dir: Path, plan) -> dict:
    """Rows of an earlier sweep into ``out_dir`` for the runs of ``plan``."""
    try:
        table = read_table(out_dir)
    except Exception as exc:  # noqa: BLE001 - never overwrite a table we cannot read
        raise SweepSpecError(f"cannot read the results table in {str(out_dir)!r} ({exc}); "
                             "move it away or choose another --out") from None
    if table is None or "run_id" not in table:
        return {}
    by_id = {r.run_id: r for r in plan}
    rows = {}
    for record in table.to_dict("records"):
        run = by_id.get(record["run_id"])
        if run is not None:  # same id, same scenario: its values as this spec names them
            record.update({key: _cell(value) for key, value in run.values.items()})
            record.update(index=run.index, overrides=json.dumps(run.values, sort_keys=True))
            rows[run.run_id] = record
    return rows


def _write_plan(out_dir: Path, spec: SweepSpec, plan) -> None:
    from .results import write_json_atomic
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
            client.register_plugin(_ignore_interrupt_plugin())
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
                outcome = error_row(run, _one_line(f"{type(exc).__name__}: {exc}"))
            future.release()
            rows[run.run_id] = _row_for_table(run, outcome)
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


def _finish(result: SweepResult, rows: dict, plan, parameters) -> None:
    order = {r.run_id: r.index for r in plan}
    kept = [rows[i] for i in order if i in rows]
    write_table(result.out_dir, kept, parameters)
    result.table = table_frame(kept, parameters)
    try:
        result.plot = plot_sweep(result.table, parameters, result.out_dir / PLOT_FILE)
    except Exception as exc:  # noqa: BLE001 - a plot never loses the table
        import warnings
        warnings.warn(f"sweep plot not written: {exc}", stacklevel=2)


# --------------------------------------------------------------------------------------
# Plot
# --------------------------------------------------------------------------------------

def plot_sweep(table, parameters, path) -> Path | None:
    """Final RMS impedance error against the varied parameters.

    One varied parameter: lines (one per joint) over its values; two on a grid: a heat map
    per joint; otherwise (more parameters, or random samples): the final error per run.
    Failed runs are marked with a cross. Returns ``path``, or ``None`` for an empty table.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    if table is None or not len(table):
        return None
    path = Path(path)
    labels = ("z1 [N]", "θ2 [N m]", "θ3 [N m]")
    final = np.column_stack([table[f"rms_last_{j}"].to_numpy(dtype=float) for j in JOINT_NAMES])
    ok = (table["status"] == "ok").to_numpy()
    params = [p for p in parameters if p in table.columns]
    numeric = [p for p in params if _numeric(table[p])]
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.2))
    fig.subplots_adjust(left=0.06, right=0.95, bottom=0.16, top=0.84, wspace=0.42)
    if len(params) == 1:
        key = params[0]
        x = table[key].to_numpy(dtype=float) if key in numeric else np.arange(len(table))
        order = np.argsort(x, kind="stable")
        for j, ax in enumerate(axes):
            ax.plot(x[order][ok[order]], final[order, j][ok[order]], "o-", label="ok")
            _mark_failed(ax, x[~ok], final[~ok, j])
            ax.set_xlabel(key)
            if key not in numeric:
                ax.set_xticks(x, table[key].astype(str), rotation=30)
            _log_y(ax, final[ok, j])
    elif len(params) == 2 and set(params) <= set(numeric) and _is_grid(table, params):
        px, py = params
        xs, ys = np.unique(table[px].to_numpy(float)), np.unique(table[py].to_numpy(float))
        for j, ax in enumerate(axes):
            grid = np.full((len(ys), len(xs)), np.nan)
            for xv, yv, v, good in zip(table[px], table[py], final[:, j], ok):
                grid[np.searchsorted(ys, yv), np.searchsorted(xs, xv)] = v if good else np.nan
            finite = grid[np.isfinite(grid) & (grid > 0)]
            norm = LogNorm(finite.min(), finite.max()) \
                if finite.size and finite.max() > 10 * finite.min() else None
            im = ax.imshow(grid, origin="lower", aspect="auto", norm=norm, cmap="viridis")
            for (iy, ix), v in np.ndenumerate(grid):
                failed_cell = not np.isfinite(v)
                ax.text(ix, iy, "×" if failed_cell else f"{v:.3g}", ha="center", va="center",
                        color="red" if failed_cell else "w", fontsize=14 if failed_cell else 8)
            ax.set_xticks(range(len(xs)), [f"{v:g}" for v in xs])
            ax.set_yticks(range(len(ys)), [f"{v:g}" for v in ys])
            ax.set_xlabel(px)
            ax.set_ylabel(py)
            if norm is None and finite.size and finite.max() - finite.min() < 1e-6 * finite.max():
                im.set_clim(finite.min() * (1 - 1e-3), finite.max() * (1 + 1e-3))  # all alike
            fig.colorbar(im, ax=ax, format=None if norm is not None else "%.4g")
    else:
        x = table["index"].to_numpy(dtype=float)
        for j, ax in enumerate(axes):
            ax.plot(x[ok], final[ok, j], "o", label="ok")
            _mark_failed(ax, x[~ok], final[~ok, j])
            ax.set_xlabel("run index (see the table for its parameters)")
            _log_y(ax, final[ok, j])
    for j, ax in enumerate(axes):
        ax.set_title(f"final RMS impedance error, {labels[j]}")
        if len(params) != 2 or not ax.images:
            ax.set_ylabel(f"RMS w, last trial {labels[j]}")
            ax.grid(True, alpha=0.3)
    failed = int((~ok).sum())
    fig.suptitle(f"{len(table)} runs, {failed} failed (×)" if failed else f"{len(table)} runs")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _numeric(column) -> bool:
    import pandas as pd
    return pd.api.types.is_numeric_dtype(column) and not pd.api.types.is_bool_dtype(column)


def _is_grid(table, params) -> bool:
    pairs = set(zip(table[params[0]], table[params[1]]))
    return len(pairs) == len(table) and \
        len(set(table[params[0]])) * len(set(table[params[1]])) <= 2 * len(table)


def _mark_failed(ax, x, y):
    if len(x):
        y = np.where(np.isfinite(y), y, np.nan)
        base = ax.get_ylim()[0] if ax.lines else 1.0
        ax.plot(x, np.where(np.isnan(y), base, y), "rx", markersize=10, label="failed")
        ax.legend(fontsize=8)


def _log_y(ax, values):
    ax.ticklabel_format(axis="y", useOffset=False)
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values) & (values > 0)]
    if values.size and values.max() / values.min() > 20:
        ax.set_yscale("log")
