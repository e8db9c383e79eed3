"""What sets the θ floor of the default scenario (issue 16, item 5).

    python research/theta_floor.py

1. The default scenario, 30 trials: the true RMS impedance error (36) as summary.json's
   ``rms_impedance_error`` has it (the plant's acceleration at t_j under the torque of
   sample j, Ẍ(t_j+)) and ``rms_impedance_error_over_hold`` (the acceleration over the hold,
   (Ẋ(t_{j+1}) - Ẋ(t_j))/h), ratios to trial 0.
2. At trial 29, w(t_j+) split into r1 = M_m (ë(t_j+) - Δė/h) (the held torque: the
   acceleration at the start of the hold against its mean over the hold) and r2 (the
   discretisation of (16): Γ against h in identity (18) at the samples).
3. The floor against the sample rate (h, h/2, h/4) and without θ's Coulomb friction.
"""
import numpy as np

from common import fmt, run
from lic.metrics import reference_on_grid, trial_impedance_error
from lic.scenario import default_scenario
from lic_controller.law import compensator_discretization, rms

s = default_scenario()
out = run(s, 30, keep_records=True)
w, wh = out["rms_w"], out["rms_w_hold"]
print("trial   (36) with Ẍ(t_j+) [z1, θ2, θ3]        (36) over the hold")
for k in (0, 1, 2, 5, 10, 20, 29):
    print(f"{k:5d}   {str(fmt(w[k], 4)):40s} {fmt(wh[k], 6)}")
for k in (10, 29):
    print(f"ratio to trial 0 at trial {k}: {fmt(w[k] / w[0], 5)}, over the hold {fmt(wh[k] / wh[0], 6)}")

rec = out["records"][29]
h = s.grid.step_size
xd, vd, ad = reference_on_grid(s)
e, ed, edd = xd - rec.X, vd - rec.Xdot, ad - rec.Xddot
mm, a = s.target.inertia, s.gains.a
_, gam = compensator_discretization(s.gains.alpha, h)
fd, de = np.diff(ed, axis=0), np.diff(e, axis=0)
r1 = mm * (edd[:-1] - fd / h)
r2 = mm * (fd / h - fd / gam - a * (de / gam - ed[:-1]))
print("trial 29: rms w", fmt(rms(trial_impedance_error(s, rec)), 5), " rms r1 (held torque)",
      fmt(rms(r1), 5), " rms r2 (discretisation of (16))", fmt(rms(r2), 7))

for fs, n in ((244.0, 3600), (488.0, 7200), (976.0, 14400)):
    o = run(s.with_overrides({"trial": {"step_size": 1.0 / fs, "samples": n}}), 15)
    print(f"f_s = {fs:g} Hz: trial 14 rms w = {fmt(o['rms_w'][14], 5)}, over the hold "
          f"{fmt(o['rms_w_hold'][14], 6)}", flush=True)
o = run(s.with_overrides({"robot": {"coulomb_friction": [4.0, 0.0, 0.0]}}), 15)
print(f"no θ Coulomb friction: trial 14 rms w = {fmt(o['rms_w'][14], 5)}")
