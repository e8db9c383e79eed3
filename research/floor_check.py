"""Item (c): the predicted level of the true RMS impedance error against the in-process runs.

    python research/floor_check.py

predicted² = noise floor² (stationary covariance of m_k, q_analysis.predicted_floor, with the
force-sensor bias) + contact-variation floor² (q_analysis.disturbance_floor with the
sensitivity to X_s at the learned profile, from a 60-trial in-process learning run without
variation) + repeating residual² (the same run's last trial, exact sensors). Compared with
the mean over the last 50 trials of research/results/<run>.json.
"""
from dataclasses import replace

import numpy as np

from driver import Setup, load, noise_sensors, run
from hardware import DEFAULT_Q, GEAR_RATIO, hardware_sensors
from lic_controller.qfilter import QFilter
from q_analysis import GROUPS, disturbance_floor, plant_linearization, predicted_floor, sampled_loop
from scara_plant.parameters import EnvironmentParameters

H = 1.0 / 244.0


def contact_variation_and_residual(q_cutoff, q_order, trials=60):
    s = Setup(contact_height_variation=0.0)
    if q_cutoff is not None:
        s = s.with_gains(q_cutoff=q_cutoff, q_order=q_order)
    res, c = run(s, trials)
    residual = np.array(res[-1].rms_w)
    sig = {}
    for dx in (-1e-3, 1e-3):
        c.learning = False
        env = EnvironmentParameters(5000.0, -0.02 + dx, 0.0)
        r, _ = run(replace(s, environment=env, learning=False), 1, keep=(0,), controller=c)
        sig[dx] = r[0].signals
    dz = (sig[1e-3]["z"] - sig[-1e-3]["z"]) / 2e-3
    dw = (sig[1e-3]["w"] - sig[-1e-3]["w"]) / 2e-3
    q = QFilter(q_cutoff, q_order, H) if q_cutoff is not None else None
    std = Setup().contact_height_variation / np.sqrt(3.0)
    times = np.linspace(0.5, s.grid.duration - 0.5, 12)
    ms = 0.0
    for t in times:
        loop = sampled_loop(s, plant_linearization(s, t, (0,), "ignore"))
        ms += disturbance_floor(loop, dz[:, :1], dw[:, :1], std, s.gains.learning_gain, 1, q, (0,))["learning"][0]
    return np.sqrt(ms / len(times)), residual


cases = [("[noise], Q off", noise_sensors(), None, 2, "noise-learning-q0-200"),
         ("[noise], Q 5 Hz o2", noise_sensors(), [5.0] * 3, 2, "noise-q5-o2-200"),
         ("paper-hardware, default Q", hardware_sensors(gear_ratio=GEAR_RATIO), DEFAULT_Q[0], DEFAULT_Q[1],
          "acceptance-Q_on-500")]
for name, sens, qc, qo, run_name in cases:
    q = QFilter(qc, qo, H) if qc is not None else None
    pf = predicted_floor(Setup(), sens, q)
    cv, residual = contact_variation_and_residual(qc, qo)
    noise = np.array(pf["learning"])
    total = np.sqrt(noise ** 2 + residual ** 2 + np.array([cv ** 2, 0.0, 0.0]))
    measured = np.mean(load(run_name)["rms_w"][-50:], axis=0)
    print(f"{name}: predicted noise floor {np.round(noise, 3).tolist()}, contact variation z1 {cv:.3f}, "
          f"repeating residual {np.round(residual, 3).tolist()}", flush=True)
    print(f"   predicted level {np.round(total, 3).tolist()}  measured (last 50) {np.round(measured, 3).tolist()}  "
          f"measured / predicted {np.round(measured / total, 3).tolist()}", flush=True)
