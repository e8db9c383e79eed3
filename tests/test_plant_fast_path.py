"""The plant's scalar integrator equals RK4 on 3-vectors with :func:`accelerations` exactly.

``scara_plant.dynamics.integration_functions`` generates the integration arithmetic
specialised on which terms exist; it must do the same floating-point operations in the same
order as the plain formulation below (RK4 on lists with the crossing split of plant.py's
documentation), for every specialisation.
"""
from __future__ import annotations

import math

import pytest

from scara_plant.dynamics import accelerations, integration_functions
from scara_plant.parameters import EnvironmentParameters, ScaraParameters
from scara_plant.plant import ScaraPlant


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


CASES = {
    "default": (ScaraParameters(), EnvironmentParameters()),
    "no plane": (ScaraParameters(), EnvironmentParameters(contact_stiffness=0.0)),
    "damped plane, no Coulomb friction on z": (
        ScaraParameters(coulomb_friction=(0.0, 0.4, 0.2)),
        EnvironmentParameters(contact_stiffness=8000.0, contact_height=-0.01, contact_damping=50.0)),
    "no Coulomb friction, 3 sub-steps": (
        ScaraParameters(coulomb_friction=0.0, substeps=3), EnvironmentParameters()),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_scalar_integrator_equals_the_vector_formulation(name):
    p, env = CASES[name]
    h = 1.0 / 244.0
    plant = ScaraPlant(p, env, (0.0, 2.017, 1.885))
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


def test_acc_equals_accelerations():
    p, env = CASES["damped plane, no Coulomb friction on z"]
    acc = integration_functions(p, env)[0]
    for q, qd, tau in (([-0.02, 2.2, 1.6], [0.05, 0.3, -0.4], [30.0, 1.0, -0.5]),
                       ([0.01, 1.0, -0.3], [-0.2, -1.0, 2.0], [-5.0, 0.0, 0.3])):
        qdd, f1 = accelerations(p, env, q, qd, tau)
        assert list(acc(q[0], qd[0], q[2], qd[1], qd[2], *tau)) == qdd + [f1]
