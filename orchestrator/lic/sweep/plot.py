"""The plot of a sweep, ``sweep.png``: the final RMS impedance error (36) against the
varied parameters (lines for one, heat maps for a grid of two, per run otherwise), every
axis with its unit (:func:`key_label`) and a title that says what was swept."""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from .outcome import JOINT_NAMES

PLOT_FILE = "sweep.png"

SHOWN_JOINTS = ("z1", "θ2", "θ3")
"""The joints as the plot names them (the table's columns: :data:`JOINT_NAMES`)."""

KEY_UNITS = {
    "trial.step_size": "s", "trial.samples": "samples", "trial.trials": "trials", "trial.seed": "",
    "controller.inertia": ("kg", "kg m²"), "controller.damping": ("N s/m", "N m s/rad"),
    "controller.stiffness": ("N/m", "N m/rad"), "controller.k1": ("N s/m", "N m s/rad"),
    "controller.a": "1/s", "controller.alpha": "1/s", "controller.beta": "-",
    "controller.lead": "samples", "controller.axes": "axes", "controller.units": "", "controller.torque_limit": ("N", "N m"),
    "controller.divergence_bound": ("N", "N m"),
    "trajectory.z_start": "m", "trajectory.z_depth": "m", "trajectory.z_down_time": "s",
    "trajectory.z_up_time": "s", "trajectory.theta_move_time": "s",
    "trajectory.theta2_start": "rad", "trajectory.theta2_end": "rad",
    "trajectory.theta3_start": "rad", "trajectory.theta3_end": "rad",
    "robot.m1": "kg", "robot.m2": "kg", "robot.m3": "kg", "robot.a2": "m", "robot.a3": "m",
    "robot.gravity": "m/s²", "robot.viscous_friction": ("N s/m", "N m s/rad"),
    "robot.coulomb_friction": ("N", "N m"), "robot.coulomb_velocity": "m/s",
    "robot.substeps": "sub-steps per sample", "robot.tolerance": ("m", "rad"),
    "environment.contact_stiffness": "N/m", "environment.contact_height": "m",
    "environment.contact_height_variation": "m", "environment.contact_damping": "N s/m",
    "noise.position_std": ("m", "rad"), "noise.velocity_std": ("m/s", "rad/s"),
    "noise.force_std": "N",
    "controller.q_cutoff": "Hz", "controller.q_order": "-",
    "sensors.position_resolution": ("m", "rad"), "sensors.encoder_pulses_per_revolution": "-",
    "sensors.encoder_quadrature": "-", "sensors.encoder_gear_ratio": "-",
    "sensors.velocity_cutoff": "Hz", "sensors.force_bias": ("N", "N m"),
    "sensors.force_noise_std": ("N", "N m"), "sensors.force_cutoff": "Hz",
    "sensors.force_measured": "",
}
"""Units of the scenario keys (docs/scenario.md); a pair is (z1, θ2 and θ3); "" for none."""


def key_label(key: str) -> str:
    """An axis label for a swept key: ``controller.beta[1] (z1) [-]``,
    ``environment.contact_stiffness [N/m]``; the key alone when its unit is not known."""
    match = re.fullmatch(r"(.*?)\[(\d+)\]", key)
    base, index = (match.group(1), int(match.group(2))) if match else (key, None)
    unit = KEY_UNITS.get(base)
    joint = f" ({SHOWN_JOINTS[index - 1]})" if index and 1 <= index <= 3 else ""
    if isinstance(unit, tuple):
        unit = unit[0] if index == 1 else unit[1] if index else f"{unit[0]} (z1), {unit[1]} (θ)"
    return f"{key}{joint} [{unit}]" if unit else key


def plot_sweep(table, parameters, path, name: str | None = None) -> Path | None:
    """Final RMS impedance error against the varied parameters.

    One varied parameter: lines (one per joint) over its values; two on a grid: a heat map
    per joint; otherwise (more parameters, or random samples): the final error per run.
    Failed runs are marked with a cross. The title names the sweep (``name``) and what it
    varied. Returns ``path``, or ``None`` for an empty table.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    if table is None or not len(table):
        return None
    path = Path(path)
    labels = ("z1 [N]", "θ2 [N m]", "θ3 [N m]")   # the impedance error (36) per joint
    final = np.column_stack([table[f"rms_last_{j}"].to_numpy(dtype=float) for j in JOINT_NAMES])
    ok = (table["status"] == "ok").to_numpy()
    params = [p for p in parameters if p in table.columns]
    numeric = [p for p in params if _numeric(table[p])]
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.6), layout="constrained")
    if len(params) == 1:
        key = params[0]
        x = table[key].to_numpy(dtype=float) if key in numeric else np.arange(len(table))
        order = np.argsort(x, kind="stable")
        for j, ax in enumerate(axes):
            ax.plot(x[order][ok[order]], final[order, j][ok[order]], "o-", label="ok")
            ax.set_xlabel(key_label(key))
            if key not in numeric:
                ax.set_xticks(x, table[key].astype(str), rotation=30)
            _log_y(ax, final[ok, j])
            _mark_failed(ax, x[~ok], final[~ok, j])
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
            ax.set_xlabel(key_label(px))
            ax.set_ylabel(key_label(py))
            if norm is None and finite.size and finite.max() - finite.min() < 1e-6 * finite.max():
                im.set_clim(finite.min() * (1 - 1e-3), finite.max() * (1 + 1e-3))  # all alike
            fig.colorbar(im, ax=ax, format=None if norm is not None else "%.4g",
                         label=f"RMS w, last trial {labels[j]}")
    else:
        x = table["index"].to_numpy(dtype=float)
        for j, ax in enumerate(axes):
            ax.plot(x[ok], final[ok, j], "o", label="ok")
            ax.set_xlabel("run index (see the table for its parameters)")
            _log_y(ax, final[ok, j])
            _mark_failed(ax, x[~ok], final[~ok, j])
    for j, ax in enumerate(axes):
        ax.set_title(f"final RMS impedance error, {labels[j]}")
        if len(params) != 2 or not ax.images:
            ax.set_ylabel(f"RMS w, last trial {labels[j]}")
            ax.grid(True, alpha=0.3)
    failed = int((~ok).sum())
    swept = ", ".join(key_label(p) for p in params) or "no parameter"
    runs = f"{len(table)} runs, {failed} failed (×)" if failed else f"{len(table)} runs"
    fig.suptitle(f"sweep {name + ': ' if name else ''}final RMS impedance error (36) over "
                 f"{swept}; {runs}")
    handles, names = axes[0].get_legend_handles_labels()
    if "failed" in names:   # under the axes, never over the data
        fig.legend(handles, names, loc="outside lower center", ncol=len(names), fontsize=8,
                   frameon=False)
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
        ax.plot(x, np.where(np.isnan(y), base, y), "rx", markersize=10, label="failed",
                clip_on=False)
        ax.set_ylim(bottom=base)


def _log_y(ax, values):
    """A log scale for values over more than a factor 20; values alike to 1e-6 on a band of
    ±0.1 % around them (their round-off would otherwise fill the axis with digits)."""
    ax.ticklabel_format(axis="y", useOffset=False)
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values) & (values > 0)]
    if values.size and values.max() / values.min() > 20:
        ax.set_yscale("log")
    elif values.size and values.max() - values.min() <= 1e-6 * values.max():
        middle = float(np.mean(values))
        ax.set_ylim(middle * (1 - 1e-3), middle * (1 + 1e-3))
        ax.text(0.02, 0.04, "all runs alike (to 1e-6)", transform=ax.transAxes, fontsize=8,
                color="0.3")
