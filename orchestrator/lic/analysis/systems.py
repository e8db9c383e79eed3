"""The sampled closed loops as python-control systems, as the FMUs run them.

* :func:`plant_system` -- one joint's plant ``ẍ = b τ + k_q x + k_v ẋ``, zero-order hold;
* :func:`compensator_system` -- the intermediate error (15) with the compensator (16),
  ``(e, ė, F) -> z``, continuous or with the core's exact ZOH step;
* :func:`closed_loop` -- one joint's loop with the law (13)/(22): the learning map ``P``
  from the feedforward ``m`` to ``z`` and the loop transfer ``L`` (Gauss-Seidel, or the
  Jacobi master's one-sample exchange delay);
* :func:`coupled_closed_loop` -- the same for the coupled θ2-θ3 loop (MIMO).
"""
from __future__ import annotations

import numpy as np

from lic_controller.law import compensator_discretization, compensator_gains

from ..lazy import lazy_import
from ..scenario import Scenario
from .linearize import CONTACT_JOINT, JOINTS

ct = lazy_import("control")  # python-control loads on first use, not at every `lic` start-up


def plant_system(lin: dict, step_size: float) -> ct.StateSpace:
    """Sampled joint plant: ZOH of ``ẍ = b τ + k_q x + k_v ẋ`` (deviations from the reference).

    Parameters
    ----------
    lin : dict
        From :func:`joint_linearization`.
    step_size : float
        Sample period ``h`` [s].

    Returns
    -------
    control.StateSpace
        Discrete, input ``tau`` [N, N m], outputs ``x`` [m, rad], ``v`` [m/s, rad/s], ``F`` [N].
    """
    a = [[0.0, 1.0], [lin["position_gain"], lin["velocity_gain"]]]
    c = [[1.0, 0.0], [0.0, 1.0], [lin["force_position"], lin["force_velocity"]]]
    cont = ct.ss(a, [[0.0], [lin["input_gain"]]], c, np.zeros((3, 1)),
                 inputs=["tau"], outputs=["x", "v", "F"])
    return ct.c2d(cont, step_size, "zoh", inputs=["tau"], outputs=["x", "v", "F"], name="plant")


def compensator_system(scenario: Scenario, joint: int, discrete: bool = True) -> ct.StateSpace:
    """Intermediate error (15) with compensator (16): ``(e, ė, F) -> z``, state ``y``.

    Continuous: ``ẏ = -α y + L_p e + L_v ė + L_r F``, ``z = a e + ė + y``. Discrete: the
    core's exact ZOH step ``y[j+1] = Φ y[j] + Γ (L_p e + L_v ė + L_r F)``.

    Parameters
    ----------
    scenario : Scenario
    joint : int
    discrete : bool
        Sampled at the scenario's ``h`` (as the FMU runs it) or continuous.
    """
    lp, lv, lr = (g[joint] for g in compensator_gains(scenario.target, scenario.gains))
    a, alpha = scenario.gains.a[joint], scenario.gains.alpha[joint]
    io = dict(inputs=["e", "edot", "F"], outputs=["z"], name="compensator")
    if not discrete:
        return ct.ss([[-alpha]], [[lp, lv, lr]], [[1.0]], [[a, 1.0, 0.0]], **io)
    phi, gamma = compensator_discretization(alpha, scenario.grid.step_size)
    return ct.ss([[float(phi)]], [[gamma * lp, gamma * lv, gamma * lr]], [[1.0]],
                 [[a, 1.0, 0.0]], scenario.grid.step_size, **io)


def closed_loop(scenario: Scenario, lin: dict, joint: int) -> dict:
    """The sampled loop of one joint, as the FMUs run it.

    Deviations from the reference: ``e = -x``, ``ė = -v``; the controller measures the
    plant's force output ``F``; ``T = k1 z + m`` (13) is held over the sample (Gauss-Seidel)
    or reaches the plant one sample later (Jacobi).

    Parameters
    ----------
    scenario : Scenario
    lin : dict
        From :func:`joint_linearization`.
    joint : int

    Returns
    -------
    dict
        ``learning``: the map ``P`` from the feedforward ``m`` [N, N m] to ``z`` (feedback
        closed); ``loop``: the loop transfer ``L`` broken at the torque (closed loop
        ``1/(1+L)``); ``delay``: samples from ``m[j]`` to the first ``z`` it moves
        (1 Gauss-Seidel, 2 Jacobi).
    """
    h = scenario.grid.step_size
    jacobi = scenario.master == "jacobi"
    plant = plant_system(lin, h)
    comp = compensator_system(scenario, joint)
    k1 = float(scenario.gains.k1[joint])
    neg = ct.ss([], [], [], -np.eye(2), h, inputs=["x", "v"], outputs=["e", "edot"], name="neg")
    gain = ct.ss([], [], [], [[k1]], h, inputs=["z"], outputs=["fb"], name="k1")
    sign = ct.ss([], [], [], [[-1.0]], h, inputs=["fb"], outputs=["L"], name="sign")
    parts = [plant, comp, neg, gain]
    if jacobi:   # both FMUs step on the previous exchange: the plant holds T_{j-1}
        parts.append(ct.ss([[0.0]], [[1.0]], [[1.0]], [[0.0]], h, inputs=["T"],
                           outputs=["tau"], name="exchange"))
    drive = "T" if jacobi else "tau"
    law = ct.summing_junction(["m", "fb"], drive, dt=h, name="law")          # (13), (22)
    learning = ct.interconnect(parts + [law], inplist=["m"], outlist=["z"], inputs=["m"],
                               outputs=["z"], name="P", check_unused=False)
    loop = ct.interconnect(parts + [sign], inplist=[drive], outlist=["L"], inputs=["u"],
                           outputs=["L"], name="L", check_unused=False)
    return {"learning": learning, "loop": loop, "delay": 2 if jacobi else 1}


def coupled_closed_loop(scenario: Scenario, lin: dict) -> dict:
    """The sampled multivariable loop of ``lin["joints"]`` (diagonal controller), as the FMUs run it.

    python-control systems: the ZOH-sampled plant ``(A, B)`` with outputs ``x_i, v_i`` and the
    force, one compensator (16) per joint (:func:`compensator_system`), ``T_i = k1_i z_i + m_i``.

    Returns
    -------
    dict
        ``learning``: ``P`` from ``m`` (n inputs) to ``z`` (n outputs); ``delay`` as in
        :func:`closed_loop`; ``joints``.
    """
    h = scenario.grid.step_size
    idx = lin["joints"]
    n = len(idx)
    jacobi = scenario.master == "jacobi"
    names = [JOINTS[i] for i in idx]
    c = np.vstack([np.eye(2 * n), lin["force"][None, :]])
    outs = [f"x_{s}" for s in names] + [f"v_{s}" for s in names] + ["F"]
    plant = ct.c2d(ct.ss(lin["A"], lin["B"], c, np.zeros((2 * n + 1, n))), h, "zoh")
    plant = ct.ss(plant.A, plant.B, plant.C, plant.D, h, inputs=[f"tau_{s}" for s in names],
                  outputs=outs, name="plant")
    parts = [plant]
    for i, s in zip(idx, names):
        comp = compensator_system(scenario, i)
        force = "F" if i == CONTACT_JOINT else f"F0_{s}"
        parts.append(ct.ss(comp.A, comp.B, comp.C, comp.D, h, inputs=[f"e_{s}", f"edot_{s}", force],
                           outputs=[f"z_{s}"], name=f"comp_{s}"))
        parts.append(ct.ss([], [], [], -np.eye(2), h, inputs=[f"x_{s}", f"v_{s}"],
                           outputs=[f"e_{s}", f"edot_{s}"], name=f"neg_{s}"))
        drive = f"T_{s}" if jacobi else f"tau_{s}"
        parts.append(ct.ss([], [], [], [[float(scenario.gains.k1[i]), 1.0]], h,
                           inputs=[f"z_{s}", f"m_{s}"], outputs=[drive], name=f"law_{s}"))
        if jacobi:
            parts.append(ct.ss([[0.0]], [[1.0]], [[1.0]], [[0.0]], h, inputs=[f"T_{s}"],
                               outputs=[f"tau_{s}"], name=f"exchange_{s}"))
        if i != CONTACT_JOINT:
            parts.append(ct.ss([], [], [], np.zeros((1, 1)), h, inputs=[f"unused_{s}"],
                               outputs=[f"F0_{s}"], name=f"noforce_{s}"))
    learning = ct.interconnect(parts, inplist=[f"m_{s}" for s in names],
                               outlist=[f"z_{s}" for s in names], inputs=[f"m_{s}" for s in names],
                               outputs=[f"z_{s}" for s in names], name="P", check_unused=False)
    return {"learning": learning, "delay": 2 if jacobi else 1, "joints": tuple(idx)}
