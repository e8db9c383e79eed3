"""The learning update (14) on the trial's sample grid.

``m_{k+1}(t) = m_k(t) + β K_v z_k(t)`` with ``K_v = k1`` (22). Sampled at ``h``, the state at
sample ``j`` does not depend on the torque applied at sample ``j``: the torque held over
``[t_j, t_{j+1})`` first shows in ``z`` at sample ``j + 1``. The literal update
``m_{k+1}[j] = m_k[j] + β k1 z_k[j]`` therefore has a lifted learning matrix that is lower
triangular with ones on its diagonal (spectral radius 1, no convergence guarantee). The
update here leads by ``lead`` samples,

    m_{k+1}[j] = m_k[j] + β k1 z_k[min(j + lead, N - 1)],

so that with ``lead = 1`` the diagonal becomes ``1 - β k1 h / M`` (less than one). The last
``lead`` samples use the last recorded ``z`` (there is no later sample in the trial).

With a Q-filter (:class:`~lic_controller.qfilter.QFilter`) the updated profile is filtered
over the whole trial, zero-phase, before it is used:

    m_{k+1} = Q (m_k + β k1 z_k[· + lead]);

without one (``q_cutoff = 0``) the update is (14) with the lead, bit for bit.
"""
from __future__ import annotations

import numpy as np


def lead_indices(samples: int, lead: int) -> np.ndarray:
    """Index of the ``z`` sample that updates each ``m`` sample: ``min(j + lead, N - 1)``."""
    return np.minimum(np.arange(samples) + lead, samples - 1)


def learning_update(m, z, learning_gain, lead: int, q_filter=None):
    """Return ``m_{k+1}`` from ``m_k`` and the trial's ``z_k`` by (14) with a lead.

    Parameters
    ----------
    m : ndarray, shape (N, n)
        Feedforward ``m_k`` applied in trial ``k`` [N or N m].
    z : ndarray, shape (N, n)
        Intermediate error ``z_k`` (15) recorded in trial ``k``.
    learning_gain : array_like, shape (n,)
        ``β k1`` per joint.
    lead : int
        Lead in samples (>= 0).
    q_filter : QFilter, optional
        The Q-filter applied to the updated profile (None or inactive: none).

    Returns
    -------
    ndarray, shape (N, n)
        ``m_{k+1}``.
    """
    m = np.asarray(m, dtype=float)
    z = np.asarray(z, dtype=float)
    updated = m + np.asarray(learning_gain, dtype=float) * z[lead_indices(m.shape[0], lead)]
    if q_filter is not None and q_filter.active:
        updated = q_filter.apply(updated)
    return updated
