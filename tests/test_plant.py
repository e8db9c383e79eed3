"""The SCARA plant core: (29)-(30), the environment (6), integration accuracy."""
from __future__ import annotations

import math

import numpy as np
import pytest

from lic.reference_run import run_in_process
from lic.scenario import default_scenario
from scara_plant.dynamics import accelerations, contact_force, inertia_matrix
from scara_plant.parameters import EnvironmentParameters, ParameterError, ScaraParameters
from scara_plant.plant import ScaraPlant


def test_inertia_matrix_is_29():
    p = ScaraParameters()
    th3 = 0.7
    M = np.array(inertia_matrix(p, th3))
    c = math.cos(th3)
    assert M[0, 0] == pytest.approx(p.m1 + p.m2 + p.m3)
    assert M[1, 1] == pytest.approx((p.m2 + p.m3) * p.a2**2 + p.m3 * p.a3**2 + 2 * p.m3 * p.a2 * p.a3 * c)
    assert M[1, 2] == M[2, 1] == pytest.approx(p.m3 * p.a3**2 + p.m3 * p.a2 * p.a3 * c)
    assert M[2, 2] == pytest.approx(p.m3 * p.a3**2)
    assert np.all(np.linalg.eigvalsh(M) > 0)


def test_accelerations_solve_the_equation_of_motion():
    p = ScaraParameters()
    env = EnvironmentParameters(contact_stiffness=4000.0, contact_height=-0.01)
    q, qd, tau = [-0.02, 2.2, 1.6], [0.05, 0.3, -0.4], [30.0, 1.0, -0.5]
    qdd, f1 = accelerations(p, env, q, qd, tau)
    assert f1 == pytest.approx(4000.0 * 0.01)
    M = np.array(inertia_matrix(p, q[2]))
    s = p.m3 * p.a2 * p.a3 * math.sin(q[2])
    V = np.array([p.z_mass * p.gravity, -s * (qd[2]**2 + 2 * qd[1] * qd[2]), s * qd[1]**2])
    fric = np.array([p.viscous_friction[i] * qd[i] + p.coulomb_friction[i] * math.tanh(qd[i] / p.coulomb_velocity)
                     for i in range(3)])
    np.testing.assert_allclose(M @ np.array(qdd) + V + fric, np.array(tau) + [f1, 0, 0], rtol=1e-12)


def test_contact_is_one_sided():
    env = EnvironmentParameters(contact_stiffness=5000.0, contact_height=-0.02)
    assert contact_force(env, -0.019, 0.0) == 0.0          # above the plane: no force
    assert contact_force(env, -0.021, 0.0) == pytest.approx(5.0)
    damped = EnvironmentParameters(5000.0, -0.02, contact_damping=1e4)
    assert contact_force(damped, -0.021, 1.0) == 0.0        # never pulls


def test_free_fall_under_gravity():
    p = ScaraParameters(viscous_friction=0.0, coulomb_friction=0.0)
    plant = ScaraPlant(p, EnvironmentParameters(contact_stiffness=0.0), [0.0, 2.0, 1.0])
    for _ in range(10):
        plant.step(0.01)
    assert plant.q[0] == pytest.approx(-0.5 * p.gravity * 0.1**2, rel=1e-10)


def test_twice_the_substeps_change_the_closed_loop_by_less_than_1e_6():
    """Every recorded signal (plant and controller) of two closed-loop trials is insensitive
    to the integration (the integrator's own error is in tests/test_plant_integrator.py)."""
    s1 = default_scenario()
    s2 = s1.with_overrides({"robot": {"substeps": 2 * s1.robot.substeps}})
    for a, b in zip(run_in_process(s1, trials=2), run_in_process(s2, trials=2)):
        assert a.F[:, 0].max() > 5.0  # the trial has contact
        for name in ("X", "Xdot", "Xddot", "F", "T", "z"):
            x, y = getattr(a, name), getattr(b, name)
            scale = np.max(np.abs(y), axis=0)
            scale[scale == 0] = 1.0
            assert np.all(np.max(np.abs(x - y), axis=0) / scale < 1e-6), name


@pytest.mark.parametrize("kwargs, name", [
    ({"m1": 0.0}, "robot.m1"), ({"a3": -1.0}, "robot.a3"), ({"substeps": 0}, "robot.substeps"),
    ({"viscous_friction": (1.0, -1.0, 0.0)}, "robot.viscous_friction"),
    ({"integrator": "euler"}, "robot.integrator"), ({"tolerance": -1e-9}, "robot.tolerance"),
    ({"tolerance": math.nan}, "robot.tolerance"),
    ({"integrator": "rk4", "tolerance": 1e-9}, "robot.tolerance"),  # rk4 has no error estimate
])
def test_invalid_plant_parameters(kwargs, name):
    with pytest.raises(ParameterError) as info:
        ScaraParameters(**kwargs)
    assert info.value.name == name
