"""Every stepping loop of the fmpy master reproduces the in-process reference run exactly.

The master has one loop per case (Gauss-Seidel, Jacobi; the sensors off, the [noise] section,
the sensor models of examples/paper-hardware.toml with a Q-filter) that moves values between
the FMUs through one record buffer; each must give the records of
:func:`lic.reference_run.run_in_process`, bit for bit, over trials that reach the contact --
with the sensors on, the plant FMU's measured outputs equal the in-process sensor chain.
"""
from __future__ import annotations

import numpy as np
import pytest

from lic.master import CoSimulation
from lic.reference_run import run_in_process
from lic.scenario import default_scenario
from lic.trial import MEASURED_SIGNALS, SIGNALS

NOISE = {"position_std": 1e-5, "velocity_std": 1e-4, "force_std": 0.1}
HARDWARE = {  # the sensors of examples/paper-hardware.toml, its Q-filter, and [noise] on top
    "sensors": {"position_resolution": [1.044e-5, 0.0, 0.0],
                "encoder_pulses_per_revolution": [0.0, 600.0, 800.0],
                "encoder_gear_ratio": [1.0, 50.0, 50.0], "differentiate_position": True,
                "velocity_cutoff": 20.0, "force_bias": 0.5, "force_noise_std": 0.2,
                "force_cutoff": 50.0},
    "controller": {"q_cutoff": [5.0, 1.0, 1.0], "q_order": 1},
    "noise": NOISE}


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("noise", ["off", "noise", "sensors"])
def test_master_loop_equals_the_in_process_run(fmus, algorithm, noise):
    overrides = {"trial": {"samples": 1200, "trials": 2}, "master": {"algorithm": algorithm}}
    if noise == "noise":
        overrides["noise"] = NOISE
    elif noise == "sensors":
        overrides.update(HARDWARE)
    scenario = default_scenario().with_overrides(overrides)
    reference = run_in_process(scenario, trials=2)
    heights = scenario.contact_heights()
    name = f"paths-{algorithm}-{noise}"
    with CoSimulation(fmus["controller"], fmus["plant"], controller_name=name,
                      algorithm=algorithm) as cosim:
        records = [cosim.run_trial(scenario, k, heights[k]) for k in range(2)]
    for ref, rec in zip(reference, records):
        assert rec.F[:, 0].max() > 1.0  # the trial reaches the contact
        for signal in SIGNALS + MEASURED_SIGNALS:
            np.testing.assert_array_equal(getattr(rec, signal), getattr(ref, signal), signal)
        # what the controller got: the true signals exactly when no sensor model is on
        assert rec.sensed == ref.sensed == (noise != "off")
        if noise == "sensors":
            assert not np.array_equal(rec.X_meas, rec.X) and not np.array_equal(rec.Xdot_meas, rec.Xdot)
    # the second trial learned from the first one
    assert np.any(records[1].m != 0.0)


def test_a_trial_cut_short_records_only_its_samples(fmus):
    scenario = default_scenario().with_overrides({"trial": {"samples": 400}})
    with CoSimulation(fmus["controller"], fmus["plant"], controller_name="paths-short") as cosim:
        rec = cosim.run_trial(scenario, 0, scenario.contact_heights()[0], samples=150)
    assert rec.X.shape == (150, 3) and not rec.completed
    reference = run_in_process(scenario, trials=1)[0]
    np.testing.assert_array_equal(rec.X, reference.X[:150])
    np.testing.assert_array_equal(rec.T, reference.T[:150])
