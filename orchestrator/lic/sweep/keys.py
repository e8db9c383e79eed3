"""Dotted scenario keys of a sweep (``controller.beta[1]``) and setting them in scenario data.

:func:`parse_key` checks a key against :data:`lic.scenario.DEFAULT_SCENARIO` (``key[i]``
addresses joint ``i`` of a per-joint vector, from 1: z1, θ2, θ3); :func:`apply_values` sets
a run's values in a copy of the base scenario. Every message of :class:`SweepSpecError`
names the key and what is allowed.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass
import re

from ..scenario import DEFAULT_SCENARIO, ScenarioError

_KEY = re.compile(r"^([A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*)(?:\[(\d+)\])?$")


class SweepSpecError(ScenarioError):
    """A sweep spec is malformed (unknown key, bad value form, ...)."""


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
