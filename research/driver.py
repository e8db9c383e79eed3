"""A small in-process driver of the cores for the research of issue 16.

It steps the controller core (:mod:`lic_controller`), the plant core (:mod:`scara_plant`) and
the sensor models (:mod:`sensor_models`) exactly as the orchestrator's in-process engine
does with the Gauss-Seidel master (plant outputs at ``t_j`` -> sensors -> controller ->
torque held over ``[t_j, t_{j+1})``), without importing the orchestrator (which is being
reorganised). ``check_against_orchestrator()`` shows that it reproduces
``lic.reference_run.run_in_process`` bit for bit on the default scenario and with the
``[noise]`` section.

Per trial it records the true RMS impedance error (36) per joint (true plant signals), the
RMS of ``z`` (15) and, from the measured signals, the error as the controller sees it.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
import json
import os
import time

import numpy as np

from lic_controller.controller import LearningImpedanceController, SignalError
from lic_controller.law import impedance_error, rms
from lic_controller.memory import MemoryStore
from lic_controller.parameters import (LearningGains, TrialGrid, paper_gains, paper_grid,
                                       paper_target_impedance, TargetImpedance)
from lic_controller.reference import ReferenceTrajectory
from scara_plant.parameters import EnvironmentParameters, ScaraParameters
from scara_plant.plant import ScaraPlant
from sensor_models import SensorModel, SensorParameters

RESULTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results")


@dataclass
class Setup:
    """One scenario of the research runs (defaults: the paper's experiment, lic's default)."""

    target: TargetImpedance = field(default_factory=paper_target_impedance)
    gains: LearningGains = field(default_factory=paper_gains)
    grid: TrialGrid = field(default_factory=paper_grid)
    reference: ReferenceTrajectory = field(default_factory=ReferenceTrajectory)
    robot: ScaraParameters = field(default_factory=ScaraParameters)
    environment: EnvironmentParameters = field(default_factory=EnvironmentParameters)
    contact_height_variation: float = 0.002
    sensors: SensorParameters = field(default_factory=SensorParameters)
    seed: int = 0
    learning: bool = True
    controller_options: dict = field(default_factory=dict)

    def contact_heights(self, trials: int) -> np.ndarray:
        """``X_s`` per trial, as ``lic.scenario.Scenario.contact_heights``."""
        rng = np.random.default_rng(self.seed)
        return self.environment.contact_height + rng.uniform(-1.0, 1.0, trials) * self.contact_height_variation

    def with_gains(self, **kw) -> "Setup":
        g = self.gains
        args = dict(k1=g.k1, a=g.a, alpha=g.alpha, beta=g.beta, lead=g.lead, q_cutoff=g.q_cutoff,
                    q_order=g.q_order)
        args.update(kw)
        return replace(self, gains=LearningGains(**args))


def noise_sensors(position_std=1e-5, velocity_std=2e-3, force_std=0.5) -> SensorParameters:
    """The issue's ``[noise]`` section."""
    return SensorParameters(position_std=position_std, velocity_std=velocity_std, force_std=force_std)


@dataclass
class TrialResult:
    trial: int
    rms_w: list            # true impedance error (36), per joint
    rms_w_measured: list   # (36) from the measured X, Ẋ, F (Ẍ from the difference of the measured Ẋ)
    rms_z: list
    rms_e: list
    signals: dict | None = None


class Trials(list):
    """The TrialResults of a run; ``failure`` is ``(trial, message)`` if a trial was stopped."""

    failure = None


def run(setup: Setup, trials: int, keep=(), progress: bool = False, controller=None):
    """Run ``trials`` trials; returns (Trials, controller).

    ``keep``: trial indices whose time series are kept (X, Xdot, Xddot, F, T, m, z, w and the
    measured X, Xdot, F). A trial the controller stops (a non-finite signal: the run
    diverged) ends the run; ``Trials.failure`` says which and why.
    """
    heights = setup.contact_heights(trials)
    g = setup.grid
    h, samples = g.step_size, g.samples
    xd, xd_dot, xd_ddot = setup.reference.sample(g.times())
    store = MemoryStore()
    c = controller or LearningImpedanceController(setup.target, setup.gains, g, setup.reference,
                                                  learning=setup.learning, key="research",
                                                  store=store, **setup.controller_options)
    out = Trials()
    t0 = time.perf_counter()
    for k in range(trials):
        if k or controller is not None:   # a given controller goes on with its next trial
            c.next_trial()
        env = EnvironmentParameters(setup.environment.contact_stiffness, float(heights[k]),
                                    setup.environment.contact_damping)
        plant = ScaraPlant(setup.robot, env, setup.reference.initial_position())
        sensors = SensorModel(setup.sensors, h, setup.seed, k, samples)
        X, V, A, F, T, M, Z = (np.zeros((samples, 3)) for _ in range(7))
        XM, VM, FM = (np.zeros((samples, 3)) for _ in range(3))
        try:
            for j in range(samples):
                x, v, f = plant.q, plant.qd, plant.force
                X[j], V[j], F[j] = x, v, f
                mx, mv, mf = sensors.measure(j, x, v, f)
                XM[j], VM[j], FM[j] = mx, mv, mf
                tau, z, m = c.step(mx, mv, mf)
                T[j], Z[j], M[j] = tau, z, m
                plant.set_torque(tau)
                A[j] = plant.acceleration
                plant.step(h)
        except SignalError as exc:
            out.failure = (k, str(exc))
            if progress:
                print(f"  trial {k} stopped: {str(exc)[:160]}", flush=True)
            break
        w = impedance_error(setup.target, xd - X, xd_dot - V, xd_ddot - A, F)
        am = np.vstack([np.diff(VM, axis=0) / h, np.zeros((1, 3))])
        wm = impedance_error(setup.target, xd - XM, xd_dot - VM, xd_ddot - am, FM)
        res = TrialResult(k, rms(w).tolist(), rms(wm).tolist(), rms(Z).tolist(), rms(xd - X).tolist())
        if k in keep:
            res.signals = dict(X=X, Xdot=V, Xddot=A, F=F, T=T, m=M, z=Z, w=w, X_meas=XM,
                               Xdot_meas=VM, F_meas=FM)
        out.append(res)
        if progress and (k % 25 == 0 or k == trials - 1):
            print(f"  trial {k}: rms w = {np.round(res.rms_w, 4).tolist()} "
                  f"({time.perf_counter() - t0:.0f} s)", flush=True)
    return out, c


def rms_table(results) -> np.ndarray:
    """True RMS impedance error per trial and joint, shape (trials, 3)."""
    return np.array([r.rms_w for r in results])


def save(name: str, results, meta: dict) -> str:
    """Write the per-trial numbers to ``research/results/NAME.json``."""
    os.makedirs(RESULTS, exist_ok=True)
    path = os.path.join(RESULTS, f"{name}.json")
    doc = {"meta": meta, "rms_w": [r.rms_w for r in results],
           "rms_w_measured": [r.rms_w_measured for r in results],
           "rms_z": [r.rms_z for r in results], "rms_e": [r.rms_e for r in results]}
    with open(path, "w") as fh:
        json.dump(doc, fh)
    return path


def load(name: str) -> dict:
    with open(os.path.join(RESULTS, f"{name}.json")) as fh:
        return json.load(fh)


def check_against_orchestrator(trials: int = 3) -> None:
    """The driver equals ``lic.reference_run.run_in_process`` bit for bit (default and [noise])."""
    from lic.metrics import trial_metrics
    from lic.reference_run import run_in_process
    from lic.scenario import default_scenario

    for noise in ({}, {"position_std": 1e-5, "velocity_std": 2e-3, "force_std": 0.5}):
        sc = default_scenario().with_overrides({"noise": noise} if noise else {})
        ref = [trial_metrics(sc, r)["rms_impedance_error"] for r in run_in_process(sc, trials=trials)]
        setup = Setup(sensors=noise_sensors(**noise) if noise else SensorParameters())
        ours = [r.rms_w for r in run(setup, trials)[0]]
        assert ours == ref, (noise, ours, ref)
        print("driver == lic in-process:", "noise" if noise else "default", ours[-1])


if __name__ == "__main__":
    check_against_orchestrator()
