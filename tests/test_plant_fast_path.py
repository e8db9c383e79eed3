"""The plant's kernels equal RK4 on 3-vectors with :func:`accelerations` exactly.

``scara_plant.kernels`` generates the integration arithmetic from one template into Python
and into C (compiled by ``scara_plant.native``); both must do the same floating-point
operations in the same order as the plain formulation below (RK4 on lists with the crossing
split of plant.py's documentation), with and without each term of the model.
"""
from __future__ import annotations

import math

import pytest

from scara_plant import native
from scara_plant.dynamics import accelerations
from scara_plant.parameters import EnvironmentParameters, ScaraParameters
from scara_plant.plant import ScaraPlant


@pytest.fixture(scope="module", params=["python", "native"])
def kernels(request, tmp_path_factory):
    """Each backend: the Python kernels, and the C kernels compiled for this test."""
    if request.param == "python":
        return native.python_kernels()
    if native.find_compiler() is None:
        pytest.skip("no C compiler")
    directory = tmp_path_factory.mktemp("kernels")
    native.build_library(directory)
    loaded = native.load_library(directory)
    assert loaded is not None and loaded.backend == "native"
    return loaded


def _rk4(p, env, q, qd, tau, dt):
    a1, _ = accelerations(p, env, q, qd, tau)
    h2 = 0.5 * dt
    q2 = [q[i] + h2 * qd[i] for i in range(3)]
    v2 = [qd[i] + h2 * a1[i] for i in range(3)]
    a2, _ = accelerations(p, env, q2, v2, tau)
    q3 = [q[i] + h2 * v2[i] for i in range(3)]
    v3 = [qd[i] + h2 * a2[i] for i in range(3)]
    a3, _ = accelerations(p, env, q3, v3, tau)
    q4 = [q[i] + dt * v3[i] for i in range(3)]
    v4 = [qd[i] + dt * a3[i] for i in range(3)]
    a4, _ = accelerations(p, env, q4, v4, tau)
    d6 = dt / 6.0
    return ([q[i] + d6 * (qd[i] + 2.0 * v2[i] + 2.0 * v3[i] + v4[i]) for i in range(3)],
            [qd[i] + d6 * (a1[i] + 2.0 * a2[i] + 2.0 * a3[i] + a4[i]) for i in range(3)])


def _substep(p, env, q, qd, tau, dt):
    q1, qd1 = _rk4(p, env, q, qd, tau, dt)
    xs = env.contact_height
    if env.contact_stiffness == 0.0 or (q[0] - xs) * (q1[0] - xs) >= 0.0:
        return q1, qd1
    lo, hi = 0.0, dt
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        qm, _ = _rk4(p, env, q, qd, tau, mid)
        if (q[0] - xs) * (qm[0] - xs) > 0.0:
            lo = mid
        else:
            hi = mid
    qc, qdc = _rk4(p, env, q, qd, tau, hi)
    qc[0] = xs
    return _rk4(p, env, qc, qdc, tau, dt - hi)


def _torque(j):
    # pushes the tool down through the plane and back up, and moves both arms
    return [-40.0 * math.sin(0.02 * j) + 39.24, 2.0 * math.cos(0.05 * j), -1.0 * math.sin(0.03 * j)]


RK4 = {"integrator": "rk4", "substeps": 8, "tolerance": 0.0}  # classical RK4, fixed sub-steps
CASES = {
    "default": (ScaraParameters(**RK4), EnvironmentParameters()),
    "no plane": (ScaraParameters(**RK4), EnvironmentParameters(contact_stiffness=0.0)),
    "damped plane, no Coulomb friction on z": (
        ScaraParameters(coulomb_friction=(0.0, 0.4, 0.2), **RK4),
        EnvironmentParameters(contact_stiffness=8000.0, contact_height=-0.01, contact_damping=50.0)),
    "no Coulomb friction, 3 sub-steps": (
        ScaraParameters(coulomb_friction=0.0, **{**RK4, "substeps": 3}), EnvironmentParameters()),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_kernels_equal_the_vector_formulation(kernels, name):
    p, env = CASES[name]
    h = 1.0 / 244.0
    plant = ScaraPlant(p, env, (0.0, 2.017, 1.885), kernels=kernels)
    q, qd = [0.0, 2.017, 1.885], [0.0, 0.0, 0.0]
    crossings = 0
    for j in range(600):
        tau = _torque(j)
        plant.set_torque(tau)
        qdd, f1 = accelerations(p, env, q, qd, tau)
        assert plant.acceleration == qdd
        above = q[0] >= env.contact_height
        plant.step(h)
        dt = h / p.substeps
        for _ in range(p.substeps):
            q, qd = _substep(p, env, q, qd, tau, dt)
        crossings += above != (q[0] >= env.contact_height)
        assert plant.q == q and plant.qd == qd, j
        assert plant.force[0] == accelerations(p, env, q, qd, tau)[1]
    if env.contact_stiffness:
        assert crossings >= 2  # the split at the surface was exercised


@pytest.mark.parametrize("name", sorted(CASES))
def test_acc_equals_accelerations(kernels, name):
    p, env = CASES[name]
    plant = ScaraPlant(p, env, kernels=kernels)
    for q, qd, tau in (([-0.02, 2.2, 1.6], [0.05, 0.3, -0.4], [30.0, 1.0, -0.5]),
                       ([0.01, 1.0, -0.3], [-0.2, -1.0, 2.0], [-5.0, 0.0, 0.3])):
        plant.set_state({"q": q, "qd": qd, "tau": tau, "force": [0.0] * 3, "qdd": None})
        qdd, f1 = accelerations(p, env, q, qd, tau)
        assert plant.acceleration == qdd
        plant.step(1e-3)  # the force output after a step is f1 of (6) at the new state
        assert plant.force == [accelerations(p, env, plant.q, plant.qd, tau)[1], 0.0, 0.0]
