"""Plots of a results folder, like the paper's Figs. 5-11.

They read the folder only through :mod:`lic.results.reader`, so they draw a finished run,
a running one or one copied from another machine alike, and write nothing but the PNGs
(:data:`PLOTS`). Each draws a set of trials (:func:`select_trials`; default
:func:`default_trials`: 0, 1, 5, 10, ..., last), coloured from dark (early) to light (late):

* ``impedance_error.png`` -- the impedance error ``w`` (36) per joint (Figs. 5-7): left the
  trials together, on a scale set by the bulk of the data (what lies beyond, such as trial
  0's start, is shaded and its extremes are written above the panel), right the last of
  them at its own scale;
* ``trajectory_error.png`` -- ``X_d - X`` in mm and mrad (Figs. 8-10), laid out the same;
* ``trajectory.png`` -- ``X`` against the reference ``X_d`` (33), with the plane ``X_s``;
* ``feedforward.png`` -- the learned feedforward ``m_k`` (14) each trial used, and the
  profile the run ended with;
* ``contact_force.png`` -- the z axis against the plane height ``X_s`` of each trial, and the
  contact force ``f1`` with the contact onset marked (Fig. 11);
* ``rms_impedance_error.png`` -- the RMS of (36) per trial, log scale.

Legends sit outside the axes. ``lic plot DIR`` draws them again for any set of trials.
A run of ``n`` task axes (a robot plant: ``x, y, z, φx, φy, φz``) has ``n`` rows, each with
its unit; its contact figure shows the tool along the plane's normal ``n · p`` and the
push ``|F|``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import matplotlib
import numpy as np
from lic_controller.parameters import ParameterError
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import MaxNLocator

from .metrics import contact_coordinate, contact_force
from .results.reader import (read_final_profile, read_reference, read_scenario,
                             read_summary, read_trial, series_trials)

PLOTS = ("impedance_error.png", "trajectory_error.png", "trajectory.png", "feedforward.png",
         "contact_force.png", "rms_impedance_error.png")
"""The files :func:`plot_results` writes, in order."""

JOINTS = ("z1", "θ2", "θ3")
"""Joint names as the figures (and the console tables) show them."""

FORCE_UNITS = ("N", "N m", "N m")
"""Units of (36), ``m_k`` and ``T`` per joint."""

ERROR_SCALE, ERROR_UNITS = 1e3, ("mm", "mrad", "mrad")
"""Trajectory errors as the console prints them."""

MAX_CURVES = 8
"""At most this many trials in the default set (:func:`default_trials`)."""

DPI = 100

PNG_COMPRESSION = 3
"""zlib level of the PNGs: 3 encodes in about 30 % less time than PIL's default 6, for
files about 10 % larger (lossless either way)."""


def default_trials(recorded, max_curves: int = MAX_CURVES) -> list[int]:
    """The trials drawn by default: all if there are at most ``max_curves``, otherwise the
    first two, every ``s``-th (``s`` = 5, 10, 20, 50, ... the smallest that keeps the set at
    ``max_curves``) and the last: ``0, 1, 5, 10, 15, 20, 25, 29`` for 30 trials."""
    recorded = sorted(int(k) for k in recorded)
    if len(recorded) <= max_curves:
        return recorded
    ends = {recorded[0], recorded[1], recorded[-1]}
    for step in _nice_steps():
        middle = {k for k in recorded if k % step == 0} - ends
        if len(middle) <= max_curves - len(ends):
            return sorted(ends | middle)
    raise AssertionError("unreachable")


def _nice_steps():
    """5, 10, 20, 50, 100, 200, ..."""
    scale = 1
    while True:
        yield from (5 * scale, 10 * scale, 20 * scale)
        scale *= 10


def select_trials(recorded, wanted=None, name: str = "trials") -> list[int]:
    """The trials to draw, in order.

    Parameters
    ----------
    recorded : sequence of int
        The trials whose time series the folder keeps (:func:`lic.results.series_trials`).
    wanted : sequence of int or "last", optional
        Trial numbers, ``"last"`` for the last recorded one; default :func:`default_trials`.
    name : str
        The parameter's name in the error message (``--trials`` for the command line).

    Raises
    ------
    ParameterError
        A trial the folder does not hold, or an empty selection.
    """
    recorded = sorted(int(k) for k in recorded)
    if not recorded:
        raise ParameterError(name, wanted, "a folder with at least one recorded trial")
    if wanted is None:
        return default_trials(recorded)
    allowed = f"trials {recorded[0]} .. {recorded[-1]} of this run, or 'last'"
    if len(recorded) != recorded[-1] - recorded[0] + 1:
        allowed = f"trials whose time series the folder keeps {recorded}, or 'last'"
    chosen = set()
    for item in wanted:
        if isinstance(item, str) and item.strip().lower() == "last":
            chosen.add(recorded[-1])
            continue
        if isinstance(item, bool) or not isinstance(item, (int, np.integer)) or item not in recorded:
            raise ParameterError(name, item, allowed)
        chosen.add(int(item))
    if not chosen:
        raise ParameterError(name, list(wanted), f"at least one of the {allowed}")
    return sorted(chosen)


@dataclass
class _Run:
    """What the figures draw, read once from the folder."""

    summary: dict
    recorded: list    # the trials whose time series the folder keeps
    trials: list
    data: dict        # trial -> read_trial(...)
    xd: np.ndarray    # (N, n)
    heights: dict     # trial -> contact height X_s [m]
    final: np.ndarray | None
    scenario: object = None   # lic.scenario.Scenario of the run
    figures: dict = field(default_factory=dict)   # figures to draw again, by shape (_figure)

    @property
    def n(self) -> int:
        return self.xd.shape[1]

    @property
    def names(self) -> tuple:
        """The axes as the figures show them (z1, θ2, θ3; x, ..., φz)."""
        return self.scenario.axis_labels if self.scenario is not None else JOINTS

    @property
    def units(self) -> tuple:
        """Per axis ``"m"`` or ``"rad"``."""
        return self.scenario.units if self.scenario is not None else ("m", "rad", "rad")

    @property
    def force_units(self) -> tuple:
        return tuple("N" if u == "m" else "N m" for u in self.units)

    @property
    def error_units(self) -> tuple:
        return tuple("mm" if u == "m" else "mrad" for u in self.units)

    @property
    def word(self) -> str:
        """What the rows are: the SCARA's joints (J = I) or a robot's task axes."""
        return "joint" if self.scenario is None or self.scenario.plant == "scara" else "axis"

    @property
    def height(self) -> float:
        """Figure height for ``n`` rows [in]."""
        return 8.4 if self.n <= 3 else 2.3 * self.n

    @property
    def time(self) -> np.ndarray:
        return self.data[self.trials[0]]["time"]

    @property
    def colours(self) -> dict:
        shades = matplotlib.colormaps["plasma"](np.linspace(0.0, 0.82, max(len(self.trials), 2)))
        return {k: shades[i] for i, k in enumerate(self.trials)}

    @property
    def last(self) -> int:
        return self.trials[-1]


def _read(out_dir: Path, trials) -> _Run:
    summary = read_summary(out_dir)
    recorded = series_trials(out_dir)   # the trials whose time series the folder keeps
    chosen = select_trials(recorded, trials)
    heights = {m["trial"]: m.get("contact_height") for m in summary["trials"]}
    return _Run(summary, recorded, chosen, {k: read_trial(out_dir, k) for k in chosen},
                read_reference(out_dir, summary), heights, read_final_profile(out_dir),
                read_scenario(summary))


def plot_results(out_dir, trials=None, out=None, figures=None) -> list[Path]:
    """Write the plots of a results folder (:data:`PLOTS`).

    Parameters
    ----------
    out_dir : path
        The results folder (read through :mod:`lic.results.reader`).
    trials : sequence of int or "last", optional
        The trials to draw (:func:`select_trials`); default :func:`default_trials`.
    out : path, optional
        Where to write the PNGs (created); default ``out_dir``.
    figures : sequence of str, optional
        Names of :data:`PLOTS` to draw, in this order (default: all).

    Returns
    -------
    list of Path
        The files written, in the order of :data:`PLOTS` (or of ``figures``).
    """
    out_dir = Path(out_dir)
    target = Path(out) if out is not None else out_dir
    run = _read(out_dir, trials)
    target.mkdir(parents=True, exist_ok=True)
    draw = dict(zip(PLOTS, (_impedance_error, _trajectory_error, _trajectory, _feedforward,
                            _contact_force, _rms_per_trial)))
    return [draw[name](run, target / name) for name in (PLOTS if figures is None else figures)]


def serve() -> None:
    """The helper process of :class:`lic.plot_helpers.PlotHelper`: matplotlib's fonts and
    caches loaded by a small figure drawn off screen, then one request read from standard
    input (a JSON line: ``out_dir``, ``trials``, ``out`` and ``shares``, lists of names of
    :data:`PLOTS`), each share after the first drawn by a fork of this process, and the
    answer written as a JSON line: ``files`` (``[name, path]`` of every figure drawn; a
    share that failed is missing) and ``order`` (:data:`PLOTS`)."""
    import io
    import json
    import os
    import signal
    import sys

    signal.signal(signal.SIGINT, signal.SIG_IGN)    # the run's Ctrl-C is the parent's
    fig = Figure(figsize=(2, 1), dpi=DPI)
    FigureCanvasAgg(fig)
    fig.add_subplot().plot([0.0, 1.0])
    fig.savefig(io.BytesIO(), format="png")
    line = sys.stdin.readline()
    if not line:
        os._exit(0)
    request = json.loads(line)

    def draw(share) -> list:
        try:
            return [[name, str(path)] for name, path in zip(share, plot_results(
                request["out_dir"], request["trials"], request["out"], figures=share))]
        except Exception:  # noqa: BLE001 - the parent draws the share again and says why
            return []

    first, *others = request["shares"]
    forks = []
    for share in others:
        read_end, write_end = os.pipe()
        pid = os.fork()
        if pid == 0:                                 # the copy: one share, then gone
            os.close(read_end)
            with os.fdopen(write_end, "w", encoding="utf-8") as fh:
                fh.write(json.dumps(draw(share)))
            os._exit(0)
        os.close(write_end)
        forks.append((pid, read_end))
    files = draw(first)
    for pid, read_end in forks:
        with os.fdopen(read_end, encoding="utf-8") as fh:
            text = fh.read()
        os.waitpid(pid, 0)
        files += json.loads(text) if text else []
    sys.stdout.write(json.dumps({"files": files, "order": list(PLOTS)}) + "\n")
    sys.stdout.flush()
    os._exit(0)                 # every PNG is closed; nothing else to tear down


# -- the figures -------------------------------------------------------------------------

def _impedance_error(run: _Run, path: Path) -> Path:
    return _overlay_and_last(run, path, lambda d: d["w"], (1.0,) * run.n, run.force_units,
                             "w", f"Impedance error w (36) per {run.word} (Figs. 5-7)")


def _trajectory_error(run: _Run, path: Path) -> Path:
    return _overlay_and_last(run, path, lambda d: run.xd - d["X"], (ERROR_SCALE,) * run.n,
                             run.error_units, "X_d - X",
                             f"Trajectory error X_d - X per {run.word} (Figs. 8-10)")


def _overlay_and_last(run: _Run, path: Path, signal, scales, units, symbol: str, title: str) -> Path:
    """Every axis: the trials together (left, bulk scale) and the last alone (right)."""
    fig, axes = _figure(run, 12, run.height, run.n, 2, top=_SUPTITLE + _TITLE, hspace=_TITLE + 0.1,
                        wspace=_LEFT + 0.1, legend_rows=_legend_rows(12, len(run.trials)),
                        width_ratios=[1.9, 1])
    t, colours = run.time, run.colours
    for i in range(run.n):
        left, right = axes[i]
        curves = {k: signal(run.data[k])[:, i] * scales[i] for k in run.trials}
        start = start_transient(curves)
        _trial_curves(left, t, curves, colours, run.last)
        left.set_title(_clip_start(left, t, curves, start, units[i]), fontsize=8, loc="left", y=1.0,
                       color="0.3")
        y = curves[run.last]
        right.plot(t, y, lw=1.2, color=colours[run.last])
        right.axhline(0.0, color="0.5", lw=0.6)
        note = _clip_start(right, t, {run.last: y}, start, units[i])
        right.set_title("; ".join(filter(None, (f"RMS {np.sqrt(np.mean(y ** 2)):.3g} {units[i]}",
                                                note))), fontsize=8, loc="left", y=1.0, color="0.3")
        for ax in (left, right):
            ax.set_ylabel(f"{symbol}  {run.names[i]} [{units[i]}]")
            ax.grid(True, alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("time t [s]")
    _suptitle(fig, f"{title}; right: trial {run.last} at its own scale")
    _legend_below(fig, *_trial_handles(run, "trial {}"))
    return _save(fig, path)


def _trajectory(run: _Run, path: Path) -> Path:
    if run.word == "joint":
        title = ("Joint positions X against the reference X_d (33); z1 with the plane X_s "
                 "of each trial (dotted)")
    axis = _contact_axis(run)
    if run.word != "joint":
        title = ("Task-space position X (tool point [mm], rotation vector from the start "
                 "[rad]) against the reference X_d"
                 + (f";\n{run.names[axis]} with the plane X_s of each trial (dotted)"
                    if axis is not None else ""))
    lines = title.count("\n") + 1
    reference = "reference X_d (33)" if run.word == "joint" else "reference X_d"
    handles, labels = _trial_handles(run, "trial {}")
    handles.append(Line2D([], [], color="k", ls="--", lw=1.1))
    labels.append(reference)
    if axis is not None:
        handles.append(_PLANE_HANDLE())
        labels.append(_PLANE_LABEL)
    fig, axes = _figure(run, 10, run.height, run.n, 1, top=_SUPTITLE * lines,
                        legend_rows=_legend_rows(10, len(labels)))
    axes = axes[:, 0]
    t, colours = run.time, run.colours
    scales = tuple(1e3 if u == "m" else 1.0 for u in run.units)
    units = tuple("mm" if u == "m" else "rad" for u in run.units)
    for i, ax in enumerate(axes):
        _trial_curves(ax, t, {k: run.data[k]["X"][:, i] * scales[i] for k in run.trials},
                      colours, run.last)
        ax.plot(t, run.xd[:, i] * scales[i], "k--", lw=1.1)
        ax.set_ylabel(f"{run.names[i]} [{units[i]}]")
        ax.grid(True, alpha=0.3)
    if axis is not None:
        _plane_heights(axes[axis], run, 1e3)
    axes[-1].set_xlabel("time t [s]")
    _suptitle(fig, title)
    _legend_below(fig, handles, labels)
    return _save(fig, path)


def _contact_axis(run: _Run):
    """The axis the plane's normal is (z1 for the SCARA; a robot's x, y or z when its normal
    is one of them), or None."""
    if run.scenario is None or run.scenario.plant == "scara":
        return 0
    normal = np.asarray(run.scenario.environment.normal)
    hits = np.flatnonzero(np.abs(normal) == 1.0)
    return int(hits[0]) if hits.size == 1 and normal[hits[0]] > 0 else None


def _feedforward(run: _Run, path: Path) -> Path:
    handles, labels = _trial_handles(run, "m_{}")
    if run.final is not None:
        handles.append(Line2D([], [], color="k", ls="--", lw=1.0))
        labels.append(f"final_profile: m after trial {run.recorded[-1]}")
    fig, axes = _figure(run, 10, run.height, run.n, 1, legend_rows=_legend_rows(10, len(labels)))
    axes = axes[:, 0]
    t, colours = run.time, run.colours
    for i, ax in enumerate(axes):
        _trial_curves(ax, t, {k: run.data[k]["m"][:, i] for k in run.trials}, colours, run.last)
        if run.final is not None:
            ax.plot(t, run.final[:, i], "k--", lw=1.0)
        ax.set_ylabel(f"m {run.names[i]} [{run.force_units[i]}]")
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time t [s]")
    _suptitle(fig, "Learned feedforward m_k (14) used in trial k (m_0 = 0: feedback only)")
    _legend_below(fig, handles, labels)
    return _save(fig, path)


def _contact_force(run: _Run, path: Path) -> Path:
    fig, axes = _figure(run, 12, 6.4, 2, 1, top=_SUPTITLE + _TITLE, hspace=_TITLE + 0.15,
                        height_ratios=[1, 1.3])
    top, bottom = axes[:, 0]
    t, colours = run.time, run.colours
    scara = run.word == "joint"
    along = (lambda x: x[:, 0]) if run.scenario is None else (
        lambda x: contact_coordinate(run.scenario, x))
    push = (lambda f: f[:, 0]) if run.scenario is None else (
        lambda f: contact_force(run.scenario, f))
    coordinate = "z1" if scara else "n · p"
    top.plot(t, along(run.xd) * 1e3, "k--", lw=1.1)
    handles = [Line2D([], [], color="k", ls="--", lw=1.1), _PLANE_HANDLE()]
    labels = ["reference z1_d (33)" if scara else "reference n · p_d", _PLANE_LABEL]
    forces, onsets = {}, {}
    for k in run.trials:
        forces[k] = f = push(run.data[k]["F"])
        handles.append(Line2D([], [], color=colours[k], lw=1.7 if k == run.last else 1.0))
        labels.append(_contact_label(k, t, f, run.heights.get(k)))
        touching = np.flatnonzero(f > 0.0)
        if touching.size:
            onsets[k] = t[touching[0]]
    _trial_curves(top, t, {k: along(run.data[k]["X"]) * 1e3 for k in run.trials}, colours,
                  run.last)
    _trial_curves(bottom, t, forces, colours, run.last)
    for ax in (top, bottom):
        _onset_lines(ax, onsets, colours)
    if onsets:
        bottom.scatter(list(onsets.values()), np.zeros(len(onsets)), marker="v", s=49,
                       c=[colours[k] for k in onsets], clip_on=False, zorder=4)
    _plane_heights(top, run, 1e3)
    top.set_ylabel(f"{coordinate} [mm]")
    if scara:
        top.set_title("z axis and the plane height X_s of each trial (dotted); contact while "
                      "z1 < X_s", fontsize=9, loc="left", y=1.0)
        bottom.set_ylabel("contact force f1 [N]")
    else:
        normal = ", ".join(f"{v:g}" for v in run.scenario.environment.normal)
        top.set_title(f"the tool point along the plane's normal n = [{normal}] and the plane "
                      "height X_s of each trial (dotted); contact while n · p < X_s",
                      fontsize=9, loc="left", y=1.0)
        bottom.set_ylabel("contact force |F| [N]")
    bottom.set_title("contact force; ▼ and the vertical dotted line: contact onset",
                     fontsize=9, loc="left", y=1.0)
    bottom.set_xlabel("time t [s]")
    for ax in (top, bottom):
        ax.grid(True, alpha=0.3)
    _suptitle(fig, "Contact with the plane (Fig. 11)")
    _legend_right(fig, handles, labels, fontsize=8, title="trial: plane X_s, contact",
                  title_fontsize=8)
    return _save(fig, path)


def _rms_per_trial(run: _Run, path: Path) -> Path:
    rms = np.array([m["rms_impedance_error"] for m in run.summary["trials"]])
    trials = [m["trial"] for m in run.summary["trials"]]   # every recorded trial's measures
    fig, axes = _figure(run, 9, 4.6, 1, 1, top=_SUPTITLE + _TITLE)
    ax = axes[0, 0]
    for i in range(run.n):
        ax.semilogy(trials, rms[:, i], "o-" if len(trials) <= 200 else "-", ms=3,
                    label=f"{run.names[i]} [{run.force_units[i]}]")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))   # trials, not 0.25 of one
    ax.set_xlabel("trial k")
    ax.set_ylabel("RMS of w_k (36) [N, N m]")
    ax.grid(True, which="both", alpha=0.3)
    ratio = rms[-1] / rms[0]
    ax.set_title("last / first trial: " + ", ".join(f"{run.names[i]} {ratio[i]:.3g}"
                                                     for i in range(run.n)),
                 fontsize=9, loc="left", y=1.0)
    _suptitle(fig, "RMS impedance error (36) per trial")
    _legend_right(fig, *ax.get_legend_handles_labels(), fontsize=9)
    return _save(fig, path)


# -- layout ------------------------------------------------------------------------------
# The figures sit at fixed margins [in] instead of matplotlib's constrained layout, which
# measured every tick label of every axes twice per figure (40 % of the plots' time).
# The margins hold the y label and tick labels of up to 8 characters (``−0.00025``, 0.5 in;
# matplotlib writes smaller or larger numbers with an offset or a power of ten), and the
# axes' titles and x and y labels sit at fixed places too; only the legends beside the axes
# are measured (their text alone).

_LEFT = 0.95       # tick labels and the y label left of an axes
_RIGHT = 0.25
_BOTTOM = 0.5      # tick labels and the x label under the lowest axes
_SUPTITLE = 0.32   # a line of the figure's title
_TITLE = 0.22      # an axes' own title (fontsize 8-9)
_ROW_GAP = 0.14
_YLABEL = 0.27     # from the left margin's edge to the y label's side towards the axes
_XLABEL = 0.29     # from an axes' lower edge to its x label's top
_LEGEND_ROW = 0.2  # a row of the legend under the axes (fontsize 9)


def _figure(run: _Run, width: float, height: float, rows: int, cols: int, *,
            top: float = _SUPTITLE, hspace: float = _ROW_GAP, wspace: float = 0.0,
            legend_rows: int = 0, **grid):
    """A figure of ``rows`` x ``cols`` axes (shared x) at fixed margins [in]; ``legend_rows``
    rows of legend fit under them. Returns the figure and the (rows, cols) axes.

    A figure of a shape drawn before (impedance and trajectory error; trajectory and
    feedforward) is that one emptied (:func:`_emptied`): its axes and their ticks, most of
    a figure's cost, are made once."""
    key = (width, height, rows, cols, top, hspace, wspace, legend_rows, repr(sorted(grid.items())))
    if key in run.figures:
        fig, axes = run.figures[key]
        return _emptied(fig), axes
    fig = Figure(figsize=(width, height), dpi=DPI)
    FigureCanvasAgg(fig)
    bottom = _BOTTOM + (legend_rows * _LEGEND_ROW + 0.12 if legend_rows else 0.0)
    inner_w, inner_h = width - _LEFT - _RIGHT, height - top - bottom
    axes = fig.subplots(rows, cols, sharex=True, squeeze=False, gridspec_kw=dict(
        left=_LEFT / width, right=1.0 - _RIGHT / width, top=1.0 - top / height,
        bottom=bottom / height,
        wspace=wspace / ((inner_w - (cols - 1) * wspace) / cols),
        hspace=hspace / ((inner_h - (rows - 1) * hspace) / rows), **grid))
    run.figures[key] = fig, axes
    return fig, axes


def _emptied(fig):
    """``fig`` without what was drawn on it: legends, curves, shading, titles, labels; its
    axes scale to the data again."""
    for legend in list(fig.legends):
        legend.remove()
    for ax in fig.axes:
        for artist in [*ax.lines, *ax.collections, *ax.patches, *ax.texts]:
            artist.remove()
        for loc in ("left", "center", "right"):
            ax.set_title("", loc=loc)
        ax.set_xlabel("")
        ax.set_ylabel("")
        ax.relim()
        ax.set_autoscale_on(True)
    return fig


def _suptitle(fig, text: str) -> None:
    fig.suptitle(text, y=1.0 - 0.06 / fig.get_figheight(), va="top")


def _legend_rows(width: float, entries: int) -> int:
    per_row = max(1, int(width / 1.45))
    return -(-entries // per_row)


def _legend_below(fig, handles, labels) -> None:
    """One legend for the figure, under its axes (never over the data): the room
    :func:`_figure` left for ``_legend_rows`` rows."""
    rows = _legend_rows(fig.get_figwidth(), len(labels))
    fig.legend(handles, labels, loc="lower center", bbox_to_anchor=(0.5, 0.0),
               ncol=-(-len(labels) // rows), fontsize=9, frameon=False)


def _legend_right(fig, handles, labels, **style) -> None:
    """One legend at the figure's upper right; the axes shrink to leave it its width."""
    legend = fig.legend(handles, labels, loc="upper right", bbox_to_anchor=(1.0, 1.0), **style)
    width = legend.get_window_extent(fig.canvas.get_renderer()).width / fig.dpi
    grid = fig.axes[0].get_subplotspec().get_gridspec()
    grid.right = 1.0 - (width + 0.15) / fig.get_figwidth()
    for ax in fig.axes:
        ax.set_position(ax.get_subplotspec().get_position(fig))


def _trial_curves(ax, t, curves: dict, colours: dict, last: int) -> None:
    """The trials' curves as one collection (one artist, not one per trial), the last on top
    and thicker."""
    order = [k for k in curves if k != last] + [k for k in curves if k == last]
    ax.add_collection(LineCollection(
        [np.column_stack((t, curves[k])) for k in order], colors=[colours[k] for k in order],
        linewidths=[1.7 if k == last else 1.0 for k in order], zorder=2))
    ax.autoscale_view()


def _trial_handles(run: _Run, label: str):
    """Legend entries for the trials' curves of :func:`_trial_curves`."""
    return ([Line2D([], [], color=run.colours[k], lw=1.7 if k == run.last else 1.0)
             for k in run.trials], [label.format(k) for k in run.trials])


def _onset_lines(ax, onsets: dict, colours: dict) -> None:
    """Each trial's contact onset as a vertical dotted line (one collection)."""
    if onsets:
        ax.add_collection(LineCollection(
            [((x, 0.0), (x, 1.0)) for x in onsets.values()], transform=ax.get_xaxis_transform(),
            colors=[colours[k] for k in onsets], linewidths=0.7, linestyles=":"), autolim=False)


# -- pieces ------------------------------------------------------------------------------

def start_transient(curves: dict) -> int:
    """Samples at the start of a trial in which the curves go far beyond their bulk (trial
    0's feedback-only start: the z axis released under gravity), or 0.

    The bulk is each curve's 1st-99th percentile; the start counts if the curves reach more
    than twice as far and leave that range at the first sample; it ends where they have
    stayed inside it for 1 % of the trial (at least 5 samples).
    """
    values = np.stack(list(curves.values()))
    lo = float(np.percentile(values, 1, axis=1).min())
    hi = float(np.percentile(values, 99, axis=1).max())
    span = hi - lo if hi > lo else max(abs(hi), 1e-12)
    if values.max() - values.min() <= 2.0 * span:
        return 0
    lo, hi = lo - 0.1 * span, hi + 0.1 * span
    outside = ((values < lo) | (values > hi)).any(axis=0)
    if not outside[0]:
        return 0
    calm = max(5, values.shape[1] // 100)
    end, quiet = 0, 0
    for j, out in enumerate(outside):
        if out:
            end, quiet = j + 1, 0
        else:
            quiet += 1
            if quiet >= calm:
                break
    return end


def _clip_start(ax, t, curves: dict, start: int, unit: str) -> str:
    """Scale ``ax`` to the curves after the first ``start`` samples and shade those; returns
    the note of the extremes left off the scale ("" if nothing is)."""
    if start <= 0 or start >= len(t):
        return ""
    rest = np.concatenate([y[start:] for y in curves.values()])
    lo, hi = float(rest.min()), float(rest.max())
    pad = 0.06 * (hi - lo if hi > lo else max(abs(hi), 1e-12))
    lo, hi = lo - pad, hi + pad
    peaks = []
    for pick in (max, min):
        k, value = pick(((k, pick(y[:start])) for k, y in curves.items()), key=lambda kv: kv[1])
        if value > hi or value < lo:
            peaks.append(f"{value:+.3g}" + (f" (trial {k})" if len(curves) > 1 else ""))
    if not peaks:
        return ""
    ax.set_ylim(lo, hi)
    ax.axvspan(t[0], t[start - 1], color="0.88", zorder=0)
    return f"0-{t[start - 1]:.2f} s (shaded) off scale: {', '.join(peaks)} {unit}"


_PLANE_LABEL = "plane X_s (dotted)"


def _PLANE_HANDLE():
    return Line2D([], [], color="0.3", lw=0.9, ls=":")


def _plane_heights(ax, run: _Run, scale: float) -> None:
    """Each trial's plane height X_s, dotted in its colour."""
    colours = run.colours
    for k in run.trials:
        h = run.heights.get(k)
        if h is not None:
            ax.axhline(h * scale, color=colours[k], lw=0.9, ls=":")


def _contact_label(k: int, t, f, height) -> str:
    where = f"X_s {height * 1e3:.2f} mm" if height is not None else "X_s ?"
    touching = np.flatnonzero(f > 0.0)
    if not touching.size:
        return f"trial {k}: {where}, no contact"
    end = "end" if touching[-1] == len(f) - 1 else f"{t[touching[-1]]:.2f} s"
    return f"trial {k}: {where}, {t[touching[0]]:.2f} s - {end}"


def _save(fig, path: Path) -> Path:
    _place_labels(fig)
    fig.savefig(path, dpi=DPI, pil_kwargs={"compress_level": PNG_COMPRESSION})
    return path


def _place_labels(fig) -> None:
    """Every y label at ``_YLABEL`` [in] right of what lies left of its axes (the figure's
    edge or the axes beside it) and every x label ``_XLABEL`` [in] under its axes, instead
    of where matplotlib would put them after measuring every tick label of the axes sharing
    their x axis."""
    boxes = [ax.get_position() for ax in fig.axes]
    for ax, box in zip(fig.axes, boxes):
        edge = max([b.x1 for b in boxes if b.x1 <= box.x0] + [0.0])
        ax.yaxis.set_label_coords((edge + _YLABEL / fig.get_figwidth() - box.x0) / box.width,
                                  0.5)
        ax.xaxis.set_label_coords(0.5, -_XLABEL / (box.height * fig.get_figheight()))
