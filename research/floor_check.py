"""The analysis' predicted floor against in-process runs (item 3).

    python research/floor_check.py [TRIALS]

For the [noise] section with and without a Q-filter and for examples/paper-hardware.toml:
lic.analysis.predicted_floor (noise, force-sensor bias, contact-height variation; the
repeating error taken as learned away) against the mean true RMS impedance error of the
last 50 of TRIALS (default 200) in-process trials.
"""
import sys

import numpy as np

from common import fmt, hardware_scenario, noise_scenario, run, with_q
from lic.analysis import predicted_floor

trials = int(sys.argv[1]) if len(sys.argv) > 1 else 200
cases = [("[noise], Q off", noise_scenario()),
         ("[noise], Q 5 Hz order 2", with_q(noise_scenario(), 5.0, 2)),
         ("paper-hardware", hardware_scenario()),
         ("paper-hardware, Q 5/1/1 Hz order 1", with_q(hardware_scenario(), [5.0, 1.0, 1.0], 1)),
         ("default (exact sensors)", noise_scenario(noise={k: 0.0 for k in ("position_std",
                                                                           "velocity_std",
                                                                           "force_std")}))]
for name, scenario in cases:
    pf = predicted_floor(scenario)
    measured = run(scenario, trials)["rms_w"][-50:].mean(axis=0)
    print(f"{name}: predicted {fmt(pf['learning'])} (noise {fmt(pf['noise'])}, bias "
          f"{fmt(pf['force_bias'])}, contact variation {fmt(pf['contact_variation'])}); "
          f"measured (last 50) {fmt(measured)}; measured / predicted "
          f"{fmt(measured / np.array(pf['learning']))}", flush=True)
