"""A sweep spec: its TOML file read and checked into a :class:`SweepSpec`.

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
Keys are dotted scenario keys (:mod:`lic.sweep.keys`); the value forms are those of
:mod:`lic.sweep.forms`.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass
import itertools
import math
from pathlib import Path

from ..scenario import DEFAULT_SCENARIO, merge, read_toml, scenario_from_dict
from .forms import grid_runs, list_runs, random_runs
from .keys import SweepSpecError
from .outcome import DEFAULT_DIVERGENCE_BOUND

SPEC_KEYS = ("name", "base", "divergence_bound", "engine", "scenario", "grid", "list", "random")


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
        kinds.append(grid_runs(_table(data["grid"], "grid")))
    if "list" in data:
        kinds.append(list_runs(data["list"]))
    if "random" in data:
        kinds.append(random_runs(_table(data["random"], "random")))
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
