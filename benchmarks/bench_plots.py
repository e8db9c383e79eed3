"""The six plots of a results folder drawn by this tree's :mod:`lic.plots` and by a baseline
tree's, each in a fresh process (importing matplotlib included), interleaved: median CPU
and wall time per tree and their ratio.

    git archive main | tar -x -C /tmp/base
    .venv/bin/lic run --no-plots --out /tmp/run                  # a default 30-trial run
    .venv/bin/python benchmarks/bench_plots.py /tmp/base /tmp/run --reps 5
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_DRAW = r"""
import sys, lic, lic.results.reader          # the run's own imports, not timed apart
from lic.plots import plot_results
print("sources:", lic.__file__, file=sys.stderr)
plot_results(sys.argv[1], out=sys.argv[2])
"""


def draw(root: Path, folder: Path, out: Path) -> tuple[float, float]:
    """CPU and wall seconds of one process drawing the plots with the sources under ``root``."""
    paths = [root / "orchestrator", root / "fmu_src", root / "plant", root]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(str(p) for p in paths))
    start = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-c", _DRAW, str(folder), str(out)], env=env,
                            cwd=root, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - start
    err = proc.stderr.read().decode(errors="replace")
    proc.stderr.close()
    if os.waitstatus_to_exitcode(status) != 0:
        raise RuntimeError(f"drawing with {root} failed: {err[-2000:]}")
    return usage.ru_utime + usage.ru_stime, wall


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("baseline", type=Path, help="an unpacked source tree to compare with")
    ap.add_argument("folder", type=Path, help="a results folder (lic run --no-plots)")
    ap.add_argument("--reps", type=int, default=5, help="processes per tree (default 5)")
    args = ap.parse_args(argv)
    trees = {"this tree": ROOT, "baseline": args.baseline.resolve()}
    times = {name: [] for name in trees}
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="lic-bench-plots-") as work:
        for rep in range(args.reps):
            for name, root in trees.items():
                times[name].append(draw(root, args.folder, Path(work) / f"{name}-{rep}"))
    print(f"the six plots of {args.folder}, {args.reps} processes per tree, interleaved; "
          f"load average (1 min) {load:.1f} before, {os.getloadavg()[0]:.1f} after")
    cpu = {}
    for name, runs in times.items():
        cpu[name] = statistics.median(c for c, _ in runs)
        print(f"  {name:9s}  CPU {cpu[name]:.2f} s (runs {', '.join(f'{c:.2f}' for c, _ in runs)}),"
              f" wall {statistics.median(w for _, w in runs):.2f} s")
    print(f"  this tree / baseline, CPU: {cpu['this tree'] / cpu['baseline']:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
