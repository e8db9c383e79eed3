"""The analysis' time-varying lifted model built from a closed loop's matrices
(:meth:`lic.analysis.TimeVaryingLearning.from_matrices`, what the robot analysis uses)."""
from __future__ import annotations

import numpy as np
import pytest

from lic.analysis import LiftedLearning, TimeVaryingLearning


def test_from_matrices_of_a_time_invariant_loop_is_the_toeplitz_map():
    """A constant scalar loop x+ = a x + b m, z = c x: G = I + βk1 P S with P Toeplitz of the
    Markov parameters c a^(k-1) b, which LiftedLearning builds independently."""
    n, a, b, c, gain, lead = 200, 0.97, 0.004, -1.3, 80.0, 1
    A = np.full((n, 1, 1), a)
    B = np.full((n, 1, 1), b)
    model = TimeVaryingLearning.from_matrices(A, B, np.array([[c]]), [gain], lead, delay=1)
    markov = np.concatenate([[0.0], c * b * a ** np.arange(n - 1)])
    reference = LiftedLearning(markov, gain, lead, 1)
    z = np.random.default_rng(0).standard_normal(n - 1)
    np.testing.assert_allclose(model.apply(z[:, None])[:, 0], reference.apply(z), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(model.apply_transpose(z[:, None])[:, 0], reference.apply_transpose(z),
                               rtol=1e-12, atol=1e-15)
    assert model.spectral_radius() == pytest.approx(reference.spectral_radius(), rel=1e-12)


def test_from_matrices_refuses_mismatched_shapes():
    with pytest.raises(ValueError, match="A \\(N, nx, nx\\)"):
        TimeVaryingLearning.from_matrices(np.zeros((10, 2, 2)), np.zeros((9, 2, 1)),
                                          np.zeros((1, 2)), [1.0], 1)
