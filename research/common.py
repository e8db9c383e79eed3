"""What the research scripts share: scenarios of issue 16 and in-process runs of them.

The runs are :func:`lic.experiment.run_scenario` on the in-process engine (the cores stepped
as the FMU master steps them, equal to it bit for bit, ``tests/test_master_paths.py``); the
per-trial measures are :func:`lic.metrics.trial_metrics`' (the true impedance error (36),
the one over the hold and the one from the measured signals). Nothing here computes a model:
the scripts call the package. Per-trial numbers go to ``research/results/NAME.json`` (not in
git).
"""
from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np

from lic.experiment import run_scenario
from lic.scenario import default_scenario, load_scenario

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
HARDWARE = HERE.parent / "examples" / "paper-hardware.toml"

NOISE = {"position_std": 1e-5, "velocity_std": 2e-3, "force_std": 0.5}
"""The issue's ``[noise]`` section."""


def noise_scenario(**overrides):
    """The default scenario with the issue's ``[noise]`` section (and ``overrides``)."""
    return default_scenario().with_overrides({"noise": NOISE, **overrides})


def hardware_scenario(**overrides):
    """examples/paper-hardware.toml (with ``overrides``, scenario sections)."""
    return load_scenario(str(HARDWARE), overrides or None)


def with_q(scenario, cutoff, order=None):
    """``scenario`` with ``controller.q_cutoff`` (a number or 3) and ``q_order``."""
    c = {"q_cutoff": cutoff}
    if order is not None:
        c["q_order"] = order
    return scenario.with_overrides({"controller": c})


def run(scenario, trials: int, keep_records: bool = False, progress: bool = False) -> dict:
    """``trials`` trials in-process: per-trial arrays ``rms_w`` (true (36)), ``rms_w_hold``,
    ``rms_w_measured``, each (trials run, 3); ``failure`` (a stopped trial) and ``records``."""
    start = time.perf_counter()
    result = run_scenario(scenario, trials=trials, engine="in-process", keep_records=keep_records,
                          progress=progress)
    m = result.metrics
    return {"rms_w": np.array([t["rms_impedance_error"] for t in m]).reshape(-1, 3),
            "rms_w_hold": np.array([t["rms_impedance_error_over_hold"] for t in m]).reshape(-1, 3),
            "rms_w_measured": np.array([t["rms_impedance_error_measured"] for t in m]).reshape(-1, 3),
            "failure": result.failure, "records": result.records,
            "wall_time_s": time.perf_counter() - start}


def save(name: str, out: dict, meta: dict) -> str:
    """Write a run's per-trial numbers to ``research/results/NAME.json``."""
    os.makedirs(RESULTS, exist_ok=True)
    path = RESULTS / f"{name}.json"
    doc = {"meta": meta, "failure": out["failure"],
           **{k: out[k].tolist() for k in ("rms_w", "rms_w_hold", "rms_w_measured")}}
    path.write_text(json.dumps(doc))
    return str(path)


def fmt(v, digits: int = 3) -> list:
    return np.round(np.asarray(v, dtype=float), digits).tolist()
