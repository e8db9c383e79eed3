"""The plots of a run drawn by a helper process, on two cores, while this one waits.

Drawing the six figures of :mod:`lic.plots` is about 1.4 s of one core, and importing
matplotlib 0.3-0.6 s. :class:`PlotHelper` starts one Python process when a run starts
(``python -c "from lic.plots import serve; serve()"``): it imports matplotlib and draws a
small figure off screen (fonts and caches loaded) while the trials run, then waits for one
request on its standard input. At the end of the run :meth:`PlotHelper.draw` sends it the
results folder; it forks (the copy has matplotlib loaded already) and the two draw half of
the figures each (:data:`SHARES`), reading the folder through :mod:`lic.results.reader` as
``lic plot`` does, with the same code: the PNGs are those :func:`lic.plots.plot_results`
draws in this process, byte for byte.

A helper that is missing, has exited or answers nothing leaves its figures to this process
(:func:`lic.plots.plot_results` with ``figures``), and so does one that reports an error:
drawn here, its figures raise the same exception as without a helper. The helper ignores
SIGINT (the run's Ctrl-C is this process's to handle), holds none of this process's files
(``close_fds``: the memory file's and the folder's locks stay this process's alone), and
exits at the end of its standard input, so a run that stops or is killed leaves none behind.
"""
from __future__ import annotations

import json
import os
from pathlib import Path
import subprocess
import sys

SHARES = (("impedance_error.png", "contact_force.png", "feedforward.png"),
          ("trajectory_error.png", "trajectory.png", "rms_impedance_error.png"))
"""The figures each of the two drawing processes draws: about 0.8 s each (measured one by
one, 2 cores)."""

HELPER_MIN_CPUS = 2
"""A helper only where there are at least this many CPUs (on one it only adds a process)."""


class PlotHelper:
    """A process ready to draw the figures of a results folder (see the module)."""

    def __init__(self):
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(p or os.getcwd() for p in sys.path)
        try:
            self.proc = subprocess.Popen(
                [sys.executable, "-c", "from lic.plots import serve; serve()"],
                stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                text=True, encoding="utf-8", env=env, close_fds=True)
        except OSError:
            self.proc = None

    @classmethod
    def start(cls) -> "PlotHelper | None":
        """A helper if this machine has :data:`HELPER_MIN_CPUS` CPUs, else ``None``."""
        return cls() if (os.cpu_count() or 1) >= HELPER_MIN_CPUS else None

    def draw(self, out_dir, trials=None, out=None) -> list[Path]:
        """The paths of :data:`lic.plots.PLOTS` written for ``out_dir`` (as
        :func:`lic.plots.plot_results` returns them): what the helper drew, and what it could
        not drawn here."""
        request = {"out_dir": str(out_dir), "trials": trials,
                   "out": str(out if out is not None else out_dir), "shares": SHARES}
        reply = None
        try:
            self.proc.stdin.write(json.dumps(request) + "\n")
            self.proc.stdin.flush()
            reply = json.loads(self.proc.stdout.readline() or "null")
        except (AttributeError, OSError, ValueError):   # not started, exited, garbled
            pass
        files = dict(reply["files"]) if reply else {}
        left = [name for share in SHARES for name in share if name not in files]
        order = reply["order"] if reply else None
        if left:                  # lic.plots (matplotlib) imported here only in this case
            from .plots import PLOTS, plot_results
            files.update(zip(left, plot_results(out_dir, trials, out, figures=left)))
            order = PLOTS
        return [Path(files[name]) for name in order]

    def close(self) -> None:
        """The helper told to exit (end of its input) and waited for (killed after 5 s)."""
        proc, self.proc = self.proc, None
        if proc is None:
            return
        try:
            proc.stdin.close()
        except OSError:
            pass
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        proc.stdout.close()
