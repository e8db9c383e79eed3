"""Item (d): the certified verdict on the cases where power iteration says "monotonic".

    python research/certified_check.py [--no-svd] [K_S ...]

For the z axis in contact with each K_s (default 3.4e4, 3.45e4, 3.5e4 N/m, the issue's
cases) and for the default modes: ||G|| by lic's power iteration (a lower bound), by a
dense SVD (exact), and the certified upper bound that ``lic analyze`` decides with
(lic.analysis.toeplitz_norm_bound); the verdict each gives.
"""
import sys
import time

import numpy as np

from lic.analysis import (LiftedLearning, Mode, closed_loop, joint_linearization, markov_parameters,
                          toeplitz_norm_bound)
from lic.scenario import default_scenario

args = [a for a in sys.argv[1:] if a != "--no-svd"]
with_svd = "--no-svd" not in sys.argv[1:]
stiff = [float(v) for v in args] or [3.4e4, 3.45e4, 3.5e4]
sc = default_scenario()
cases = [("z1", 0, Mode("free", 0.0)), ("z1", 0, Mode("contact", 5000.0)),
         ("theta2", 1, Mode("free", 0.0)), ("theta3", 2, Mode("free", 0.0))]
cases += [("z1", 0, Mode(f"contact@{k:g}", k)) for k in stiff]
print(f"{'joint':7} {'mode':16} {'power it.':>10} {'dense SVD':>10} {'certified':>10}  verdicts (power / certified)")
for name, j, mode in cases:
    lin = joint_linearization(sc, mode, j)
    loops = closed_loop(sc, lin, j)
    markov = markov_parameters(loops["learning"], sc.grid.samples)
    lg = float(sc.gains.learning_gain[j])
    lifted = LiftedLearning(markov, lg, sc.gains.lead, loops["delay"])
    power = float(lifted.power_norms(1)[0])
    t0 = time.perf_counter()
    exact = float(np.linalg.norm(lifted.matrix(), 2)) if with_svd else float("nan")
    t_svd = time.perf_counter() - t0
    t0 = time.perf_counter()
    cert = toeplitz_norm_bound(markov, lg, sc.gains.lead, loops["delay"])
    t_cert = time.perf_counter() - t0
    verdict = lambda v: "monotonic" if v < 1.0 else "not shown monotonic"  # noqa: E731
    print(f"{name:7} {mode.name:16} {power:10.6f} {exact:10.6f} {cert['bound']:10.6f}  "
          f"{verdict(power)} / {verdict(cert['bound'])}  (SVD {t_svd:.1f} s, bound {t_cert:.2f} s, "
          f"grid term {cert['grid_term']:.1e})", flush=True)
