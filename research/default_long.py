"""The default scenario (exact sensors) over many trials: z1 after trial 29, with and without Q
and without the contact height's variation.

    python research/default_long.py [TRIALS]
"""
import sys

import numpy as np

from common import fmt, run, save
from lic.scenario import default_scenario

trials = int(sys.argv[1]) if len(sys.argv) > 1 else 200
base = default_scenario()
for name, scenario in (("default", base),
                       ("default-q0.5", base.with_overrides({"controller": {"q_cutoff": 0.5, "q_order": 1}})),
                       ("default-no-variation",
                        base.with_overrides({"environment": {"contact_height_variation": 0.0}}))):
    out = run(scenario, trials)
    save(f"{name}-{trials}", out, {"trials": trials})
    w = out["rms_w"]
    at = [k for k in (10, 29, 50, 100, 150, trials - 1) if k < trials]
    print(name, "ratio to trial 0 at", at, np.round(w[at] / w[0], 4).tolist(),
          "mean of the last 50", fmt(w[-50:].mean(0), 4), flush=True)
