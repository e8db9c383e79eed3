"""The URDF robot plant's integrator: accuracy against a tight solve_ivp reference, and cost.

Run from the project folder (needs the ``robots`` extra: pinocchio, example-robot-data)::

    .venv/bin/python benchmarks/bench_robot_plant.py                  # both parts
    .venv/bin/python benchmarks/bench_robot_plant.py --samples 1200   # a shorter replay

1. A trial of the UR5 task (``examples/ur5-plane.toml``'s plant, reference and gains; the
   learned profile of trial 0, i.e. feedback only) is run on the cores and its joint torques
   ``τ_j`` (held over each sample) are recorded.
2. The torque sequence is replayed open loop with fixed-step RK4 and 1, 2, 4, 8 sub-steps
   per sample (the plant's integrator, with its split at the plane's surface), and with
   ``scipy.integrate.solve_ivp`` (DOP853, rtol 1e-12, atol 1e-12, the surface crossing as a
   terminal event, restarted) as the reference.
3. Reported per sub-step count: the largest *local* error (one sample from the reference's
   state) and the largest *global* error over the replay, in the task space (position [m],
   rotation [rad]) and in the contact force [N]; and the cost of one sample (integration
   plus the outputs ``X, Ẋ, Ẍ, F`` and ``τ = J_Xᵀ T``) in process time, per chunk of 60
   samples: the smallest chunk and the median, with one pinocchio ``aba`` call measured the
   same way as the yardstick of the machine's state.
4. The closed loop: three learning trials with 1, 2, 4 sub-steps against 8 (largest
   difference of ``X`` and ``F`` in the third trial, and of its RMS impedance error).

Nothing here asserts a time.
"""
from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

from lic.reference_run import make_controller, run_in_process
from lic.robots import make_plant
from lic.scenario import load_scenario
from lic_controller.law import impedance_error, rms
from lic_controller.memory import MemoryStore
from robot_plant import RobotPlant

ROOT = Path(__file__).resolve().parents[1]


def record_torques(task, samples: int):
    """A feedback-only trial: initial state and the joint torque held over each sample."""
    controller = make_controller(task, store=MemoryStore(), learning=False)
    plant = make_plant(task, task.contact_heights()[0])
    q0, v0 = plant.q.copy(), plant.qd.copy()
    tau = np.zeros((samples, plant.n))
    h = task.grid.step_size
    for j in range(samples):
        T, _, _ = controller.step(plant.X, plant.Xdot, plant.force)
        plant.set_torque(T)
        tau[j] = plant.tau
        plant.step(h)
    return plant, q0, v0, tau


def reference_replay(plant: RobotPlant, q0, v0, tau, h):
    """``(q, q̇)`` at every sample by solve_ivp, split at the plane's surface."""
    dyn = plant.dynamics
    n = plant.n
    out = np.zeros((tau.shape[0] + 1, 2 * n))
    y = np.concatenate([q0, v0])
    out[0] = y

    def surface(t, y):
        return dyn.depth(y[:n])

    surface.terminal = True
    tight = dict(method="DOP853", rtol=1e-12, atol=1e-12)
    for j in range(tau.shape[0]):
        u = tau[j]

        def rhs(t, y):
            return np.concatenate([y[n:], dyn.acc(y[:n], y[n:], u)[0]])

        sol = solve_ivp(rhs, (0.0, h), y, events=surface, **tight)
        y = sol.y[:, -1]
        if sol.status == 1 and sol.t[-1] < h:     # stopped at the surface: on to the end
            # (a second crossing within one sample does not occur in this replay)
            y = solve_ivp(rhs, (sol.t[-1], h), y, **tight).y[:, -1]
        out[j + 1] = y
    return out


def rk4_replay(plant: RobotPlant, q0, v0, tau, h, substeps, ref=None):
    """``(q, q̇)`` at every sample by the plant's RK4; with ``ref`` each sample starts there
    (local errors)."""
    dyn = plant.dynamics
    n = plant.n
    out = np.zeros((tau.shape[0] + 1, 2 * n))
    q, v = q0.copy(), v0.copy()
    out[0, :n], out[0, n:] = q, v
    for j in range(tau.shape[0]):
        if ref is not None:
            q, v = ref[j, :n].copy(), ref[j, n:].copy()
        a1, _, d0 = dyn.acc(q, v, tau[j])
        q, v, _ = dyn.integrate(q, v, a1, tau[j], h / substeps, substeps, d0)
        out[j + 1, :n], out[j + 1, n:] = q, v
    return out


def task_errors(plant: RobotPlant, states, ref):
    """Largest position [m], rotation [rad] and contact-force [N] differences."""
    n = plant.n
    pos = rot = force = 0.0
    for y, r in zip(states, ref):
        xa, ja, _ = plant.task.kinematics(y[:n], None, check=False)
        xb, jb, _ = plant.task.kinematics(r[:n], None, check=False)
        fa = plant.dynamics.contact_at(xa, ja[:3], y[n:])[0]
        fb = plant.dynamics.contact_at(xb, jb[:3], r[n:])[0]
        pos = max(pos, float(np.max(np.abs(xa[:3] - xb[:3]))))
        rot = max(rot, float(np.max(np.abs(xa[3:6] - xb[3:6]))))
        force = max(force, abs(fa - fb))
    return pos, rot, force


def with_substeps(task, substeps: int):
    return task.with_overrides({"robot": {"substeps": substeps}})


def sample_cost(task, substeps: int, reps: int, chunk: int = 60):
    """Cost of one plant sample [µs]: ``set_torque``, ``Ẍ``, ``step`` (outputs included).

    Process time per chunk of ``chunk`` samples of a recorded trial's torques, over ``reps``
    replays: the smallest chunk and the median (a shared machine inflates the median).
    """
    controller = make_controller(task, store=MemoryStore(), learning=False)
    height = task.contact_heights()[0]
    plant = make_plant(task, height)
    h = task.grid.step_size
    Ts = []
    for _ in range(task.grid.samples):             # the torques of a real trial
        T, _, _ = controller.step(plant.X, plant.Xdot, plant.force)
        Ts.append(T.tolist())
        plant.step(h, T)
    costs = []
    for _ in range(reps):
        plant = make_plant(with_substeps(task, substeps), height)
        for start in range(0, len(Ts), chunk):
            t = time.process_time()
            for T in Ts[start:start + chunk]:
                plant.set_torque(T)
                plant.acceleration
                plant.step(h)
            costs.append((time.process_time() - t) / len(Ts[start:start + chunk]) * 1e6)
    return min(costs), statistics.median(costs)


def aba_cost(plant: RobotPlant, reps: int = 200, calls: int = 50):
    """One pinocchio ``aba`` call [µs], smallest and median of ``reps`` batches (the yardstick)."""
    import pinocchio as pin
    model = plant.robot_model.model
    data = model.createData()
    q, v, tau = plant.q.copy(), np.full(plant.n, 0.1), np.ones(plant.n)
    costs = []
    for _ in range(reps):
        t = time.process_time()
        for _ in range(calls):
            pin.aba(model, data, q, v, tau)
        costs.append((time.process_time() - t) / calls * 1e6)
    return min(costs), statistics.median(costs)


def closed_loop_difference(task, substeps: int, reference: int = 8, trials: int = 3):
    """Three learning trials with ``substeps`` against ``reference`` sub-steps: the largest
    difference of ``X`` [m, rad] and ``F`` [N] in the last trial and of its RMS (36), relative."""
    xd, xd_dot, xd_ddot = task.trajectory.sample(task.grid.times())
    out = []
    for s in (substeps, reference):
        last = run_in_process(with_substeps(task, s), trials)[-1]
        w = rms(impedance_error(task.target, xd - last.X, xd_dot - last.Xdot,
                                xd_ddot - last.Xddot, last.F))
        out.append((last, w))
    (last, w), (last_ref, w_ref) = out
    return (float(np.max(np.abs(last.X - last_ref.X))), float(np.max(np.abs(last.F - last_ref.F))),
            float(np.max(np.abs(w - w_ref) / w_ref)))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=3600, help="samples replayed (default 3600)")
    ap.add_argument("--reps", type=int, default=3, help="replays of the trial for the cost")
    ap.add_argument("--substeps", default="1,2,4,8")
    args = ap.parse_args(argv)
    task = load_scenario(str(ROOT / "examples" / "ur5-plane.toml"))
    h = task.grid.step_size
    plant, q0, v0, tau = record_torques(task, args.samples)
    print(f"replay of {args.samples} samples of a feedback-only UR5 trial "
          f"(contact crossings in it: {plant.crossings})")
    t = time.perf_counter()
    ref = reference_replay(plant, q0, v0, tau, h)
    print(f"solve_ivp reference: {time.perf_counter() - t:.1f} s")
    lo, med = aba_cost(plant)
    print(f"yardstick: one pinocchio aba call {lo:.2f} µs (smallest batch), {med:.2f} µs (median)")
    print("substeps | local max |Δp| [m] |Δφ| [rad] |ΔF| [N] | global max |Δp| [m] |Δφ| [rad] "
          "|ΔF| [N] | cost [µs/sample] smallest chunk, median")
    for s in (int(v) for v in args.substeps.split(",")):
        local = rk4_replay(plant, q0, v0, tau, h, s, ref=ref)
        glob = rk4_replay(plant, q0, v0, tau, h, s)
        le = task_errors(plant, local, ref)
        ge = task_errors(plant, glob, ref)
        lo, med = sample_cost(task, s, args.reps)
        print(f"{s:8d} | {le[0]:.2e} {le[1]:.2e} {le[2]:.2e} | {ge[0]:.2e} {ge[1]:.2e} "
              f"{ge[2]:.2e} | {lo:.1f}, {med:.1f}", flush=True)
    print("closed loop (3 learning trials) against 8 sub-steps: max |ΔX| [m, rad], max |ΔF| [N], "
          "max relative Δ RMS(36) of the last trial")
    for s in (int(v) for v in args.substeps.split(",")):
        if s < 8:
            dx, df, dw = closed_loop_difference(task, s)
            print(f"{s:8d} | {dx:.2e} {df:.2e} {dw:.2e}", flush=True)


if __name__ == "__main__":
    main()
