"""Item (b): Q-filter and velocity-filter choices with the paper-hardware sensors.

    python research/hw_sweep.py TRIALS GEAR VCUT:QZ,QT:ORDER ...

VCUT the velocity estimator's cut-off [Hz], QZ/QT the Q cut-offs of z1 and of both θ
[Hz] (0 = Q off; "off" = learning off), ORDER the Q order; GEAR the encoders' gear ratio
(1 = the paper's pulses per joint revolution). Prints the mean true RMS impedance error of
trials 50-100 and of the last 50.
"""
import sys

import numpy as np

from driver import Setup, rms_table, run, save
from hardware import hardware_sensors

trials, gear = int(sys.argv[1]), float(sys.argv[2])
for spec in sys.argv[3:]:
    vc, q, order = spec.split(":")
    sens = hardware_sensors(float(vc), gear_ratio=gear)
    if q == "off":
        setup = Setup(sensors=sens, learning=False)
        qc = [0.0] * 3
    else:
        qz, qt = (float(v) for v in q.split(","))
        qc = [qz, qt, qt]
        setup = Setup(sensors=sens).with_gains(q_cutoff=qc, q_order=int(order))
    try:
        res, _ = run(setup, trials)
    except Exception as exc:  # a diverging run ends with the controller refusing a sample
        print(f"{spec}: stopped: {type(exc).__name__}: {str(exc)[:120]}", flush=True)
        continue
    name = f"hw-g{gear:g}-v{vc}-q{q.replace(',', '_')}-o{order}-{trials}"
    save(name, res, {"trials": trials, "gear": gear, "velocity_cutoff": float(vc), "q_cutoff": qc,
                     "q_order": int(order), "learning": q != "off", "sensors": sens.record()})
    w = rms_table(res)
    print(f"{spec}: trial0 {np.round(w[0], 2).tolist()} 50-100 {np.round(w[50:100].mean(0), 2).tolist()} "
          f"last50 {np.round(w[-50:].mean(0), 2).tolist()}", flush=True)
