"""Are this revision's trials those of another revision? (a check, not a benchmark)

Runs the same trials of a scenario with this source tree and with a baseline tree (an
unpacked revision, e.g. ``git archive <rev> | tar -x -C /tmp/base``), each in a subprocess
with its own sources first on ``PYTHONPATH`` and its own FMUs (built by its ``lic build``):
the FMU trials (:class:`lic.master.CoSimulation`) and the in-process trials
(:func:`lic.reference_run.run_in_process`). It prints, per engine and signal, the largest
difference relative to the signal's largest magnitude, and whether this tree's FMU and
in-process trials are bit-identical::

    git archive main | tar -x -C /tmp/base
    .venv/bin/python benchmarks/equal_to_baseline.py /tmp/base --trials 5
    .venv/bin/python benchmarks/equal_to_baseline.py /tmp/base --config examples/paper-hardware.toml
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SIGNALS = ("X", "Xdot", "F", "T", "z", "m", "Xddot")

_RUN = r"""
import sys, numpy as np
import lic
from lic.build import build_fmus
from lic.master import CoSimulation
from lic.reference_run import run_in_process
from lic.scenario import default_scenario, load_scenario
config, trials, build, out, signals = sys.argv[1], int(sys.argv[2]), sys.argv[3], sys.argv[4], sys.argv[5].split(",")
print("sources:", lic.__file__, file=sys.stderr)
s = load_scenario(config) if config else default_scenario()
paths = build_fmus(build)
heights = s.contact_heights()
data = {}
for k, rec in enumerate(run_in_process(s, trials=trials)):
    for name in signals:
        data[f"in-process/{k}/{name}"] = np.asarray(getattr(rec, name))
cs = CoSimulation(paths["controller"], paths["plant"], controller_name="equal-to-baseline",
                  algorithm=s.master)
try:
    for k in range(trials):
        rec = cs.run_trial(s, k, heights[k % len(heights)])
        for name in signals:
            data[f"fmu/{k}/{name}"] = np.asarray(getattr(rec, name))
finally:
    cs.close()
np.savez(out, **data)
"""


def run_tree(root: Path, config: str, trials: int, work: Path) -> dict:
    """The trials' signals computed by the sources under ``root``."""
    paths = [root / "orchestrator", root / "fmu_src", root / "plant", root]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(str(p) for p in paths))
    out = work / f"{abs(hash(str(root)))}.npz"
    subprocess.run([sys.executable, "-c", _RUN, config, str(trials), str(work / f"build-{out.stem}"),
                    str(out), ",".join(SIGNALS)], env=env, cwd=root, check=True)
    with np.load(out) as f:
        return {k: f[k] for k in f.files}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("baseline", help="folder of the baseline revision's sources")
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--config", default="", help="scenario file (default: the paper's experiment)")
    args = ap.parse_args(argv)
    config = str(Path(args.config).resolve()) if args.config else ""
    with tempfile.TemporaryDirectory(prefix="lic-equal-") as tmp:
        work = Path(tmp)
        ours = run_tree(ROOT, config, args.trials, work)
        base = run_tree(Path(args.baseline).resolve(), config, args.trials, work)
    worst = 0.0
    print(f"{args.trials} trials, {args.config or 'the default scenario'}: "
          f"max |this - baseline| / max |baseline| per signal")
    for engine in ("fmu", "in-process"):
        row = []
        for name in SIGNALS:
            a = np.concatenate([ours[f"{engine}/{k}/{name}"].ravel() for k in range(args.trials)])
            b = np.concatenate([base[f"{engine}/{k}/{name}"].ravel() for k in range(args.trials)])
            scale = float(np.max(np.abs(b))) or 1.0
            rel = float(np.max(np.abs(a - b))) / scale
            worst = max(worst, rel)
            row.append(f"{name} {rel:.1e}")
        print(f"  {engine:10s} " + ", ".join(row))
    same = all(np.array_equal(ours[f"fmu/{k}/{n}"], ours[f"in-process/{k}/{n}"])
               for k in range(args.trials) for n in SIGNALS)
    print(f"largest relative difference: {worst:.2e} (goal <= 1e-12)")
    print(f"this tree's FMU and in-process trials bit-identical: {same}")
    return 0 if worst <= 1e-12 and same else 1


if __name__ == "__main__":
    sys.exit(main())
