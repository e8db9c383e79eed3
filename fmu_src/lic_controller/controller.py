"""One learning impedance controller stepping trials on a sample grid.

Per sample ``j`` (inputs measured at ``t_j``, output held over ``[t_j, t_{j+1})``):

1. ``e = X_d - X``, ``ė = Ẋ_d - Ẋ``;
2. ``z = a e + ė + y`` (15);
3. ``T = k1 z + m_k[j]`` (13) with (22);
4. ``y <- exp(-α h) y + (1 - exp(-α h))/α (L_p e + L_v ė + L_r F)`` (16), zero-order hold;
5. ``z`` is recorded; after the last sample ``N - 1`` the update (14) with the lead gives
   ``m_{k+1}``, which is committed to the :class:`~lic_controller.memory.MemoryStore` (and its
   file). A trial that does not reach its last sample commits nothing.
"""
from __future__ import annotations

import math

import numpy as np

from .law import compensator_discretization, compensator_gains
from .learning import learning_update
from .memory import LearnedProfile, MemoryStore, default_store, gains_record
from .parameters import LearningGains, TargetImpedance, TrialGrid
from .reference import ReferenceTrajectory


class SignalError(ValueError):
    """An input signal is not finite; the sample is refused and nothing is learned from it."""


class LearningImpedanceController:
    """The controller of (13)-(16) with learned feedforward ``m_k``.

    Parameters
    ----------
    target : TargetImpedance
        ``M_m, C_m, K_m`` of (7).
    gains : LearningGains
        ``k1, a, α, β`` per joint and the lead of (14).
    grid : TrialGrid
        Sample period ``h`` and samples ``N`` per trial.
    reference : ReferenceTrajectory or None
        Built-in reference (33); ``None`` means ``X_d, Ẋ_d`` are given to :meth:`step`.
    learning : bool
        Apply the update (14) at the end of each complete trial.
    key : str
        Key of the learned profile in ``store`` (the FMU instance name).
    store : MemoryStore
        Where the profile lives between trials (default: the process-wide store).
    memory_file : str
        Optional file that keeps the profile across processes ("" for none).
    """

    def __init__(self, target: TargetImpedance, gains: LearningGains, grid: TrialGrid,
                 reference: ReferenceTrajectory | None = None, learning: bool = True,
                 key: str = "controller", store: MemoryStore | None = None,
                 memory_file: str = ""):
        if target.n != gains.n:
            raise ValueError(f"target impedance has {target.n} joints but gains have {gains.n}")
        self.target, self.gains, self.grid = target, gains, grid
        self.reference = reference
        self.learning = bool(learning)
        self.key = key
        self.store = default_store if store is None else store
        self.memory_file = memory_file or ""
        n = target.n
        self.n = n
        self.lp, self.lv, self.lr = compensator_gains(target, gains)
        self.phi, self.gamma = compensator_discretization(gains.alpha, grid.step_size)
        # gamma folded into the compensator input gains: y <- phi*y + gl_p*e + gl_v*ė + gl_r*F
        self._glp, self._glv, self._glr = self.gamma * self.lp, self.gamma * self.lv, self.gamma * self.lr
        if reference is not None:
            xd, xd_dot, _ = reference.sample(grid.times())
            self._xd, self._xd_dot = xd, xd_dot
        else:
            self._xd = self._xd_dot = None
        self.profile: LearnedProfile = self.store.load(key, grid, n, gains, self.memory_file)
        self.start_trial()

    # -- trial bookkeeping ----------------------------------------------------------------
    def start_trial(self) -> None:
        """Start a trial from ``y = 0`` with the committed profile of this key."""
        self.y = np.zeros(self.n)
        self.sample = 0
        self.z_record = np.zeros((self.grid.samples, self.n))
        self.completed = False
        self.T = np.zeros(self.n)
        self.z = np.zeros(self.n)
        self.m = self.profile.feedforward[0].copy()

    @property
    def trial_index(self) -> int:
        """Index of the current trial (0 for the first), i.e. trials completed before it."""
        return self.profile.trials

    def desired(self, j: int):
        """``X_d, Ẋ_d`` of the built-in reference at sample ``j`` (held after the grid)."""
        j = min(j, self.grid.samples - 1)
        return self._xd[j], self._xd_dot[j]

    # -- one sample -----------------------------------------------------------------------
    def step(self, x, x_dot, force, x_desired=None, x_desired_dot=None):
        """Compute the output of the current sample and advance to the next.

        Parameters
        ----------
        x, x_dot : array_like, shape (n,)
            Measured ``X`` [m, rad] and ``Ẋ`` [m/s, rad/s] at ``t_j``.
        force : array_like, shape (n,)
            Measured contact force ``F`` at ``t_j`` [N, N m].
        x_desired, x_desired_dot : array_like, shape (n,), optional
            Reference ``X_d, Ẋ_d`` at ``t_j``; ignored with a built-in reference.

        Returns
        -------
        (T, z, m) : tuple of ndarray, shape (n,)
            Torque/force (13), intermediate error (15) and the feedforward in use.
        """
        x = np.asarray(x, dtype=float)
        x_dot = np.asarray(x_dot, dtype=float)
        force = np.asarray(force, dtype=float)
        j = self.sample
        if self._xd is not None:
            xd, xd_dot = self.desired(j)
        else:
            if x_desired is None or x_desired_dot is None:
                raise ValueError("x_desired and x_desired_dot are needed without a built-in reference")
            xd = np.asarray(x_desired, dtype=float)
            xd_dot = np.asarray(x_desired_dot, dtype=float)
        total = float(x.sum() + x_dot.sum() + force.sum() + xd.sum() + xd_dot.sum())
        if not math.isfinite(total):
            raise SignalError(f"non-finite input at sample {j}: X={x.tolist()}, Xdot={x_dot.tolist()}, "
                              f"F={force.tolist()}, X_d={list(xd)}, Xdot_d={list(xd_dot)}")
        e = xd - x
        e_dot = xd_dot - x_dot
        z = self.gains.a * e + e_dot + self.y                        # (15)
        samples = self.grid.samples
        m = self.profile.feedforward[j if j < samples else samples - 1]
        T = self.gains.k1 * z + m                                     # (13), (22)
        self.y = self.phi * self.y + self._glp * e + self._glv * e_dot + self._glr * force  # (16)
        if j < samples:
            self.z_record[j] = z
        self.T, self.z, self.m = T, z, m
        self.sample = j + 1
        if self.sample == samples:
            self._complete_trial()
        return T, z, m

    def _complete_trial(self) -> None:
        """The trial reached its end: apply (14) (if learning) and commit."""
        profile = self.profile
        if self.learning:
            feedforward = learning_update(profile.feedforward, self.z_record,
                                          self.gains.learning_gain, self.gains.lead)
            updates = profile.updates + 1
        else:
            feedforward = profile.feedforward
            updates = profile.updates
        if not np.all(np.isfinite(feedforward)):
            raise SignalError("learning update is not finite; the trial is not committed")
        committed = LearnedProfile(feedforward, profile.step_size, profile.trials + 1, updates,
                                   gains_record(self.gains))
        self.store.commit(self.key, committed, self.memory_file)
        self.completed = True
        # the running trial keeps applying the profile it started with; the next trial
        # (after reset / start_trial) uses the committed one
        self.committed_profile = committed

    def next_trial(self) -> None:
        """Reload the committed profile and start the next trial (what ``fmi2Reset`` does)."""
        self.profile = self.store.load(self.key, self.grid, self.n, self.gains, self.memory_file)
        self.start_trial()
