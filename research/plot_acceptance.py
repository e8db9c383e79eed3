"""The three curves of issue 16 item 6 in one figure: learning off, Q off, Q on.

    python research/plot_acceptance.py [TRIALS] [OUT.png]

Reads research/results/acceptance-*-TRIALS.json (research/acceptance.py) and plots the true
RMS impedance error per trial of every joint.
"""
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from driver import load  # noqa: E402

trials = int(sys.argv[1]) if len(sys.argv) > 1 else 500
out = sys.argv[2] if len(sys.argv) > 2 else f"results/paper-hardware-{trials}.png"
runs = {"learning off": "learning_off", "learning, Q off (today's law)": "Q_off",
        "learning, default Q": "Q_on"}
fig, axes = plt.subplots(1, 3, figsize=(14, 4))
for label, key in runs.items():
    doc = load(f"acceptance-{key}-{trials}")
    w = np.array(doc["rms_w"])
    for i, ax in enumerate(axes):
        ax.semilogy(np.arange(len(w)), w[:, i], label=label)
for ax, name, unit in zip(axes, ("z1", "θ2", "θ3"), ("N", "N m", "N m")):
    ax.set_title(name)
    ax.set_xlabel("trial")
    ax.set_ylabel(f"true RMS impedance error (36) [{unit}]")
    ax.grid(True, which="both", alpha=0.3)
axes[0].legend(fontsize=8)
fig.suptitle("examples/paper-hardware.toml (in-process cores, seed 0)")
fig.tight_layout()
fig.savefig(out, dpi=110)
print(out)
