"""The issue's [noise] section degrades the true impedance error when learning (item 1).

    python research/noise_degradation.py [TRIALS]

The default scenario with position_std = 1e-5, velocity_std = 2e-3, force_std = 0.5 (seed
0, in-process, Gauss-Seidel), learning with the paper's update (q_cutoff = 0) and without
learning: the true RMS impedance error of trial 0 and the mean of the last 50 trials.
"""
import sys

from common import fmt, noise_scenario, run, save

trials = int(sys.argv[1]) if len(sys.argv) > 1 else 200
for name, learning in (("noise-learning-q0", True), ("noise-no-learning", False)):
    out = run(noise_scenario(controller={"learning": learning}), trials)
    save(f"{name}-{trials}", out, {"trials": trials, "learning": learning})
    w = out["rms_w"]
    print(f"{name}: trial 0 {fmt(w[0])}, mean of the last 50 {fmt(w[-50:].mean(axis=0))}, "
          f"trial {len(w) - 1} {fmt(w[-1])} ({out['wall_time_s']:.0f} s)", flush=True)
