"""The results folder of a learning run.

* ``summary.json`` -- scenario, grid and per-trial measures; rewritten atomically after
  every trial, so it always describes the trials that finished;
* ``trials.h5`` -- HDF5 (h5py, or pandas with PyTables): a group ``trial_000`` ... per trial
  with datasets ``time`` (N,), ``X, Xdot, Xddot, F, T, m, z, w`` (N, 3) (``w`` is the
  impedance error (36)), and ``final_profile`` (N, 3), the learned feedforward;
* ``*.png`` -- the plots of :mod:`lic.plots`.
"""
from __future__ import annotations

import json
import os
from pathlib import Path
import tempfile

import h5py
import numpy as np

from .metrics import reference_on_grid, trial_impedance_error
from .scenario import Scenario
from .trial import SIGNALS

SUMMARY = "summary.json"
TIME_SERIES = "trials.h5"


def write_json_atomic(path: Path, document) -> None:
    """Write JSON to ``path`` via a temporary file, fsync and rename."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=".json", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            json.dump(document, fh, indent=2)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


class ResultsWriter:
    """Writes a results folder trial by trial."""

    def __init__(self, out_dir, scenario: Scenario, engine: str):
        self.dir = Path(out_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.scenario = scenario
        self.reference = reference_on_grid(scenario)
        self.summary = {
            "scenario": scenario.data,
            "engine": engine,
            "master": scenario.master,
            "step_size": scenario.grid.step_size,
            "samples": scenario.grid.samples,
            "trials": [],
        }
        self.h5_path = self.dir / TIME_SERIES
        with h5py.File(self.h5_path, "w") as h5:
            h5.attrs["step_size"] = scenario.grid.step_size
            h5.attrs["samples"] = scenario.grid.samples
            h5.attrs["signals"] = ",".join(SIGNALS + ("w",))
        write_json_atomic(self.dir / SUMMARY, self.summary)

    def add_trial(self, record, metrics: dict) -> None:
        w = trial_impedance_error(self.scenario, record, self.reference)
        with h5py.File(self.h5_path, "a") as h5:
            name = f"trial_{record.trial:03d}"
            if name in h5:
                del h5[name]
            g = h5.create_group(name)
            g.attrs["contact_height"] = record.contact_height
            g.attrs["completed"] = bool(record.completed)
            g.create_dataset("time", data=record.time)
            for signal, data in record.signals().items():
                g.create_dataset(signal, data=data)
            g.create_dataset("w", data=w)
        self.summary["trials"].append(metrics)
        write_json_atomic(self.dir / SUMMARY, self.summary)

    def finish(self, result) -> Path:
        with h5py.File(self.h5_path, "a") as h5:
            if "final_profile" in h5:
                del h5["final_profile"]
            h5.create_dataset("final_profile", data=result.final_profile)
        first, last = self.summary["trials"][0], self.summary["trials"][-1]
        self.summary["final"] = {
            "trials": len(self.summary["trials"]),
            "rms_impedance_error_ratio": (np.array(last["rms_impedance_error"])
                                          / np.array(first["rms_impedance_error"])).tolist(),
            "wall_time_s": result.wall_time_s,
        }
        write_json_atomic(self.dir / SUMMARY, self.summary)
        from .plots import plot_results
        plot_results(self.dir)
        return self.dir


def read_summary(out_dir) -> dict:
    with open(Path(out_dir) / SUMMARY, encoding="utf-8") as fh:
        return json.load(fh)


def read_trial(out_dir, trial: int) -> dict:
    """The time series of one trial as a dict of arrays."""
    with h5py.File(Path(out_dir) / TIME_SERIES, "r") as h5:
        g = h5[f"trial_{trial:03d}"]
        return {name: g[name][()] for name in g}
