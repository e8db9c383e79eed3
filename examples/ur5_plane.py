"""The paper's task on a UR5, in-process: the numpy controller core against the robot plant core.

Usage (from the project folder; needs the ``robots`` extra: pinocchio, example-robot-data)::

    .venv/bin/python examples/ur5_plane.py examples/ur5-plane.toml            # 30 trials
    .venv/bin/python examples/ur5_plane.py examples/ur5-plane.toml --trials 5
    .venv/bin/python examples/ur5_plane.py examples/ur5-plane.toml --json out.json

It reads the draft scenario file (the scenario reader does not know the robot sections
yet), runs the trials as the orchestrator's in-process run does for the SCARA (Gauss-Seidel:
plant outputs -> controller -> plant, the torque held over the sample; a fresh plant at
rest at ``X_d(0)`` every trial, the plane's height changing per trial) and prints the RMS
impedance error (36) per axis and trial, and its ratio to trial 0's.
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass
import json
import sys
import time
import tomllib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
for sub in ("plant", "fmu_src"):
    if str(ROOT / sub) not in sys.path:
        sys.path.insert(0, str(ROOT / sub))

from lic_controller import (LearningGains, LearningImpedanceController, MemoryStore,  # noqa: E402
                            TargetImpedance, TrialGrid)
from lic_controller.law import impedance_error, rms  # noqa: E402
from lic_controller.parameters import SafetyLimits  # noqa: E402
from lic_controller.waypoints import WaypointTrajectory  # noqa: E402
from robot_plant import PlaneParameters, RobotParameters, RobotPlant  # noqa: E402

AXES = ("x", "y", "z", "phi_x", "phi_y", "phi_z")


@dataclass
class UR5Task:
    """The scenario of the draft file, as core objects."""

    data: dict
    target: TargetImpedance
    gains: LearningGains
    grid: TrialGrid
    trajectory: WaypointTrajectory
    robot: RobotParameters
    plane: PlaneParameters
    trials: int
    seed: int
    height_variation: float
    limits: SafetyLimits

    @classmethod
    def from_file(cls, path) -> "UR5Task":
        with open(path, "rb") as f:
            return cls.from_dict(tomllib.load(f))

    @classmethod
    def from_dict(cls, data: dict) -> "UR5Task":
        c, t, r, e = data["controller"], data["trial"], data["robot"], data["environment"]
        robot_keys = dict(r)
        if robot_keys.get("orientation_reference") == []:
            robot_keys["orientation_reference"] = None
        for key in ("task_joints", "viscous_friction", "coulomb_friction", "armature",
                    "initial_configuration", "orientation_reference"):
            if isinstance(robot_keys.get(key), list):
                robot_keys[key] = tuple(robot_keys[key])
        return cls(
            data=data,
            target=TargetImpedance(c["inertia"], c["damping"], c["stiffness"]),
            gains=LearningGains(c["k1"], c["a"], c["alpha"], c["beta"], c.get("lead", 1)),
            grid=TrialGrid(t["step_size"], t["samples"]),
            trajectory=WaypointTrajectory.from_waypoints(data["trajectory"]["waypoints"]),
            robot=RobotParameters(**robot_keys),
            plane=PlaneParameters(tuple(e["contact_normal"]), e["contact_height"],
                                  e["contact_stiffness"], e.get("contact_damping", 0.0)),
            trials=t.get("trials", 30), seed=t.get("seed", 0),
            height_variation=e.get("contact_height_variation", 0.0),
            limits=SafetyLimits(c.get("torque_limit", 0.0) or np.zeros(len(c["k1"])),
                                c.get("divergence_bound", 0.0) or np.zeros(len(c["k1"]))))

    def with_controller(self, **changes) -> "UR5Task":
        """The task with some controller keys changed (``k1=[...]``, ``beta=[...]``, ...)."""
        data = json.loads(json.dumps(self.data))
        data["controller"].update({k: list(v) if hasattr(v, "__len__") else v
                                   for k, v in changes.items()})
        return UR5Task.from_dict(data)

    def heights(self, trials: int) -> np.ndarray:
        """The plane's height per trial: nominal plus a seeded uniform offset (as the SCARA's)."""
        rng = np.random.default_rng(self.seed)
        return self.plane.height + rng.uniform(-1.0, 1.0, trials) * self.height_variation

    def plant(self, height: float, substeps: int | None = None) -> RobotPlant:
        robot = self.robot if substeps is None else \
            RobotParameters(**{**self.robot.__dict__, "substeps": substeps})
        plane = PlaneParameters(self.plane.normal, float(height), self.plane.stiffness,
                                self.plane.damping)
        return RobotPlant(robot, plane, self.trajectory.initial_position())

    def controller(self, learning: bool = True, store: MemoryStore | None = None):
        return LearningImpedanceController(self.target, self.gains, self.grid,
                                           reference=self.trajectory, learning=learning,
                                           store=MemoryStore() if store is None else store,
                                           limits=self.limits)


@dataclass
class Record:
    """One trial's signals at the samples, each ``(N, n)``."""

    X: np.ndarray
    Xdot: np.ndarray
    Xddot: np.ndarray
    F: np.ndarray
    T: np.ndarray
    z: np.ndarray
    m: np.ndarray
    height: float
    wall_time_s: float
    plant_time_s: float


def run_trial(task: UR5Task, controller, height: float) -> Record:
    """One trial, Gauss-Seidel (plant outputs -> controller -> plant), as lic's in-process run."""
    n, samples, h = task.target.n, task.grid.samples, task.grid.step_size
    plant = task.plant(height)
    rec = Record(*(np.zeros((samples, n)) for _ in range(7)), float(height), 0.0, 0.0)
    start = time.perf_counter()
    in_plant = 0.0
    for j in range(samples):
        x, x_dot, force = plant.X, plant.Xdot, plant.force
        rec.X[j], rec.Xdot[j], rec.F[j] = x, x_dot, force
        T, z, m = controller.step(x, x_dot, force)
        rec.T[j], rec.z[j], rec.m[j] = T, z, m
        s = time.perf_counter()
        plant.set_torque(T)
        rec.Xddot[j] = plant.acceleration
        plant.step(h)
        in_plant += time.perf_counter() - s
    rec.wall_time_s = time.perf_counter() - start
    rec.plant_time_s = in_plant
    return rec


def impedance_rms(task: UR5Task, rec: Record) -> np.ndarray:
    """RMS over the trial of the impedance error (36), per axis [N, N m]."""
    xd, xd_dot, xd_ddot = task.trajectory.sample(task.grid.times())
    return rms(impedance_error(task.target, xd - rec.X, xd_dot - rec.Xdot, xd_ddot - rec.Xddot,
                               rec.F))


def run(task: UR5Task, trials: int | None = None, progress=None):
    """All trials; returns ``(rms per trial (K, n), records of the first and last trial)``."""
    trials = task.trials if trials is None else trials
    heights = task.heights(trials)
    controller = None
    out, first, last = [], None, None
    for k in range(trials):
        if controller is None:
            controller = task.controller()
        else:
            controller.next_trial()
        rec = run_trial(task, controller, heights[k])
        out.append(impedance_rms(task, rec))
        first = first or rec
        last = rec
        if progress:
            progress(k, rec, out[-1], out[0])
    return np.array(out), first, last


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", default=str(ROOT / "examples" / "ur5-plane.toml"))
    ap.add_argument("--trials", type=int, default=None)
    ap.add_argument("--json", default=None, help="write the per-trial RMS errors here")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=JSON",
                    help="override a controller key, e.g. --set 'k1=[200,200,200,15,12,4]'")
    ap.add_argument("--robot", action="append", default=[], metavar="KEY=JSON",
                    help="override a robot key, e.g. --robot coulomb_friction=0")
    ap.add_argument("--plane-stiffness", type=float, default=None, help="K_s [N/m]")
    ap.add_argument("--kinematics", action="store_true",
                    help="instead of the trials: task-space inertia, cond(J_X) and the fastest "
                         "mode along the reference")
    ap.add_argument("--analyze", action="store_true",
                    help="instead of the trials: the lifted learning map (contact and free motion) "
                         "and the predicted against the simulated contraction in free motion")
    args = ap.parse_args(argv)
    task = UR5Task.from_file(args.scenario)
    if args.set:
        task = task.with_controller(**{k: json.loads(v) for k, v in
                                       (item.split("=", 1) for item in args.set)})
    if args.robot:
        changes = {k: json.loads(v) for k, v in (item.split("=", 1) for item in args.robot)}
        changes = {k: tuple(v) if isinstance(v, list) else v for k, v in changes.items()}
        task = UR5Task(**{**task.__dict__,
                          "robot": RobotParameters(**{**task.robot.__dict__, **changes})})
    if args.plane_stiffness is not None:
        task = UR5Task(**{**task.__dict__, "plane": PlaneParameters(
            task.plane.normal, task.plane.height, args.plane_stiffness, task.plane.damping)})
    if args.kinematics:
        for row in kinematics_along(task):
            print(f"t = {row['time']:6.3f} s: diag Λ = {np.round(row['inertia'], 3).tolist()}  "
                  f"cond J_X = {row['condition']:.2f}  fastest mode {row['fastest']:.1f} 1/s  "
                  f"eig(Λ⁻¹ diag Λ) = {np.round(row['coupling'], 2).tolist()}")
        return
    if args.analyze:
        for name, ks in (("contact", None), ("free", 0.0)):
            report, model = analyze(task, ks, trials=5)
            for axes, entry in report.items():
                print(f"{name:7s} {axes:6s} spectral radius {entry['spectral_radius']:.4f}  "
                      f"||G^k||, k = 1..5: {np.round(entry['power_norms'], 3).tolist()}", flush=True)
        for row in contraction(task, 5, model=model):
            print(f"free motion, trial {row['trial']} -> {row['trial'] + 1}: contraction "
                  f"||z_k+1||/||z_k|| predicted {np.round(row['predicted'], 3).tolist()} "
                  f"simulated {np.round(row['simulated'], 3).tolist()}")
        return

    def progress(k, rec, w, w0):
        ratio = " ".join(f"{v:6.3f}" for v in w / w0)
        print(f"trial {k:2d}: RMS w = {np.array2string(w, precision=3)}  ratio {ratio}  "
              f"max f = {rec.F[:, :3].max():5.1f} N  plant {rec.plant_time_s / task.grid.samples * 1e6:5.1f} "
              f"µs/sample, trial {rec.wall_time_s:.2f} s", flush=True)

    w, _, _ = run(task, args.trials, progress)
    ratio = w[-1] / w[0]
    print("axes:", ", ".join(AXES[:task.target.n]))
    print("RMS impedance error, trial 0:", np.array2string(w[0], precision=4))
    print(f"RMS impedance error, trial {len(w) - 1}:", np.array2string(w[-1], precision=4))
    print("ratio:", np.array2string(ratio, precision=4), "-> every axis <= 10 %:",
          bool(np.all(ratio <= 0.10)))
    if args.json:
        Path(args.json).write_text(json.dumps({"axes": list(AXES[:task.target.n]),
                                               "rms_impedance_error": w.tolist(),
                                               "ratio_last_to_first": ratio.tolist()}, indent=1))


# -- the lifted learning map of the linearised loop (the analysis' machinery) -------------
def lifted_model(task: UR5Task, stiffness: float | None = None, stride: int = 1):
    """The linear time-varying lifted learning map ``z_{k+1} = G z_k`` of the UR5 task.

    The plant core linearised along the reference (:func:`robot_plant.linearize.sampled_model`,
    pinocchio's analytical ABA derivatives) closed with the diagonal law (13) and
    compensator (16) exactly as the controller core runs them (Gauss-Seidel), in the
    analysis' :class:`lic.analysis.TimeVaryingLearning` (its chunked products, spectral radius
    and power iteration), built from the matrices instead of a SCARA scenario.

    Parameters
    ----------
    stiffness : float, optional
        ``K_s`` of the plane (default the task's; 0: free motion).
    stride : int
        Linearise every ``stride``-th sample (held in between).
    """
    from lic import analysis
    from lic_controller.law import compensator_discretization, compensator_gains
    from robot_plant.linearize import sampled_model

    ks = task.plane.stiffness if stiffness is None else stiffness
    plane = PlaneParameters(task.plane.normal, task.plane.height, ks, task.plane.damping)
    plant = RobotPlant(task.robot, plane, task.trajectory.initial_position())
    h, N = task.grid.step_size, task.grid.samples
    points = np.arange(0, N, stride)
    lin = sampled_model(plant, task.trajectory, points * h, h)
    rep = np.minimum(np.arange(N) // stride, points.size - 1)
    A, B, K = lin["A"][rep], lin["B"][rep], lin["force"][rep]
    n = task.target.n
    g = task.gains
    lp, lv, lr = compensator_gains(task.target, g)
    phi, gamma = compensator_discretization(g.alpha, h)
    C = np.hstack([-np.diag(g.a), -np.eye(n), np.eye(n)])
    acl = np.zeros((N, 3 * n, 3 * n))
    acl[:, :2 * n, :2 * n] = A
    acl[:, :2 * n, :] += B @ (g.k1[:, None] * C)          # T = k1 z + m
    comp = np.hstack([-np.diag(lp), -np.diag(lv)])[None] + lr[None, :, None] * K
    acl[:, 2 * n:, :2 * n] = gamma[None, :, None] * comp
    acl[:, 2 * n:, 2 * n:] = np.diag(phi)
    bcl = np.zeros((N, 3 * n, n))
    bcl[:, :2 * n] = B

    class RobotLearning(analysis.TimeVaryingLearning):
        def __init__(self):                                 # noqa: D107 - matrices, not a scenario
            self.samples, self.channels = N, n
            self._setup(g.learning_gain, g.lead, 1)
            self.A, self.B, self.C = acl, bcl, C
            self._at = np.ascontiguousarray(np.swapaxes(acl, 1, 2))
            self._chunks = self._build_chunks(64)

    return RobotLearning(), lin


def analyze(task: UR5Task, stiffness: float | None = None, trials: int = 10, stride: int = 1):
    """Spectral radius, ``||G||`` and ``max_k ||G^k||`` of the lifted map, all axes together and
    per axis (the others' learning off)."""
    model, _ = lifted_model(task, stiffness, stride)
    out = {"all": {"spectral_radius": model.spectral_radius(),
                   "power_norms": model.power_norms(trials, tol=1e-4, max_iter=40).tolist()}}
    for i, name in enumerate(AXES[:task.target.n]):
        sub = model.restricted((i,))
        out[name] = {"spectral_radius": sub.spectral_radius(),
                     "power_norms": sub.power_norms(trials, tol=1e-4, max_iter=40).tolist()}
    return out, model


def contraction(task: UR5Task, trials: int = 4, stride: int = 1, model=None):
    """Per-trial contraction of ``z`` per axis in free motion: the lifted map's prediction
    ``||G z_k|| / ||z_k||`` against the simulation's ``||z_{k+1}|| / ||z_k||``."""
    free = PlaneParameters(task.plane.normal, task.plane.height, 0.0, 0.0)
    task = UR5Task(**{**task.__dict__, "plane": free})
    model = model or lifted_model(task, 0.0, stride)[0]
    controller = task.controller()
    zs = []
    for k in range(trials):
        if k:
            controller.next_trial()
        run_trial(task, controller, free.height)
        zs.append(controller.z_record.copy())
    rows = []
    for k in range(trials - 1):
        norm = np.linalg.norm(zs[k], axis=0)
        rows.append({"trial": k,
                     "predicted": (np.linalg.norm(model.predict(zs[k]), axis=0) / norm).tolist(),
                     "simulated": (np.linalg.norm(zs[k + 1], axis=0) / norm).tolist()})
    return rows


def kinematics_along(task: UR5Task, every: int = 300):
    """Along the reference: the diagonal of the task-space inertia ``Λ = (J_X M̄⁻¹ J_Xᵀ)⁻¹`` of
    (4), the eigenvalues of ``Λ⁻¹ diag(Λ)`` (how a diagonal gain proportional to ``diag(Λ)``
    spreads over the coupled modes), the condition number of ``J_X`` and the plant's fastest
    mode (:meth:`RobotPlant.fastest_mode`)."""
    import pinocchio as pin
    plant = task.plant(task.plane.height)
    model = plant.robot_model.model
    data = model.createData()
    times = np.arange(0, task.grid.samples, every) * task.grid.step_size
    xd, _, _ = task.trajectory.sample(times)
    q = plant.q
    rows = []
    for t, x in zip(times, xd):
        q = plant.task.inverse(x, q)
        jac = plant.task.jacobian(q)
        mass = pin.crba(model, data, q)
        mass = np.triu(mass) + np.triu(mass, 1).T
        lam = np.linalg.inv(jac @ np.linalg.solve(mass, jac.T))
        plant.set_state({"q": q.tolist(), "qd": [0.0] * plant.n, "T": [0.0] * plant.n,
                         "tau": [0.0] * plant.n})
        coupling = np.sort(np.linalg.eigvals(np.linalg.solve(lam, np.diag(np.diag(lam)))).real)
        rows.append({"time": float(t), "inertia": np.diag(lam).tolist(), "coupling": coupling.tolist(),
                     "condition": plant.task.condition(jac), "fastest": plant.fastest_mode()})
    return rows


if __name__ == "__main__":
    main()
