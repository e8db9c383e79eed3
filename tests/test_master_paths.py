"""Every stepping loop of the fmpy master reproduces the in-process reference run exactly.

The master has one loop per case (Gauss-Seidel, Jacobi, either with measurement noise) that
moves values between the FMUs through one record buffer; each must give the records of
:func:`lic.reference_run.run_in_process`, bit for bit, over trials that reach the contact.
"""
from __future__ import annotations

import numpy as np
import pytest

from lic.master import CoSimulation
from lic.reference_run import run_in_process
from lic.scenario import default_scenario
from lic.trial import SIGNALS

NOISE = {"position_std": 1e-5, "velocity_std": 1e-4, "force_std": 0.1}


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("noise", [False, True], ids=["no-noise", "noise"])
def test_master_loop_equals_the_in_process_run(fmus, algorithm, noise):
    overrides = {"trial": {"samples": 1200, "trials": 2}, "master": {"algorithm": algorithm}}
    if noise:
        overrides["noise"] = NOISE
    scenario = default_scenario().with_overrides(overrides)
    reference = run_in_process(scenario, trials=2)
    heights = scenario.contact_heights()
    name = f"paths-{algorithm}-{noise}"
    with CoSimulation(fmus["controller"], fmus["plant"], controller_name=name,
                      algorithm=algorithm) as cosim:
        records = [cosim.run_trial(scenario, k, heights[k]) for k in range(2)]
    for ref, rec in zip(reference, records):
        assert rec.F[:, 0].max() > 1.0  # the trial reaches the contact
        for signal in SIGNALS:
            np.testing.assert_array_equal(getattr(rec, signal), getattr(ref, signal), signal)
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
