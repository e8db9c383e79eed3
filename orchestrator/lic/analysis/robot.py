"""Check 5 for a URDF robot (``plant.kind = "robot"``): learning along the reference, per axis.

The robot plant core (:mod:`robot_plant`) is linearised along the reference with pinocchio's
analytical derivatives (:func:`robot_plant.linearize.sampled_model`: inverse kinematics of
``X_d``, the inverse-dynamics torque, ``computeABADerivatives``; exact ZOH discretisation with
``τ_j = J_X(q_j)ᵀ T_j`` held), closed with the diagonal law (13) and compensator (16) as the
controller core runs them (:func:`closed_loop_matrices`; Gauss-Seidel or Jacobi), and lifted
over the trial (:meth:`~lic.analysis.lifted.TimeVaryingLearning.from_matrices`). For every
mode (free motion; contact with the scenario's ``K_s`` and further stiffnesses, the plane at
its nominal height) it reports, per axis with the other axes' learning off and for all axes
together: ``ρ(G)``, ``||G||``, ``max_k ||G^k||`` and the verdict (:data:`VERDICTS`).

All axes together are measured in the learning's own metric ``||z||² = Σ βk1_i z_i²``
(:func:`learning_metric`): ``βk1 z`` is the update (14) of the feedforward, so ``βk1 z_i²`` is
a power on every axis, length or angle, and the norm does not mix m/s with rad/s.

:func:`predicted_contraction` turns a trial's recorded ``z_k`` into the contraction the model
predicts for the next trial, ``||G z_k|| / ||z_k||`` per axis, to set against the
co-simulation's ``||z_{k+1}|| / ||z_k||``. The model is first order about the reference: it
holds for a trial that runs near it. Trial 0 (feedback only, ``m_0 = 0``) does not: the arm
sags under gravity and its joint rates leave the reference's by several ``v_c``, where the
linearised slope of the smooth Coulomb friction ``F_c tanh(q̇/v_c)`` is not the one the arm
feels; :func:`trajectory_model` linearises the same way along a recorded trial instead
(docs/robots.md: which trials each model predicts, measured).
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from lic_controller.law import compensator_discretization, compensator_gains

from ..scenario import Scenario
from .lifted import TimeVaryingLearning, _power_norms
from .linearize import Mode, contact_modes
from .verdict import VERDICTS, decide_verdict

COULOMB = ("slope", "ignore")
"""The smooth Coulomb friction in the linear model: its slope ``F_c/v_c sech²(q̇/v_c)`` at the
reference's joint rates, or left out (the linear model then has viscous friction only)."""


def robot_modes(scenario: Scenario, stiffnesses=()) -> list[Mode]:
    """Free motion, contact with the scenario's ``K_s`` and with each of ``stiffnesses`` [N/m]."""
    return contact_modes(scenario.environment.stiffness, stiffnesses)


def linearized_plant(scenario: Scenario, mode: Mode, coulomb: str = "slope"):
    """The plant core the model linearises: the scenario's robot (without Coulomb friction
    for ``coulomb = "ignore"``) and its plane at the nominal height with ``mode``'s ``K_s``."""
    from robot_plant.plant import RobotPlant

    if coulomb not in COULOMB:
        raise ValueError(f"coulomb must be one of {COULOMB}, got {coulomb!r}")
    robot = scenario.robot if coulomb == "slope" else replace(scenario.robot, coulomb_friction=0.0)
    env = scenario.environment
    plane = replace(env, stiffness=mode.stiffness, damping=env.damping if mode.stiffness else 0.0)
    return RobotPlant(robot, plane, scenario.trajectory.initial_position())


def closed_loop_matrices(scenario: Scenario, lin: dict):
    """``(A, B, C, delay)`` of the sampled closed loop around the linearised plant.

    State ``x = [δX, δẊ, y]`` (and the held ``T_{j-1}`` under the Jacobi master); the
    controller sees ``e = -δX``, ``ė = -δẊ`` and ``δF = K_j [δX, δẊ]``:
    ``z = a e + ė + y`` (15), ``T = k1 z + m`` (13), ``y ← φ y + γ (L_p e + L_v ė + L_r F)``
    (16) with the core's exact ZOH step.

    Parameters
    ----------
    lin : dict
        From :func:`robot_plant.linearize.sampled_model` (``A``, ``B``, ``force``), one entry
        per sample of the trial.
    """
    n, g, h = scenario.n, scenario.gains, scenario.grid.step_size
    ap, bp, force = lin["A"], lin["B"], lin["force"]
    samples = ap.shape[0]
    lp, lv, lr = compensator_gains(scenario.target, g)
    phi, gamma = compensator_discretization(g.alpha, h)
    jacobi = scenario.master == "jacobi"
    nx = 4 * n if jacobi else 3 * n
    c = np.zeros((n, nx))
    c[:, :n], c[:, n:2 * n], c[:, 2 * n:3 * n] = -np.diag(g.a), -np.eye(n), np.eye(n)
    k1c = g.k1[:, None] * c                                  # T = k1 z + m
    a = np.zeros((samples, nx, nx))
    b = np.zeros((samples, nx, n))
    comp = np.hstack([-np.diag(lp), -np.diag(lv)])[None] + lr[None, :, None] * force
    a[:, 2 * n:3 * n, :2 * n] = gamma[None, :, None] * comp
    a[:, 2 * n:3 * n, 2 * n:3 * n] = np.diag(phi)
    a[:, :2 * n, :2 * n] = ap
    if jacobi:                                               # the plant holds T_{j-1}
        a[:, :2 * n, 3 * n:] = bp
        a[:, 3 * n:, :] = k1c
        b[:, 3 * n:, :] = np.eye(n)
    else:
        a[:, :2 * n, :] += bp @ k1c
        b[:, :2 * n, :] = bp
    return a, b, c, 2 if jacobi else 1


def robot_learning_model(scenario: Scenario, mode: Mode, coulomb: str = "slope",
                         stride: int = 1, along=None) -> TimeVaryingLearning:
    """The lifted learning map ``z_{k+1} = G z_k`` of a robot scenario in ``mode``.

    Parameters
    ----------
    coulomb : {"slope", "ignore"}
        The Coulomb friction in the model (:data:`COULOMB`).
    stride : int
        Linearise every ``stride``-th sample (held in between), >= 1.
    along : object with ``sample(times) -> (X, Ẋ, Ẍ)``, optional
        The trajectory to linearise along (default: the scenario's reference).
    """
    from robot_plant.linearize import sampled_model

    if isinstance(stride, bool) or not isinstance(stride, (int, np.integer)) or stride < 1:
        from lic_controller.parameters import ParameterError
        raise ParameterError("stride", stride, "an integer >= 1 (samples)")
    plant = linearized_plant(scenario, mode, coulomb)
    h, samples = scenario.grid.step_size, scenario.grid.samples
    points = np.arange(0, samples, stride)
    lin = sampled_model(plant, scenario.trajectory if along is None else along, points * h, h)
    rep = np.minimum(np.arange(samples) // stride, points.size - 1)
    lin = {k: lin[k][rep] for k in ("A", "B", "force")}
    a, b, c, delay = closed_loop_matrices(scenario, lin)
    return TimeVaryingLearning.from_matrices(a, b, c, scenario.gains.learning_gain,
                                             scenario.gains.lead, delay)


class RecordedTrajectory:
    """A trial's recorded ``X, Ẋ, Ẍ`` as a reference (``sample(times)``), for
    :func:`robot_plant.linearize.sampled_model`: the piecewise quintic through the samples
    matching all three at every sample (``scipy.interpolate.BPoly.from_derivatives``)."""

    def __init__(self, time, X, Xdot, Xddot):
        from scipy.interpolate import BPoly

        self._x = BPoly.from_derivatives(np.asarray(time, dtype=float),
                                         np.stack([X, Xdot, Xddot], axis=1), extrapolate=True)
        self._v, self._a = self._x.derivative(1), self._x.derivative(2)

    def sample(self, times):
        times = np.asarray(times, dtype=float)
        return self._x(times), self._v(times), self._a(times)


def trajectory_model(scenario: Scenario, record, mode: Mode, coulomb: str = "slope",
                     stride: int = 1) -> TimeVaryingLearning:
    """:func:`robot_learning_model` linearised along a recorded trial's trajectory instead of
    the reference: the first-order map of the next trial's ``z`` about the trial that was run
    (for trial 0, whose trajectory is far from the reference).

    Parameters
    ----------
    record : lic.trial.TrialRecord
        The trial (``time``, ``X``, ``Xdot``, ``Xddot``).
    """
    return robot_learning_model(scenario, mode, coulomb, stride,
                                RecordedTrajectory(record.time, record.X, record.Xdot, record.Xddot))


def learning_metric(scenario: Scenario) -> np.ndarray:
    """Per axis the weight ``sqrt(βk1_i)`` of the norm ``||z||² = Σ βk1_i z_i²`` in which all
    axes together are measured (see the module docstring)."""
    return np.sqrt(scenario.gains.learning_gain)


class _Weighted:
    """``W G W⁻¹`` for a lifted map ``G`` and constant per-axis weights ``W``: the map in the
    norm ``||W z||`` (same spectrum as ``G``)."""

    def __init__(self, lifted, weights):
        self.lifted, self.w = lifted, np.asarray(weights, dtype=float)
        self.shape = lifted.shape

    def apply(self, z):
        return self.w * self.lifted.apply(z / self.w)

    def apply_transpose(self, y):
        return self.lifted.apply_transpose(y * self.w) / self.w


def _entry(scenario: Scenario, lifted, norm_of, trials: int, axes) -> dict:
    rho = lifted.spectral_radius()
    norms = _power_norms(norm_of.apply, norm_of.apply_transpose, lifted.shape, max(1, int(trials)),
                         1e-4, 40, stop_below_one=True)
    peak = int(np.argmax(norms))
    out = {"axes": [scenario.axis_names[i] for i in axes], "spectral_radius": rho,
           "lifted_norm": float(norms[0]), "transient_growth": float(max(1.0, norms[peak])),
           "transient_peak_trial": int(peak + 1) if norms[peak] > 1.0 else 0,
           "power_norms": [float(v) for v in norms], "trials_analyzed": int(trials),
           "verdict": decide_verdict(rho, norms[0])}
    out["suggestion"] = ""
    if out["verdict"] != VERDICTS[0]:
        if lifted.lead < lifted.delay:
            out["suggestion"] = f"set controller.lead = {lifted.delay}"
        elif len(axes) == 1:
            out["suggestion"] = ("raise k1 on this axis with its task-space inertia (Remark 5) "
                                 "or lower its beta")
        else:
            out["suggestion"] = "lower beta where the axes couple, or raise k1 (Remark 5)"
    return out


def robot_learning(scenario: Scenario, mode: Mode, trials: int = 10, coulomb: str = "slope",
                   stride: int = 1, model: TimeVaryingLearning | None = None) -> dict:
    """Check 5 of a robot scenario in ``mode``: axis name -> entry (that axis alone, the
    others' learning off; in the plain 2-norm) and ``"all"`` -> all axes together (in the
    norm of :func:`learning_metric`).

    Returns
    -------
    dict
        Each entry: ``axes``, ``spectral_radius``, ``lifted_norm``, ``transient_growth``,
        ``transient_peak_trial``, ``power_norms``, ``verdict``, ``suggestion``.
    """
    model = model or robot_learning_model(scenario, mode, coulomb, stride)
    out = {}
    for i, name in enumerate(scenario.axis_names):
        sub = model.restricted((i,))
        out[name] = _entry(scenario, sub, sub, trials, (i,))
    out["all"] = _entry(scenario, model, _Weighted(model, learning_metric(scenario)), trials,
                        tuple(range(scenario.n)))
    out["all"]["norm"] = "sum of beta k1 z^2 over the axes (the update's power)"
    return out


def analyze_robot(scenario: Scenario, stiffnesses=(), trials: int = 10, coulomb: str = "slope",
                  stride: int = 1) -> dict:
    """Check 5 of a robot scenario in every mode (:func:`robot_modes`), as a JSON-ready
    document: ``scenario``, ``plant``, ``settings``, ``time_varying`` -> mode ->
    :func:`robot_learning`, and ``verdict``: the verdict of every axis alone and of all
    together, in the worst mode."""
    modes = robot_modes(scenario, stiffnesses)
    report = {m.name: robot_learning(scenario, m, trials, coulomb, stride) for m in modes}
    order = {v: k for k, v in enumerate(VERDICTS)}
    worst = {}
    for groups in report.values():
        for group, entry in groups.items():
            if group not in worst or order[entry["verdict"]] > order[worst[group]]:
                worst[group] = entry["verdict"]
    return {"scenario": scenario.name, "plant": "robot",
            "settings": {"step_size": scenario.grid.step_size, "samples": scenario.grid.samples,
                         "lead": scenario.gains.lead, "master": scenario.master,
                         "trials_analyzed": int(trials), "coulomb_friction": coulomb,
                         "modes": {m.name: m.stiffness for m in modes}, "stride": int(stride),
                         "axes": list(scenario.axis_names)},
            "time_varying": report, "verdict": worst}


def predicted_contraction(model: TimeVaryingLearning, z) -> np.ndarray:
    """``||G z_k|| / ||z_k||`` per axis: the contraction of ``z`` (15) that the model predicts
    from trial ``k`` to ``k + 1``, from the ``z_k`` a trial recorded (shape (N, n))."""
    z = np.asarray(z, dtype=float)
    return np.linalg.norm(model.predict(z), axis=0) / np.linalg.norm(z, axis=0)


def format_robot_table(report: dict) -> str:
    """The human table of :func:`analyze_robot`: one row per axis (and all axes) and mode."""
    head = (f"{'axis':<6} {'mode':<19} {'ρ(G)':>8} {'||G||':>7} {'max||G^k||':>10} "
            f"{'peak k':>6}  verdict")
    rows = [head, "-" * len(head)]
    shown = {a: a.replace("phi_", "φ").replace("theta", "θ") for a in report["settings"]["axes"]}
    shown["all"] = "all"
    for mode, groups in report["time_varying"].items():
        for group, e in groups.items():
            rows.append(f"{shown.get(group, group):<6} {mode + ' LTV':<19} "
                        f"{e['spectral_radius']:>8.5f} {e['lifted_norm']:>7.4f} "
                        f"{e['transient_growth']:>10.3g} {e['transient_peak_trial']:>6d}  {e['verdict']}")
            if e.get("suggestion"):
                rows.append(f"{'':<26}-> {e['suggestion']}")
    s = report["settings"]
    rows.append(f"h = {s['step_size']:.6g} s, N = {s['samples']}, lead = {s['lead']}, master = "
                f"{s['master']}, horizon K = {s['trials_analyzed']} trials, Coulomb friction: "
                f"{s['coulomb_friction']}; linearised along the reference with pinocchio's "
                f"derivatives, every {s['stride']} sample(s); an axis alone in the 2-norm, all "
                f"axes in the norm sum(beta k1 z^2)")
    worst = report["verdict"]
    mono = [shown.get(g, g) for g, v in worst.items() if v == VERDICTS[0]]
    rows.append("monotonic in every mode: " + (", ".join(mono) if mono else "none"))
    return "\n".join(rows)
