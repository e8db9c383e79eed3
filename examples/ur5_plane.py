"""The UR5 task's numbers that ``lic run`` and ``lic analyze`` do not print (docs/robots.md).

Usage (from the project folder; needs the ``robots`` extra: pip install pin example-robot-data)::

    .venv/bin/python examples/ur5_plane.py --kinematics            # along the reference
    .venv/bin/python examples/ur5_plane.py --contraction           # free motion, 5 trials, FMUs
    .venv/bin/python examples/ur5_plane.py --contraction --engine in-process --trials 4

``--kinematics``: every 300th sample of the reference, the diagonal of the task-space inertia
``Λ = (J_X M̄⁻¹ J_Xᵀ)⁻¹`` of (4), the eigenvalues of ``Λ⁻¹ diag(Λ)`` (how a diagonal gain
proportional to ``diag(Λ)`` spreads over the coupled modes), ``cond(J_X)`` and the plant's
fastest mode.

``--contraction``: the trials in free motion (the plane removed), and per trial ``k`` the
contraction ``||z_{k+1}|| / ||z_k||`` per axis against the analysis' prediction
``||G z_k|| / ||z_k||`` -- ``G`` linearised along the reference (what ``lic analyze`` uses) and
along trial ``k``'s recorded trajectory -- with each trial's largest joint-rate deviation from
the reference's in units of the Coulomb velocity ``v_c`` (how far the trial runs from the
point the reference model is linearised at).

The trials themselves: ``lic run --config examples/ur5-plane.toml``.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from lic.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]


def kinematics_along(scenario, every: int = 300):
    """Rows of :func:`main`'s ``--kinematics`` table (see the module docstring)."""
    import pinocchio as pin

    from lic.robots import make_plant

    plant = make_plant(scenario, scenario.contact_height)
    model = plant.robot_model.model
    data = model.createData()
    times = np.arange(0, scenario.grid.samples, every) * scenario.grid.step_size
    xd, _, _ = scenario.trajectory.sample(times)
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
        rows.append({"time": float(t), "inertia": np.diag(lam).tolist(),
                     "coupling": coupling.tolist(), "condition": plant.task.condition(jac),
                     "fastest": plant.fastest_mode()})
    return rows


def joint_rate_deviation(scenario, record, every: int = 10) -> np.ndarray:
    """Per joint, the largest ``|q̇ - q̇_d| / v_c`` over a trial (every ``every``-th sample;
    ``q̇`` from the recorded ``X, Ẋ`` by inverse kinematics and ``J_X⁻¹``)."""
    from lic.robots import make_plant
    from robot_plant.linearize import reference_joint_states

    plant = make_plant(scenario, scenario.contact_height)
    t = scenario.grid.times()[::every]
    _, qd_ref, _ = reference_joint_states(plant, *scenario.trajectory.sample(t))
    q, out = plant.robot_model.q0, np.zeros(plant.n)
    for j, (x, v) in enumerate(zip(record.X[::every], record.Xdot[::every])):
        q = plant.task.inverse(x, q)
        qd = np.linalg.solve(plant.task.jacobian(q, check=False), v)
        out = np.maximum(out, np.abs(qd - qd_ref[j]))
    return out / scenario.robot.coulomb_velocity


def contraction(scenario, trials: int = 5, engine: str = "fmu", build_dir="build"):
    """Rows of ``--contraction`` (see the module docstring)."""
    from lic.analysis.linearize import Mode
    from lic.analysis.robot import predicted_contraction, robot_learning_model, trajectory_model
    from lic.experiment import run_scenario

    free = scenario.with_overrides({"environment": {"contact_stiffness": 0.0}})
    result = run_scenario(free, trials=trials, engine=engine, build_dir=build_dir)
    mode = Mode("free", 0.0)
    reference = robot_learning_model(free, mode)
    rows = []
    for k in range(trials - 1):
        z, z_next = result.records[k].z, result.records[k + 1].z
        along = trajectory_model(free, result.records[k], mode)
        rows.append({"trial": k,
                     "simulated": np.linalg.norm(z_next, axis=0) / np.linalg.norm(z, axis=0),
                     "reference": predicted_contraction(reference, z),
                     "trajectory": predicted_contraction(along, z),
                     "rate_deviation": joint_rate_deviation(free, result.records[k])})
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", default=str(ROOT / "examples" / "ur5-plane.toml"))
    ap.add_argument("--kinematics", action="store_true")
    ap.add_argument("--contraction", action="store_true")
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--engine", choices=("fmu", "in-process"), default="fmu")
    ap.add_argument("--build-dir", default="build")
    args = ap.parse_args(argv)
    scenario = load_scenario(args.scenario)
    if not (args.kinematics or args.contraction):
        ap.error("say --kinematics or --contraction (the trials: lic run --config FILE)")
    if args.kinematics:
        for row in kinematics_along(scenario):
            print(f"t = {row['time']:6.3f} s: diag Λ = {np.round(row['inertia'], 3).tolist()}  "
                  f"cond J_X = {row['condition']:.2f}  fastest mode {row['fastest']:.1f} 1/s  "
                  f"eig(Λ⁻¹ diag Λ) = {np.round(row['coupling'], 2).tolist()}")
    if args.contraction:
        names = ", ".join(scenario.axis_labels)
        print(f"free motion, engine {args.engine}; per axis ({names}):")
        for row in contraction(scenario, args.trials, args.engine, args.build_dir):
            k = row["trial"]
            rel = lambda p: np.round(p / row["simulated"] - 1.0, 3).tolist()  # noqa: E731
            print(f"trial {k} -> {k + 1}: simulated {np.round(row['simulated'], 3).tolist()}\n"
                  f"    predicted along the reference {np.round(row['reference'], 3).tolist()} "
                  f"(relative {rel(row['reference'])})\n"
                  f"    predicted along trial {k}      {np.round(row['trajectory'], 3).tolist()} "
                  f"(relative {rel(row['trajectory'])})\n"
                  f"    trial {k}'s largest |q̇ - q̇_d| / v_c per joint "
                  f"{np.round(row['rate_deviation'], 2).tolist()}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
