"""Item (a): the issue's [noise] section degrades the true impedance error when learning.

    python research/noise_degradation.py [TRIALS]

Runs the default scenario with position_std = 1e-5, velocity_std = 2e-3, force_std = 0.5
(seed 0, in-process, Gauss-Seidel) with learning (Q off, today's law) and without, and
prints the true RMS impedance error of trial 0 and the mean of the last 50 trials.
"""
import sys

import numpy as np

from driver import Setup, noise_sensors, rms_table, run, save

trials = int(sys.argv[1]) if len(sys.argv) > 1 else 200
for name, learning in (("noise-learning-q0", True), ("noise-no-learning", False)):
    setup = Setup(sensors=noise_sensors(), learning=learning)
    res, _ = run(setup, trials, progress=True)
    save(f"{name}-{trials}", res, {"trials": trials, "learning": learning, "q_cutoff": 0.0,
                                   "noise": [1e-5, 2e-3, 0.5]})
    w = rms_table(res)
    print(f"{name}: trial 0 {np.round(w[0], 3).tolist()}, mean of last 50 "
          f"{np.round(w[-50:].mean(axis=0), 3).tolist()}, trial {trials - 1} {np.round(w[-1], 3).tolist()}")
