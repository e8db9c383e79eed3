"""The default scenario (exact sensors) over many trials, with and without the Q-filter.

    python research/default_long.py TRIALS

Prints z1, θ2, θ3 true RMS impedance error / trial 0 at a few trials: does z1 keep falling
after trial 29, and what does the paper-hardware Q do to the default scenario?
"""
import sys

import numpy as np

from driver import Setup, rms_table, run, save

trials = int(sys.argv[1]) if len(sys.argv) > 1 else 200
for name, setup in (("default", Setup()),
                    ("default-q5_1-o1", Setup().with_gains(q_cutoff=[5.0, 1.0, 1.0], q_order=1)),
                    ("default-no-variation", Setup(contact_height_variation=0.0))):
    res, _ = run(setup, trials)
    save(f"{name}-{trials}", res, {"trials": trials, "q_cutoff": list(setup.gains.q_cutoff)})
    w = rms_table(res)
    at = [k for k in (10, 29, 50, 100, 150, trials - 1) if k < trials]
    print(name, "ratio to trial 0 at", at, np.round(w[at] / w[0], 4).tolist(),
          "mean last 50", np.round(w[-50:].mean(0), 4).tolist(), flush=True)
