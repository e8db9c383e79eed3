"""The plan of a sweep: one :class:`PlannedRun` per distinct scenario, with a stable id.

A run's id is a hash of its complete scenario (the base with the run's values, name
excluded), so re-running a spec into the same folder finds the runs already finished.
"""
from __future__ import annotations

from dataclasses import dataclass
import hashlib
import json

import numpy as np

from .keys import apply_values
from .spec import SweepSpec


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
