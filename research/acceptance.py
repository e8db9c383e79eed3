"""Item 6 of issue 16 on the in-process cores: examples/paper-hardware.toml, 500 trials.

    python research/acceptance.py [TRIALS]

Runs the paper-hardware sensors (research/hardware.py, the keys of the TOML) with the same
seed (a) without learning, (b) with learning and q_cutoff = 0 (today's law), (c) with the
default Q, and (d) like (c) without any sensor model (the repeating part the Q leaves), then
checks the acceptance criteria: every joint's true RMS impedance error averaged over the
last 50 trials <= 1.05 x (a)'s; z1's <= 50 % of trial 0's; each <= 1.1 x its mean over
trials 50-100 (no drift); and the measured level against research/q_analysis.predicted_floor.
"""
import sys
import time

import numpy as np

from driver import Setup, SensorParameters, rms_table, run, save
from hardware import DEFAULT_Q, GEAR_RATIO, hardware_sensors
from lic_controller.qfilter import QFilter
from q_analysis import predicted_floor

trials = int(sys.argv[1]) if len(sys.argv) > 1 else 500
sens = hardware_sensors(gear_ratio=GEAR_RATIO)
cut, order = DEFAULT_Q
runs = {"learning off": Setup(sensors=sens, learning=False),
        "Q off": Setup(sensors=sens),
        "Q on": Setup(sensors=sens).with_gains(q_cutoff=cut, q_order=order),
        "Q on, exact sensors": Setup(sensors=SensorParameters()).with_gains(q_cutoff=cut, q_order=order)}
table = {}
for name, setup in runs.items():
    t0 = time.perf_counter()
    res, _ = run(setup, trials)
    stopped = None if res.failure is None else f"trial {res.failure[0]}: {res.failure[1][:100]}"
    w = rms_table(res) if res else np.zeros((0, 3))
    table[name] = w
    if res:
        save(f"acceptance-{name.replace(' ', '_').replace(',', '')}-{trials}", res,
             {"trials": trials, "stopped": stopped, "q_cutoff": list(setup.gains.q_cutoff),
              "q_order": setup.gains.q_order, "learning": setup.learning,
              "sensors": setup.sensors.record()})
    print(f"{name}: {len(res)} trials{' (stopped: ' + stopped + ')' if stopped else ''}, "
          f"{time.perf_counter() - t0:.0f} s", flush=True)
    if len(w):
        print(f"   trial 0 {np.round(w[0], 3).tolist()}  trials 50-100 {np.round(w[50:100].mean(0), 3).tolist()}  "
              f"last 50 {np.round(w[-50:].mean(0), 3).tolist()}", flush=True)

off, on = table["learning off"], table["Q on"]
last_off, last_on = off[-50:].mean(0), on[-50:].mean(0)
print("criterion 1, last 50 (Q on / learning off):", np.round(last_on / last_off, 4).tolist(),
      "<= 1.05:", bool(np.all(last_on <= 1.05 * last_off)))
print("criterion 2, z1 last 50 / trial 0:", round(last_on[0] / on[0, 0], 4), "<= 0.5:",
      bool(last_on[0] <= 0.5 * on[0, 0]))
mid = on[50:100].mean(0)
print("criterion 3, last 50 / trials 50-100:", np.round(last_on / mid, 4).tolist(), "<= 1.1:",
      bool(np.all(last_on <= 1.1 * mid)))
setup = runs["Q on"]
pf = predicted_floor(setup, sens, QFilter(setup.gains.q_cutoff, setup.gains.q_order, setup.grid.step_size))
rep = table["Q on, exact sensors"][-50:].mean(0)
noise_part = np.sqrt(np.maximum(last_on ** 2 - rep ** 2, 0.0))
print("predicted_floor (noise part, learning with Q):", np.round(pf["learning"], 3).tolist(),
      " without learning:", np.round(pf["feedback"], 3).tolist())
print("measured last 50:", np.round(last_on, 3).tolist(), " its noise part sqrt(total² - exact-sensor run²):",
      np.round(noise_part, 3).tolist())
print("measured / predicted: total", np.round(last_on / np.array(pf["learning"]), 3).tolist(),
      " noise part", np.round(noise_part / np.array(pf["learning"]), 3).tolist())
