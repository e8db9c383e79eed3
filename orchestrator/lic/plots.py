"""Plots of a results folder, like the paper's Figs. 5-11.

They read the folder only through :mod:`lic.results.reader`, so they draw a finished run,
a running one or one copied from another machine alike, and write nothing but the PNGs:

* ``impedance_error.png`` -- the impedance error ``w`` (36) of the first and last trial
  (Figs. 5-7);
* ``trajectory_error.png`` -- ``X_d - X`` of the first and last trial (Figs. 8-10);
* ``contact_force.png`` -- the contact force ``f1`` (Fig. 11);
* ``rms_impedance_error.png`` -- the RMS of (36) per trial.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .metrics import reference_on_grid  # noqa: E402
from .results.reader import read_scenario, read_summary, read_trial, recorded_trials  # noqa: E402

JOINTS = ("joint one (z1) [N]", "joint two (θ2) [N m]", "joint three (θ3) [N m]")
ERROR_UNITS = ("z1 [m]", "θ2 [rad]", "θ3 [rad]")


def _first_last(out_dir, summary):
    trials = recorded_trials(summary)
    return read_trial(out_dir, trials[0]), read_trial(out_dir, trials[-1]), trials[0], trials[-1]


def plot_results(out_dir) -> list[Path]:
    """Write the PNG plots of a results folder; returns their paths."""
    out_dir = Path(out_dir)
    summary = read_summary(out_dir)
    first, last, k0, k1 = _first_last(out_dir, summary)
    paths = []

    def overlay(signal, ylabels, title, filename, column=None):
        fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
        for i, ax in enumerate(axes):
            for data, k, style in ((first, k0, "-"), (last, k1, "-")):
                ax.plot(data["time"], signal(data)[:, i], style, lw=1, label=f"trial {k}")
            ax.set_ylabel(ylabels[i])
            ax.grid(True, alpha=0.3)
        axes[0].legend(loc="upper right")
        axes[0].set_title(title)
        axes[-1].set_xlabel("time [s]")
        fig.tight_layout()
        path = out_dir / filename
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)

    overlay(lambda d: d["w"], JOINTS, "Impedance error (36), first and last trial (Figs. 5-7)",
            "impedance_error.png")
    xd = reference_on_grid(read_scenario(summary))[0]
    overlay(lambda d: xd - d["X"], ERROR_UNITS,
            "Reference trajectory error X_d - X, first and last trial (Figs. 8-10)",
            "trajectory_error.png")

    fig, ax = plt.subplots(figsize=(8, 3.5))
    for data, k in ((first, k0), (last, k1)):
        ax.plot(data["time"], data["F"][:, 0], lw=1, label=f"trial {k}")
    paths.append(_finish(fig, ax, out_dir / "contact_force.png", "time [s]", "contact force f1 [N]",
                         "Contact force (Fig. 11)"))

    trials = recorded_trials(summary)
    rms = np.array([t["rms_impedance_error"] for t in summary["trials"]])
    fig, ax = plt.subplots(figsize=(7, 4))
    for i, label in enumerate(("z1 [N]", "θ2 [N m]", "θ3 [N m]")):
        ax.semilogy(trials, rms[:, i], "o-", ms=3, label=label)
    paths.append(_finish(fig, ax, out_dir / "rms_impedance_error.png", "trial k",
                         "RMS impedance error w_k", "RMS impedance error (36) per trial"))
    return paths


def _finish(fig, ax, path: Path, xlabel: str, ylabel: str, title: str) -> Path:
    """Label a one-axis figure, save it as PNG and close it."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
