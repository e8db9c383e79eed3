"""The analysis' converged error of the repeating part against in-process runs (item 3).

    python research/converged_check.py [TRIALS]

Exact sensors, no noise, the same plane every trial (``contact_height_variation = 0``), so
that a run settles at the repeating error learning leaves: for the paper-hardware Q-filter
(0.5 Hz, order 1) and other cut-offs, with and without z's Coulomb friction,
lic.analysis.converged_repeating_error against the true RMS impedance error of the last of
TRIALS (default 40) in-process trials, and the change over its last 5 trials.
"""
import sys
import time

import numpy as np

from common import fmt, hardware_scenario, run, with_q
from lic.analysis import converged_repeating_error
from lic.scenario import default_scenario

trials = int(sys.argv[1]) if len(sys.argv) > 1 else 40
hw = hardware_scenario()
base = default_scenario().with_overrides({"environment": {"contact_height_variation": 0.0}})
no_z_coulomb = {"robot": {"coulomb_friction": [0.0, *base.robot.coulomb_friction[1:]]}}
q_hw = (hw.gains.q_cutoff.tolist(), int(hw.gains.q_order))
cases = [("Q 0.5 Hz order 1 (paper-hardware's)", with_q(base, *q_hw)),
         ("the same, z without Coulomb friction", with_q(base.with_overrides(no_z_coulomb), *q_hw)),
         ("Q 1 Hz order 1", with_q(base, 1.0, 1)),
         ("Q 2 Hz order 1", with_q(base, 2.0, 1)),
         ("Q 5 Hz order 1", with_q(base, 5.0, 1)),
         ("Q off", base)]
for name, scenario in cases:
    start = time.perf_counter()
    c = converged_repeating_error(scenario)
    took = time.perf_counter() - start
    w = run(scenario, trials)["rms_w"]
    predicted = np.array(c["rms_impedance_error"])
    print(f"{name}: predicted {fmt(predicted, 4)} ({took:.2f} s, trials {c['trials']}, contact "
          f"passes {c['contact_passes']['z1']}); measured (trial {trials - 1}) {fmt(w[-1], 4)}, "
          f"change over the last 5 {fmt(np.abs(w[-1] - w[-6]) / w[-1], 6)}; predicted / "
          f"measured {fmt(predicted / w[-1], 3)}", flush=True)
