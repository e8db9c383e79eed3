"""The value forms of a sweep spec's tables: the runs that ``[grid]``, ``[[list]]`` and
``[random]`` describe.

* ``[grid]`` -- per key a list of values or one of ``{values | linspace | geomspace = ...}``
  (:data:`GRID_FORMS`); the runs are the Cartesian product;
* ``[[list]]`` -- explicit runs, one table each;
* ``[random]`` -- ``samples`` seeded draws (``seed``) of per-key distributions
  ``{uniform | loguniform | normal | integers | choice = ...}`` (:data:`RANDOM_FORMS`).

Each returns the runs as a list of ``{dotted key: value}``.
"""
from __future__ import annotations

import itertools
import math

import numpy as np

from .keys import SweepSpecError, parse_key

GRID_FORMS = ("values", "linspace", "geomspace")

RANDOM_FORMS = ("uniform", "loguniform", "normal", "integers", "choice")


def flatten_keys(table: dict, forms: tuple, prefix: str = "") -> dict:
    """``{dotted key: value form}``; unquoted TOML dotted keys arrive as nested tables."""
    out = {}
    for key, value in table.items():
        full = f"{prefix}{key}"
        if isinstance(value, dict) and not (set(value) & set(forms)):
            out.update(flatten_keys(value, forms, full + "."))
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


def grid_runs(grid: dict) -> list:
    entries = flatten_keys(grid, GRID_FORMS)
    if not entries:
        raise SweepSpecError("sweep [grid] is empty")
    columns = []
    for key, value in entries.items():
        parse_key(key)
        columns.append([(key, v) for v in _grid_values(key, value)])
    return [dict(combo) for combo in itertools.product(*columns)]


def list_runs(items) -> list:
    if not isinstance(items, list) or not items or not all(isinstance(i, dict) for i in items):
        raise SweepSpecError("sweep 'list' must be an array of tables ([[list]] entries)")
    runs = []
    for item in items:
        run = flatten_keys(item, ())
        for key in run:
            parse_key(key)
        runs.append(run)
    return runs


def random_runs(table: dict) -> list:
    table = dict(table)
    samples = table.pop("samples", None)
    seed = table.pop("seed", 0)
    if not _is_int(samples) or samples < 1:
        raise SweepSpecError(f"sweep [random] 'samples' = {samples!r} is invalid; allowed: an "
                             "integer >= 1")
    if not _is_int(seed) or seed < 0:
        raise SweepSpecError(f"sweep [random] 'seed' = {seed!r} is invalid; allowed: an integer >= 0")
    entries = flatten_keys(table, RANDOM_FORMS)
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
