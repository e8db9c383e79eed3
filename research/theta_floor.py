"""Item (e): what sets the θ floor of the default scenario (issue 16, item 5).

    python research/theta_floor.py

1. The default scenario, 30 trials: the true RMS impedance error (36) as summary.json has it
   (the plant's acceleration at t_j under the torque of sample j, Ẍ(t_j+)) and the same (36)
   with the acceleration over the hold, (Ẋ(t_{j+1}) - Ẋ(t_j))/h ("sampled").
2. At trial 29, the decomposition of w(t_j+) into r1 = M_m (ë(t_j+) - Δė/h) (the held torque:
   start of the hold against its mean) and r2 (the discretisation of (16): Γ against h and
   the a-term), from the identity that z[j] = z[j+1] = 0 gives.
3. The floor against the sample rate (h, h/2, h/4) and against the Coulomb slope.
"""
from dataclasses import replace

import numpy as np

from driver import Setup, rms_table, run
from lic_controller.law import compensator_discretization, rms
from lic_controller.parameters import TrialGrid
from scara_plant.parameters import ScaraParameters


def sampled_w(setup, sig):
    h = setup.grid.step_size
    xd, vd, ad = setup.reference.sample(setup.grid.times())
    e, ed = xd - sig["X"], vd - sig["Xdot"]
    edd = np.diff(ed, axis=0) / h                      # acceleration over the hold j
    t = setup.target
    return t.inertia * edd + t.damping * ed[:-1] + t.stiffness * e[:-1] + sig["F"][:-1]


s = Setup()
res, _ = run(s, 30, keep=tuple(range(30)))
w = rms_table(res)
ws = np.array([rms(sampled_w(s, r.signals)) for r in res])
print("trial   (36) with Xddot(t_j+) [z1, θ2, θ3]      (36) with the acceleration over the hold")
for k in (0, 1, 2, 5, 10, 20, 29):
    print(f"{k:5d}   {np.array2string(w[k], precision=4):40s} {np.array2string(ws[k], precision=6)}")
print("ratio to trial 0 at trial 10:", np.round(w[10] / w[0], 5), "sampled:", np.round(ws[10] / ws[0], 7))
print("ratio to trial 0 at trial 29:", np.round(w[29] / w[0], 5), "sampled:", np.round(ws[29] / ws[0], 7))

sig = res[29].signals
h = s.grid.step_size
xd, vd, ad = s.reference.sample(s.grid.times())
e, ed, edd = xd - sig["X"], vd - sig["Xdot"], ad - sig["Xddot"]
mm, a = s.target.inertia, s.gains.a
_, gam = compensator_discretization(s.gains.alpha, h)
fd, de = np.diff(ed, axis=0), np.diff(e, axis=0)
r1 = mm * (edd[:-1] - fd / h)
r2 = mm * (fd / h - fd / gam - a * (de / gam - ed[:-1]))
print("trial 29: rms w", np.round(rms(sig["w"]), 5), " rms r1 (held torque)", np.round(rms(r1), 5),
      " rms r2 (discretisation of (16))", np.round(rms(r2), 7))

for fs, n in ((244.0, 3600), (488.0, 7200), (976.0, 14400)):
    w2 = rms_table(run(Setup(grid=TrialGrid(1.0 / fs, n)), 15)[0])
    print(f"f_s = {fs:g} Hz: trial 14 rms w = {np.round(w2[14], 5)}")
for label, robot in (("no θ Coulomb friction", ScaraParameters(coulomb_friction=(4.0, 0.0, 0.0))),
                     ("Coulomb v_c = 0.04", ScaraParameters(coulomb_velocity=0.04))):
    w2 = rms_table(run(Setup(robot=robot), 15)[0])
    print(f"{label}: trial 14 rms w = {np.round(w2[14], 5)}")
