"""The URDF robot plant core (UR5): task space, torques, contact, singularity, integration.

Needs the optional ``robots`` extra (pinocchio, example-robot-data); skipped without it.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from robot_packages import require_robot_packages

pin = require_robot_packages()

from scipy.integrate import solve_ivp  # noqa: E402

from robot_plant import (ParameterError, PlaneParameters, PlantInputError, RobotParameters,  # noqa: E402
                         RobotPlant, SingularityError)
from robot_plant import model as model_module  # noqa: E402
from robot_plant.task_space import rotation_vector_acceleration  # noqa: E402

H = 1.0 / 244.0
FREE = PlaneParameters(stiffness=0.0)
NO_FRICTION = dict(viscous_friction=0.0, coulomb_friction=0.0)


def plant_at(q=None, plane=FREE, **robot):
    if q is not None:
        robot["initial_configuration"] = tuple(q)
    return RobotPlant(RobotParameters(**robot), plane)


def random_states(count, seed=0, spread=0.3):
    rng = np.random.default_rng(seed)
    q0 = np.array(RobotParameters().initial_configuration)
    for _ in range(count):
        yield q0 + rng.uniform(-spread, spread, 6), rng.uniform(-1.0, 1.0, 6)


def mass_matrix(plant, q):
    m = plant.robot_model.model
    M = pin.crba(m, m.createData(), q)
    return np.triu(M) + np.triu(M, 1).T


def gravity_torque(plant, q):
    m = plant.robot_model.model
    return pin.computeGeneralizedGravity(m, m.createData(), q)


# -- the model ---------------------------------------------------------------------------
def test_the_default_robot_is_example_robot_datas_ur5():
    plant = plant_at()
    assert Path(plant.robot_model.urdf).name == "ur5_robot.urdf"
    assert plant.n == 6
    assert plant.robot_model.model.frames[plant.robot_model.frame].name == "tool0"
    # the start pose: tool point 0.61 m in front of the base, the tool pointing down, X = [p, 0]
    assert plant.X[:3] == pytest.approx([0.6099, 0.1092, 0.2502], abs=1e-4)
    assert plant.X[3:] == pytest.approx([0.0, 0.0, 0.0], abs=1e-12)
    np.testing.assert_allclose(plant.task.R0[:, 2], [0.0, 0.0, -1.0], atol=1e-3)


def test_bad_robot_parameters_are_named():
    with pytest.raises(ParameterError) as err:
        plant_at(end_effector="no_such_frame")
    assert err.value.name == "robot.end_effector"
    with pytest.raises(ParameterError) as err:
        plant_at(viscous_friction=(1.0, 2.0))
    assert err.value.name == "robot.viscous_friction"
    with pytest.raises(ParameterError) as err:
        plant_at(task_joints=("elbow_joint",))         # 6 joints: no room for a 7th coordinate
    assert err.value.name == "robot.task_joints"
    with pytest.raises(ParameterError) as err:
        RobotParameters(substeps=0)
    assert err.value.name == "robot.substeps"
    with pytest.raises(ParameterError) as err:
        PlaneParameters(normal=(0.0, 0.0, 0.0))
    assert err.value.name == "environment.contact_normal"


def test_without_pinocchio_the_error_names_the_package(monkeypatch):
    monkeypatch.setattr(model_module, "pin", None)
    with pytest.raises(model_module.RobotDependencyError, match="'pin'"):
        model_module.load_model(RobotParameters())


# -- task space (2)-(3) --------------------------------------------------------------------
def test_the_task_jacobian_is_the_derivative_of_x():
    plant = plant_at()
    task = plant.task
    for q, _ in random_states(5):
        jac = task.jacobian(q, check=False)
        fd = np.empty((6, 6))
        for i in range(6):
            d = np.zeros(6)
            d[i] = 1e-6
            fd[:, i] = (task.position(q + d) - task.position(q - d)) / 2e-6
        np.testing.assert_allclose(jac, fd, rtol=0, atol=1e-8)


def test_velocity_and_acceleration_are_those_of_x_along_a_motion():
    plant = plant_at()
    task = plant.task
    for q, qd in random_states(5, seed=1):
        qdd = np.random.default_rng(2).uniform(-2.0, 2.0, 6)
        path = lambda t: q + qd * t + 0.5 * qdd * t * t          # noqa: E731
        dt = 1e-4
        x_m, x_0, x_p = (task.position(path(t)) for t in (-dt, 0.0, dt))
        _, _, xd = task.kinematics(q, qd, check=False)
        np.testing.assert_allclose(xd, (x_p - x_m) / (2 * dt), rtol=0, atol=1e-7)
        np.testing.assert_allclose(task.acceleration(q, qd, qdd), (x_p - 2 * x_0 + x_m) / dt**2,
                                   rtol=0, atol=1e-4)


def test_rotation_vector_acceleration_is_finite_and_right_at_the_start_pose():
    # pinocchio 4.1's Hlog3 is NaN at the identity; the plant's formula is exact there
    rng = np.random.default_rng(3)
    for phi in (np.zeros(3), np.array([1e-9, 0.0, 0.0]), np.array([0.03, -0.02, 0.01]),
                np.array([0.4, -0.7, 0.2])):
        w, w_dot = rng.standard_normal(3), rng.standard_normal(3)
        dt = 1e-5

        def phi_at(t):   # R(t) = exp(φ) exp(ω t + ½ ω̇ t²) (body-frame angular motion)
            return pin.log3(pin.exp3(phi) @ pin.exp3(w * t + 0.5 * w_dot * t * t))

        phi_dot, phi_ddot = rotation_vector_acceleration(phi, w, w_dot)
        assert np.all(np.isfinite(phi_ddot))
        np.testing.assert_allclose(phi_dot, (phi_at(dt) - phi_at(-dt)) / (2 * dt), atol=1e-8)
        np.testing.assert_allclose(phi_ddot, (phi_at(dt) - 2 * phi_at(0.0) + phi_at(-dt)) / dt**2,
                                   atol=2e-4)


def test_inverse_kinematics_reaches_a_pose_and_refuses_an_unreachable_one():
    plant = plant_at()
    target = np.array(plant.X) + [-0.1, 0.15, -0.045, 0.1, -0.1, 0.2]
    q = plant.task.inverse(target)
    np.testing.assert_allclose(plant.task.position(q), target, atol=1e-11)
    with pytest.raises(ParameterError, match="initial_position"):
        plant.task.inverse(np.array(plant.X) + [2.0, 0.0, 0.0, 0.0, 0.0, 0.0])   # out of reach


# -- torques, power, energy ------------------------------------------------------------------
def test_joint_torques_are_j_transpose_t_and_keep_the_power():
    plant = plant_at()
    rng = np.random.default_rng(4)
    for q, qd in random_states(5, seed=5):
        plant.set_state({"q": q.tolist(), "qd": qd.tolist(), "T": [0.0] * 6, "tau": [0.0] * 6})
        T = rng.uniform(-50.0, 50.0, 6)
        plant.set_torque(T)
        jac = plant.task.jacobian(q, check=False)
        np.testing.assert_allclose(plant.joint_torque, jac.T @ T, rtol=1e-12, atol=1e-12)
        # q̇ᵀτ = Ẋᵀ T (power through the map of (4))
        assert qd @ plant.joint_torque == pytest.approx(np.array(plant.Xdot) @ T, rel=1e-12)


def test_energy_balance_of_the_integrated_dynamics():
    """No friction, a lossless plane: E = ½q̇ᵀM̄q̇ + gravity + ½K_s δ² changes by the work
    of the held joint torque, Σ τ_jᵀ(q_{j+1} - q_j)."""
    plane = PlaneParameters(height=0.247, stiffness=5000.0)      # 3 mm below the tool
    plant = plant_at(plane=plane, **NO_FRICTION)
    model = plant.robot_model.model
    data = model.createData()

    def energy():
        q, qd = plant.q, plant.qd
        depth = max(0.0, plane.height - plant.X[2])
        return (0.5 * qd @ mass_matrix(plant, q) @ qd + pin.computePotentialEnergy(model, data, q)
                + 0.5 * plane.stiffness * depth**2)

    e0 = energy()
    work = 0.0
    push = np.array([2.0, -1.0, -25.0, 0.02, -0.02, 0.01])         # down into the plane
    for j in range(120):
        jac = plant.task.jacobian(plant.q)
        plant.set_torque(np.linalg.solve(jac.T, gravity_torque(plant, plant.q)) + push * math.cos(0.02 * j))
        q_before, tau = plant.q.copy(), plant.joint_torque
        plant.step(H)
        work += tau @ (plant.q - q_before)
    assert plant.crossings >= 2                                    # into the plane and out
    assert abs(work) > 0.1
    assert energy() - e0 == pytest.approx(work, abs=1e-6 * abs(work) + 1e-9)


# -- the contact plane (6) -------------------------------------------------------------------
@pytest.mark.parametrize("normal", [(0.0, 0.0, 1.0), (0.3, -0.2, 1.0)])
def test_contact_force_pushes_along_the_normal_with_k_s_times_the_depth(normal):
    probe = plant_at()
    n = np.array(normal) / np.linalg.norm(normal)
    depth = 0.002
    height = float(n @ np.array(probe.X[:3])) + depth
    plant = plant_at(plane=PlaneParameters(normal, height, 5000.0))
    np.testing.assert_allclose(plant.force[:3], 5000.0 * depth * n, rtol=1e-9)
    assert plant.force[3:] == [0.0, 0.0, 0.0]                       # a point contact: no moment
    # the joints feel J_vᵀ f n: q̈ with the plane minus q̈ without it is M̄⁻¹ J_vᵀ f n
    q, qd, tau = plant.q, np.zeros(6), np.zeros(6)
    a_contact, f = plant.dynamics.accelerations(q, qd, tau)
    a_free, _ = probe.dynamics.accelerations(q, qd, tau)
    jv = pin.computeFrameJacobian(probe.robot_model.model, probe.robot_model.model.createData(), q,
                                  probe.robot_model.frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:3]
    assert f == pytest.approx(5000.0 * depth, rel=1e-9)
    np.testing.assert_allclose(mass_matrix(plant, q) @ (a_contact - a_free), jv.T @ (f * n), atol=1e-9)


def test_the_plane_never_pulls():
    probe = plant_at()
    above = plant_at(plane=PlaneParameters(height=probe.X[2] - 1e-4, stiffness=5000.0))
    assert above.force == [0.0] * 6
    damped = PlaneParameters(height=probe.X[2] + 1e-4, stiffness=5000.0, damping=1e4)
    plant = plant_at(plane=damped)
    jac = plant.task.jacobian(plant.q)
    # the tool moves out of the plane at 0.1 m/s: K_s δ - D_s ż = 0.5 - 1000 < 0 -> no force
    qd = np.linalg.solve(jac, [0.0, 0.0, 0.1, 0.0, 0.0, 0.0])
    assert plant.dynamics.contact_force(plant.q, qd) == 0.0


# -- singularities and bad inputs ------------------------------------------------------------
def test_a_singular_start_is_refused():
    wrist_singular = (0.0, -1.2, 1.6, -1.97, 0.0, 0.0)             # wrist 2 at 0: axes 4, 6 aligned
    with pytest.raises(SingularityError, match="condition number"):
        plant_at(wrist_singular)


def test_a_step_into_a_singularity_is_refused_and_leaves_the_plant_as_it_was():
    plant = plant_at((0.0, -1.2, 1.6, -1.97, -0.25, 0.0), condition_bound=50.0)
    drive = np.array([0.0, 0.0, 0.0, 0.0, 1.5, 0.0])               # wrist 2 towards 0
    for _ in range(2000):
        jac = plant.task.jacobian(plant.q)
        plant.set_torque(np.linalg.solve(jac.T, gravity_torque(plant, plant.q) + drive))
        before = plant.get_state(), list(plant.X), list(plant.Xdot), list(plant.force)
        try:
            plant.step(H)
        except SingularityError as err:
            assert "robot.condition_bound = 50" in str(err)
            break
    else:
        pytest.fail("the wrist never came near its singularity")
    assert plant.get_state() == before[0]
    assert (plant.X, plant.Xdot, plant.force) == before[1:]
    assert all(math.isfinite(v) for v in plant.X + plant.Xdot + plant.acceleration)


def test_a_large_rotation_is_refused():
    plant = plant_at(rotation_bound=0.2)
    with pytest.raises(ParameterError, match="rotation_bound"):
        RobotPlant(plant.robot, FREE, np.array(plant.X) + [0, 0, 0, 0.0, 0.0, 0.3])


def test_non_finite_t_is_refused():
    plant = plant_at()
    with pytest.raises(PlantInputError, match="finite"):
        plant.set_torque([0.0, math.nan, 0.0, 0.0, 0.0, 0.0])
    with pytest.raises(PlantInputError):
        plant.set_torque([0.0] * 5)


# -- state snapshots ---------------------------------------------------------------------------
def test_state_snapshot_is_json_and_restores_the_trajectory():
    plane = PlaneParameters(height=0.249, stiffness=5000.0)
    a = plant_at(plane=plane)
    T = np.linalg.solve(a.task.jacobian(a.q).T, gravity_torque(a, a.q)) + [0, 0, -20.0, 0, 0, 0]
    for _ in range(30):
        a.step(H, T)
    snap = json.loads(json.dumps(a.get_state()))
    b = plant_at(plane=plane)
    b.set_state(snap)
    assert (b.X, b.Xdot, b.force, b.acceleration) == (a.X, a.Xdot, a.force, a.acceleration)
    for _ in range(30):
        a.step(H, T)
        b.step(H, T)
    assert (b.X, b.Xdot, b.force) == (a.X, a.Xdot, a.force)


# -- integration accuracy ------------------------------------------------------------------------
def _replay_reference(plant, q0, v0, torques):
    dyn, n = plant.dynamics, plant.n
    y = np.concatenate([q0, v0])
    out = [y]

    def surface(t, y):
        return dyn.depth(y[:n])

    surface.terminal = True
    tight = dict(method="DOP853", rtol=1e-12, atol=1e-12)
    for tau in torques:
        def rhs(t, y, tau=tau):
            return np.concatenate([y[n:], dyn.acc(y[:n], y[n:], tau)[0]])

        sol = solve_ivp(rhs, (0.0, H), y, events=surface, **tight)
        y = sol.y[:, -1]
        if sol.status == 1 and sol.t[-1] < H:           # at the surface: on to the end
            y = solve_ivp(rhs, (sol.t[-1], H), y, **tight).y[:, -1]
        out.append(y)
    return np.array(out)


def _replay_rk4(plant, q0, v0, torques, substeps):
    dyn, n = plant.dynamics, plant.n
    q, v = q0.copy(), v0.copy()
    out = [np.concatenate([q, v])]
    for tau in torques:
        a1, _, d0 = dyn.acc(q, v, tau)
        q, v, _ = dyn.integrate(q, v, a1, tau, H / substeps, substeps, d0)
        out.append(np.concatenate([q, v]))
    return np.array(out)


def test_rk4_with_its_contact_split_matches_a_tight_solve_ivp():
    """A replayed torque sequence that presses the tool into the plane and lifts it again."""
    plane = PlaneParameters(height=0.247, stiffness=5000.0)
    plant = plant_at(plane=plane)
    q0, v0 = plant.q.copy(), plant.qd.copy()
    torques = []                              # the torques the plant held, replayed below
    for j in range(150):
        push = [0.0, 0.0, -30.0 if j < 60 else 25.0, 0.0, 0.0, 0.0]
        jac = plant.task.jacobian(plant.q)
        plant.set_torque(np.linalg.solve(jac.T, gravity_torque(plant, plant.q)) + push)
        torques.append(plant.joint_torque)
        plant.step(H)
    assert plant.crossings == 2
    ref = _replay_reference(plant, q0, v0, torques)
    errors = {}
    for s in (1, 2):
        got = _replay_rk4(plant, q0, v0, torques, s)
        errors[s] = float(np.max(np.abs(got[:, :6] - ref[:, :6])))
    assert errors[1] < 3e-6                   # rad, over 150 samples open loop (measured 1.6e-6)
    assert errors[1] / errors[2] > 8.0        # fourth order: ~16 per halving


def test_too_few_substeps_for_the_fastest_mode_are_refused():
    """Without the drives' armature the last wrist joint (0.017 kg m²) under the smooth Coulomb
    model's slope decays at ~970 1/s: one RK4 step of 1/244 s would be unstable."""
    plant = plant_at(armature=0.0)
    with pytest.raises(ParameterError) as err:
        plant.step(H)
    assert err.value.name == "robot.substeps" and "at least 2" in str(err.value)
    plant = plant_at(armature=0.0, substeps=2)
    for _ in range(50):
        plant.step(H, np.linalg.solve(plant.task.jacobian(plant.q).T, gravity_torque(plant, plant.q)))
    assert all(math.isfinite(v) for v in plant.X + plant.Xdot)
