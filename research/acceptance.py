"""Item 6: the acceptance runs of examples/paper-hardware.toml, checked, and their plot.

    lic sweep examples/paper-hardware-acceptance.toml --keep-runs --out FMU_DIR
    lic sweep examples/paper-hardware-acceptance.toml --keep-runs --engine in-process --out IP_DIR
    python research/acceptance.py FMU_DIR [IP_DIR] [--plot docs/img/paper-hardware-acceptance.png]

Reads the three runs of the sweep (learning off, learning without Q, learning with the
default Q; each run's summary.json through lic.results), checks the criteria of the issue
on the run with Q -- every joint's true RMS impedance error averaged over the last 50
trials at most 1.05 x the learning-off run's, z1's at most 50 % of trial 0's, each at most
1.1 x its mean over trials 50-100, within 25 % of lic.analysis.predicted_floor -- shows
what the run without Q did, says whether the in-process sweep has the same numbers, and
draws the three curves in one figure.
"""
import argparse
import json
from pathlib import Path

import numpy as np

from common import fmt, hardware_scenario
from lic.analysis import predicted_floor
from lic.results import read_summary

JOINTS = ("z1", "θ2", "θ3")


def runs(sweep_dir):
    """``{"learning off" | "Q off" | "Q on": summary}`` of a sweep folder's kept runs."""
    out = {}
    for folder in sorted((Path(sweep_dir) / "runs").iterdir()):
        s = read_summary(folder)
        c = s["scenario"]["controller"]
        q = c["q_cutoff"] if isinstance(c["q_cutoff"], list) else [c["q_cutoff"]] * 3
        name = "learning off" if not c["learning"] else ("Q off" if not any(q) else "Q on")
        out[name] = s
    return out


def table(summary, key="rms_impedance_error"):
    return np.array([t[key] for t in summary["trials"]])


parser = argparse.ArgumentParser()
parser.add_argument("fmu_dir")
parser.add_argument("in_process_dir", nargs="?")
parser.add_argument("--plot")
args = parser.parse_args()
fmu = runs(args.fmu_dir)
w = {name: table(s) for name, s in fmu.items()}
for name, s in fmu.items():
    t = w[name]
    stop = f", stopped at trial {s['failure']['trial']}" if s.get("failure") else ""
    print(f"{name}: {len(t)} trials ({s.get('status')}{stop}); trial 0 {fmt(t[0])}; "
          f"last 50 {fmt(t[-50:].mean(0))}; last trial over the hold "
          f"{fmt(table(s, 'rms_impedance_error_over_hold')[-1])}, as measured "
          f"{fmt(table(s, 'rms_impedance_error_measured')[-1])}")
on, off = w["Q on"], w["learning off"]
last_on, last_off, mid = on[-50:].mean(0), off[-50:].mean(0), on[50:100].mean(0)
pf = np.array(predicted_floor(hardware_scenario())["learning"])
checks = [("last 50 (Q on / learning off) <= 1.05", last_on / last_off, np.all(last_on <= 1.05 * last_off)),
          ("z1 last 50 / trial 0 <= 0.5", last_on[:1] / on[0, :1], last_on[0] <= 0.5 * on[0, 0]),
          ("last 50 / trials 50-100 <= 1.1", last_on / mid, np.all(last_on <= 1.1 * mid)),
          ("measured / predicted_floor in [0.75, 1.25]", last_on / pf,
           np.all(np.abs(last_on / pf - 1.0) <= 0.25))]
for text, value, ok in checks:
    print(f"{text}: {fmt(value, 4)} -> {'met' if ok else 'NOT met'}")
print(f"predicted_floor {fmt(pf)}; measured (last 50) {fmt(last_on)}")
if args.in_process_dir:
    ip = runs(args.in_process_dir)
    same = {n: json.dumps(fmu[n]["trials"] and [{k: v for k, v in t.items() if k != "wall_time_s"}
                                                for t in fmu[n]["trials"]])
            == json.dumps([{k: v for k, v in t.items() if k != "wall_time_s"} for t in ip[n]["trials"]])
            for n in fmu}
    print("in-process sweep: every trial's measures equal the FMU sweep's:", same)
if args.plot:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8), sharex=True)
    unit = ("N", "N m", "N m")
    for i, ax in enumerate(axes):
        for name, style in (("learning off", "k-"), ("Q off", "r-"), ("Q on", "b-")):
            t = w[name]
            ax.semilogy(np.arange(len(t)), t[:, i], style, lw=1.0,
                        label=f"{name}" + (f" (stopped at trial {len(t)})" if len(t) < len(on) else ""))
        ax.axhline(pf[i], color="b", ls=":", lw=1.0, label="predicted_floor (Q on)")
        ax.set_title(f"{JOINTS[i]}")
        ax.set_xlabel("trial")
        ax.set_ylabel(f"true RMS impedance error (36) [{unit[i]}]")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("examples/paper-hardware.toml through the FMUs: learning off, learning without "
                 "Q (the paper's (14)), learning with the default Q")
    fig.tight_layout()
    fig.savefig(args.plot, dpi=100)
    print("plot:", args.plot)
