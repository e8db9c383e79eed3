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

    # -- FMU state (fmi2GetFMUstate / fmi2SetFMUstate / serialization) ---------------------
    _STATE_VERSION = 1

    def get_state(self) -> dict:
        """A JSON-ready snapshot of everything that evolves during trials.

        Holds the compensator state ``y`` (16), the sample index ``j``, the ``z_k`` recorded
        so far in this trial, the outputs ``T, z, m`` of the last sample, the learned profile
        in use ``m_k`` with its counters (trials, updates, gains), the profile committed for
        this key in the store (what the next trial after ``fmi2Reset`` uses) and the trial's
        fault and saturation bookkeeping. Parameters (gains, grid, reference) are not in it.
        """
        def profile_state(p: LearnedProfile) -> dict:
            return {"feedforward": p.feedforward.tolist(), "step_size": float(p.step_size),
                    "trials": int(p.trials), "updates": int(p.updates), "gains": dict(p.gains)}

        committed = self.store.peek(self.key)
        if committed is None:
            committed_state = None
        elif committed is self.profile or (
                committed.trials == self.profile.trials and committed.updates == self.profile.updates
                and np.array_equal(committed.feedforward, self.profile.feedforward)):
            committed_state = "profile"          # the same as the profile in use
        else:
            committed_state = profile_state(committed)
        return {"version": self._STATE_VERSION, "sample": int(self.sample),
                "completed": bool(self.completed), "y": self.y.tolist(),
                "z_record": self.z_record[:min(self.sample, self.grid.samples)].tolist(),
                "T": np.asarray(self.T, dtype=float).tolist(), "z": np.asarray(self.z, dtype=float).tolist(),
                "m": np.asarray(self.m, dtype=float).tolist(),
                "profile": profile_state(self.profile), "committed": committed_state,
                "fault": getattr(self, "fault", None),
                "saturated_samples": int(getattr(self, "saturated_samples", 0)),
                "saturated": bool(getattr(self, "saturated", False))}

    def set_state(self, state: dict) -> None:
        """Restore a snapshot of :meth:`get_state` (of a controller with the same grid).

        The profile committed for this key in the store is restored in this process (the
        memory file, if any, is not rewritten: it changes at the next committed trial).
        """
        if state.get("version") != self._STATE_VERSION:
            raise ValueError(f"controller state version {state.get('version')!r} is not "
                             f"{self._STATE_VERSION}")
        n, samples = self.n, self.grid.samples

        def profile_from(p: dict) -> LearnedProfile:
            ff = np.asarray(p["feedforward"], dtype=float).reshape(-1, n)
            if ff.shape[0] != samples:
                raise ValueError(f"controller state has a profile of {ff.shape[0]} samples; "
                                 f"this controller has samples = {samples}")
            return LearnedProfile(ff, float(p["step_size"]), int(p["trials"]), int(p["updates"]),
                                  dict(p["gains"]))

        self.profile = profile_from(state["profile"])
        committed = state["committed"]
        if committed is not None:
            self.store.commit(self.key, self.profile if committed == "profile" else profile_from(committed))
        self.sample = int(state["sample"])
        self.completed = bool(state["completed"])
        self.y = np.asarray(state["y"], dtype=float).reshape(n)
        self.z_record = np.zeros((samples, n))
        recorded = np.asarray(state["z_record"], dtype=float).reshape(-1, n)
        self.z_record[:recorded.shape[0]] = recorded
        self.T = np.asarray(state["T"], dtype=float).reshape(n)
        self.z = np.asarray(state["z"], dtype=float).reshape(n)
        self.m = np.asarray(state["m"], dtype=float).reshape(n)
        self.fault = state.get("fault")
        self.saturated_samples = int(state.get("saturated_samples", 0))
        self.saturated = bool(state.get("saturated", False))
