"""The verdict of check 5 and what to change when learning is not monotonic.

:func:`decide_verdict` reads ``ρ(G)`` and an upper bound of ``||G||`` of a lifted map
(:func:`~lic.analysis.lifted.toeplitz_norm_bound`; power iteration approaches the norm from
below and would call a map with ``||G||`` just above 1 monotonic): ``ρ(G) >= 1`` does not
converge, a bound ``< 1`` is monotonic, otherwise it converges after a transient. :func:`suggest_changes` proposes a smaller ``β``, a larger ``k1``, the lead the
master needs, or a Q-filter cut-off below the first frequency where ``|g(ω)|`` reaches 1.
"""
from __future__ import annotations

import numpy as np

from ..scenario import Scenario
from .frequency import loop_gain_response
from .systems import closed_loop

VERDICTS = ("monotonic", "converges after a transient", "does not converge")
"""The verdicts of check 5: ``||G|| < 1``; ``ρ(G) < 1 <= ||G||``; ``ρ(G) >= 1``."""

_UNIT_TOL = 1e-9


def decide_verdict(rho: float, norm: float) -> str:
    """The verdict (:data:`VERDICTS`) of a lifted map with ``ρ(G) = rho`` and ``||G|| <= norm``
    (an upper bound: "monotonic" is then certified)."""
    if rho >= 1.0 - _UNIT_TOL:
        return VERDICTS[2]
    if norm < 1.0:
        return VERDICTS[0]
    return VERDICTS[1]


def suggest_changes(scenario: Scenario, joint: int, res: dict, freq: dict, loops: dict) -> str:
    """What to change when learning is not monotonic (an empty string when it is)."""
    gains = scenario.gains
    if res["verdict"] == VERDICTS[0]:
        return ""
    if gains.lead < loops["delay"]:
        return (f"lead {gains.lead} < loop delay {loops['delay']}: the update cannot reach the "
                f"samples it should; set controller.lead = {loops['delay']}")
    if res["spectral_radius"] >= 1.0 - _UNIT_TOL:
        return "no convergence: reduce beta or change the lead"
    hints = []
    # smaller beta: largest scale s of βk1 with sup|1 + s βk1 e^{jωhL} P| < 1
    p = freq["response"] * np.exp(1j * freq["omega"] * scenario.grid.step_size * gains.lead)
    lg = float(gains.learning_gain[joint])
    for s in np.linspace(0.95, 0.05, 19):
        if np.max(np.abs(1.0 + s * lg * p)) < 1.0:
            hints.append(f"beta <= {s * gains.beta[joint]:.3g}")
            break
    # higher k1 (same β): rebuild the loop with k1 scaled
    for f in (1.5, 2.0, 3.0, 5.0):
        k1 = gains.k1.copy()
        k1[joint] *= f
        sc = scenario.with_overrides({"controller": {"k1": k1.tolist()}})
        lp = closed_loop(sc, loops["lin"], joint)
        lp["lin"] = loops["lin"]
        if loop_gain_response(lp, lg * f, gains.lead, scenario.grid.step_size)["bound"] < 1.0:
            hints.append(f"k1 >= {k1[joint]:.3g}")
            break
    # Q-filter: below the first frequency where |g| reaches 1 the update contracts
    above = freq["magnitude"] >= 1.0
    if above.any() and not above[0]:
        cut = freq["frequency_hz"][int(np.argmax(above))]
        hints.append(f"a Q-filter on the update with cut-off below {cut:.3g} Hz")
    return "; ".join(hints) if hints else "no simple fix found: lower beta and raise k1"
