"""Item (b): what the Q-filter does to the noise floor and to learning.

    python research/q_sweep.py SENSORS TRIALS CUTOFF:ORDER ...

SENSORS is ``noise`` (the issue's [noise] section) or ``hardware`` (examples/paper-hardware.toml's
sensors, see hardware.py). For each CUTOFF:ORDER (Hz, Butterworth order of one pass; the same
cut-off on every joint, or ``z,t`` for z1 and both θ) it runs the default scenario with that
Q and prints trial 0, the mean of trials 50-100 and of the last 50 trials; the per-trial
numbers go to research/results/<sensors>-q<cut>-o<order>-<trials>.json.
"""
import sys

import numpy as np

from driver import Setup, noise_sensors, rms_table, run, save

sensors_name, trials = sys.argv[1], int(sys.argv[2])
if sensors_name == "noise":
    sensors = noise_sensors()
else:
    from hardware import hardware_sensors
    sensors = hardware_sensors()
for spec in sys.argv[3:]:
    cut, order = spec.split(":")
    cuts = [float(c) for c in cut.split(",")]
    q = cuts * 3 if len(cuts) == 1 else [cuts[0], cuts[1], cuts[1]]
    setup = Setup(sensors=sensors).with_gains(q_cutoff=q, q_order=int(order))
    res, _ = run(setup, trials)
    name = f"{sensors_name}-q{cut}-o{order}-{trials}"
    save(name, res, {"trials": trials, "q_cutoff": q, "q_order": int(order), "sensors": sensors.record()})
    w = rms_table(res)
    print(f"{name}: trial0 {np.round(w[0], 3).tolist()} 50-100 {np.round(w[50:100].mean(0), 3).tolist()} "
          f"last50 {np.round(w[-50:].mean(0), 3).tolist()}", flush=True)
