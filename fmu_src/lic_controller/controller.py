"""One learning impedance controller stepping trials on a sample grid.

Per sample ``j`` (inputs measured at ``t_j``, output held over ``[t_j, t_{j+1})``):

1. ``e = X_d - X``, ``ė = Ẋ_d - Ẋ``;
2. ``z = a e + ė + y`` (15);
3. ``T = k1 z + m_k[j]`` (13) with (22);
4. ``y <- exp(-α h) y + (1 - exp(-α h))/α (L_p e + L_v ė + L_r F)`` (16), zero-order hold;
5. ``z`` is recorded; after the last sample ``N - 1`` the update (14) with the lead (and
   the Q-filter over the whole trial, if ``q_cutoff > 0``) gives ``m_{k+1}``, which is committed to the :class:`~lic_controller.memory.MemoryStore` (and its
   file). A trial that does not reach its last sample commits nothing.

The arithmetic of a sample (steps 1 to 4 and the checks below) is the kernel of
:mod:`lic_controller.step_kernel`, written once and run compiled (:mod:`lic_controller.native`)
or as Python; the sample's inputs, outputs and the state ``y`` live in its buffer.

Faults. A non-finite input (``X, Ẋ, F, X_d, Ẋ_d``), a non-finite result, or a position error
past the divergence bound (:class:`~lic_controller.parameters.SafetyLimits`) aborts the
trial: :meth:`LearningImpedanceController.step` raises :class:`SignalError` (or
:class:`DivergenceError`) before anything of that sample is used, every later step of the
trial raises :class:`TrialAborted`, and the trial is never committed. The next trial
(:meth:`~LearningImpedanceController.next_trial`, ``fmi2Reset``) starts from the last
committed profile. With a torque limit the output is saturated and the samples where it
was are counted (``saturated_samples``).
"""
from __future__ import annotations


import numpy as np

from .law import compensator_discretization, compensator_gains
from .learning import learning_update
from .memory import LearnedProfile, MemoryFileError, MemoryStore, default_store, gains_record
from .native import Kernel, default_kernel
from .parameters import (LearningGains, ParameterError, SafetyLimits, TargetImpedance, TrialGrid,
                         check_configuration)
from .qfilter import QFilter
from .reference import ReferenceTrajectory
from . import step_kernel


class SignalError(ValueError):
    """An input signal is not finite; the sample is refused and nothing is learned from it."""


class DivergenceError(SignalError):
    """The position error grew past the divergence bound; the trial is stopped, not committed."""


class TrialAborted(SignalError):
    """A step of a trial that an earlier fault stopped; start the next trial."""


def _require_finite_gains(derived) -> None:
    if not np.all(np.isfinite(derived)):
        raise ParameterError("M_m, C_m, K_m, a, alpha, beta, k1", "values this far apart",
                             "values whose compensator gains (22) L_p = K_m/M_m - a alpha, "
                             "L_v = C_m/M_m - a - alpha, L_r = 1/M_m and learning gain "
                             "beta k1 are finite numbers")


def check_derived_gains(target: TargetImpedance, gains: LearningGains, grid: TrialGrid) -> None:
    """Raise :class:`ParameterError` if valid parameters give non-finite gains of (16)/(14)."""
    with np.errstate(over="ignore", invalid="ignore"):
        lp, lv, lr = compensator_gains(target, gains)
        phi, gamma = compensator_discretization(gains.alpha, grid.step_size)
        _require_finite_gains(np.concatenate([lp, lv, lr, phi, gamma * lp, gamma * lv, gamma * lr,
                                              gains.learning_gain]))


def _listed(v) -> list:
    return [float(x) for x in v]


def _block(name: str, doc: str):
    """A property: block ``name`` of the kernel's buffer as an ndarray of shape (n,) (a copy)."""
    def get(self):
        o = self._at[name]
        return np.array(self._buf[o:o + self.n].tolist())

    def set_(self, values):
        o, n = self._at[name], self.n
        values = np.asarray(values, dtype=float).reshape(n).tolist()
        self._buf[o:o + n] = step_kernel.array.array("d", values)
    return property(get, set_, doc=doc)


def _header(index: int, kind, doc: str):
    """A property: ``buf[index]`` of the kernel's buffer as ``kind``."""
    def get(self):
        return kind(self._buf[index])

    def set_(self, value):
        self._buf[index] = float(value)
    return property(get, set_, doc=doc)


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
    limits : SafetyLimits or None
        Torque limit and divergence bound (default: none).
    fresh_start : bool
        Forget the profile of ``key`` and move ``memory_file`` aside before loading (once per
        key and file in a process, so that the trials after ``fmi2Reset`` keep learning).
    accept_other_gains : bool
        Go on from a profile learned with other gains or another Q-filter (the record of
        :meth:`LearningGains.record`) with a warning; otherwise such a profile is refused
        with :class:`~lic_controller.memory.MemoryFileError` naming what differs.
    buffer : array.array, optional
        The kernel's buffer (``array.array("d")`` of
        :func:`~lic_controller.step_kernel.buffer_size` entries): where the inputs of
        :meth:`step_in_place` are written and its outputs read (the FMU shares it with its
        FMI layer). Default: a buffer of its own.
    kernel : Kernel, optional
        The backend of the kernel (default :func:`~lic_controller.native.default_kernel`).
    """

    y = _block("y", "Compensator state ``y`` of (16), shape (n,).")
    T = _block("T", "Output ``T`` (13) of the last sample, shape (n,).")
    z = _block("z", "Intermediate error ``z`` (15) of the last sample, shape (n,).")
    m = _block("m", "Feedforward ``m_k[j]`` (14) used in the last sample, shape (n,).")
    sample = _header(1, int, "The sample ``j`` computed next (0 at the start of a trial).")
    saturated = _header(4, bool, "Whether the last sample's ``T`` was saturated.")
    saturated_samples = _header(5, int, "Samples of this trial whose ``T`` was saturated.")

    def __init__(self, target: TargetImpedance, gains: LearningGains, grid: TrialGrid,
                 reference: ReferenceTrajectory | None = None, learning: bool = True,
                 key: str = "controller", store: MemoryStore | None = None,
                 memory_file: str = "", limits: SafetyLimits | None = None,
                 fresh_start: bool = False, accept_other_gains: bool = False,
                 buffer=None, kernel: Kernel | None = None):
        if target.n != gains.n:
            raise ValueError(f"target impedance has {target.n} joints but gains have {gains.n}")
        limits = SafetyLimits.none(target.n) if limits is None else limits
        check_configuration(target, gains, grid, limits)
        self.target, self.gains, self.grid = target, gains, grid
        self.limits = limits
        self._t_max = limits.torque_bounds() if limits.limits_torque else None
        self._e_max = limits.error_bounds() if limits.bounds_error else None
        self.reference = reference
        self.learning = bool(learning)
        self.key = key
        self.store = default_store if store is None else store
        self.memory_file = memory_file or ""
        self.accept_other_gains = bool(accept_other_gains)
        n = target.n
        self.n = n
        with np.errstate(over="ignore", invalid="ignore"):
            self.lp, self.lv, self.lr = compensator_gains(target, gains)
            self.phi, self.gamma = compensator_discretization(gains.alpha, grid.step_size)
            # gamma folded into the compensator input gains: y <- phi*y + gl_p*e + gl_v*ė + gl_r*F
            self._glp, self._glv, self._glr = (self.gamma * self.lp, self.gamma * self.lv,
                                               self.gamma * self.lr)
        _require_finite_gains(np.concatenate([self.lp, self.lv, self.lr, self.phi, self._glp,
                                              self._glv, self._glr, gains.learning_gain]))
        self.q_filter = (QFilter(gains.q_cutoff, gains.q_order, grid.step_size)
                         if gains.filters_update else None)
        if reference is not None:
            xd, xd_dot, _ = reference.sample(grid.times())
            self._xd, self._xd_dot = (np.ascontiguousarray(v, dtype=float) for v in (xd, xd_dot))
        else:
            self._xd = self._xd_dot = None
        self._kernel = default_kernel() if kernel is None else kernel
        self._setup_buffer(buffer)
        self.moved_memory_file = None
        if fresh_start and not self.store.started_fresh(key, self.memory_file):
            self.moved_memory_file = self.store.start_fresh(key, self.memory_file)
        self.warnings: list[str] = []
        self.profile: LearnedProfile = self._load()
        self.start_trial()

    def _load(self) -> LearnedProfile:
        """The committed profile of this key; one learned with other gains or another Q is
        refused (:class:`MemoryFileError`) unless ``accept_other_gains`` (then a warning)."""
        profile = self.store.load(self.key, self.grid, self.n, self.gains, self.memory_file)
        notice = self.store.load_notice(self.key)   # a file that left this process's history
        if notice:
            self.warnings.append(notice)
        differ = profile.gains_differences(self.gains)
        if differ:
            where = f"memory file {self.memory_file!r}" if self.memory_file else "this process"
            what = "; ".join(differ)
            if not self.accept_other_gains:
                raise MemoryFileError(
                    f"the learned profile of {self.key!r} in {where} was learned with other "
                    f"gains than this controller's ({what}); learning would go on from a "
                    f"profile of another law: start fresh (lic run --fresh, FMU parameter "
                    f"fresh_start = true), use another memory file, or accept it "
                    f"(lic run --force, FMU parameter accept_other_gains = true)")
            self.warnings.append(f"the learned profile of {self.key!r} in {where} was learned "
                                 f"with other gains ({what}); learning goes on from it "
                                 f"(accept_other_gains)")
        return profile

    # -- the kernel's buffer -------------------------------------------------------------
    def _setup_buffer(self, buffer) -> None:
        """The buffer with the sizes and gains of this controller (its inputs kept)."""
        n = self.n
        size = step_kernel.buffer_size(n)
        if buffer is None:
            buffer = step_kernel.new_buffer(n)
        elif getattr(buffer, "typecode", None) != "d" or len(buffer) != size:
            raise ValueError(f"buffer must be an array.array('d') of {size} entries for {n} joints")
        self._buf = buffer
        self._at = {name: step_kernel.offset(name, n) for name in step_kernel.BLOCKS}
        buffer[0], buffer[2] = n, self.grid.samples
        buffer[3] = n if self._xd is not None else 0   # the reference's row stride
        unbounded = np.full(n, np.inf)
        for name, values in (("a", self.gains.a), ("k1", self.gains.k1), ("phi", self.phi),
                             ("glp", self._glp), ("glv", self._glv), ("glr", self._glr),
                             ("e_max", unbounded if self._e_max is None else self._e_max),
                             ("t_max", unbounded if self._t_max is None else self._t_max)):
            o = self._at[name]
            buffer[o:o + n] = step_kernel.array.array("d", np.asarray(values, dtype=float).tolist())
        self._samples = float(self.grid.samples)

    def _bind(self) -> None:
        """Point the kernel at the reference, the profile in use and this trial's record."""
        if self._xd is not None:
            xd, xd_dot = self._xd, self._xd_dot
        else:   # the inputs X_d, Xdot_d in the buffer (row stride 0)
            view = memoryview(self._buf)
            xd, xd_dot = (view[self._at[b]:self._at[b] + self.n] for b in ("X_d", "Xdot_d"))
        mk = np.ascontiguousarray(self.profile.feedforward, dtype=float)
        self._bound = (xd, xd_dot, mk, self._z_record)   # kept alive while the kernel uses them
        self._step_arrays = self._kernel.arrays(self._buf, *self._bound)
        self._step_function = self._kernel.function

    @property
    def z_record(self) -> np.ndarray:
        """``z_k`` of this trial, shape (N, n): row ``j`` written by sample ``j``."""
        return self._z_record

    @z_record.setter
    def z_record(self, values) -> None:
        self._z_record = np.array(values, dtype=float, order="C")
        if hasattr(self, "_step_arrays"):
            self._bind()

    @property
    def buffer(self):
        """The kernel's buffer (inputs and outputs of :meth:`step_in_place` at
        :func:`~lic_controller.step_kernel.offset` of their block)."""
        return self._buf

    @property
    def kernel(self) -> Kernel:
        """The backend the kernel runs on."""
        return self._kernel

    # -- trial bookkeeping ----------------------------------------------------------------
    def start_trial(self) -> None:
        """Start a trial from ``y = 0`` with the committed profile of this key."""
        self.y = np.zeros(self.n)
        self.sample = 0
        self._z_record = np.zeros((self.grid.samples, self.n))
        self.completed = False
        self.T = np.zeros(self.n)
        self.z = np.zeros(self.n)
        self.m = self.profile.feedforward[0]
        self.fault: str | None = None
        self.saturated_samples = 0
        self.saturated = False
        self._bind()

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
        T, z, m = self.step_lists(x, x_dot, force, x_desired, x_desired_dot)
        return np.array(T), np.array(z), np.array(m)

    def step_lists(self, x, x_dot, force, x_desired=None, x_desired_dot=None):
        """:meth:`step` with ``(T, z, m)`` as lists of floats (no ndarrays: a loop's hot path)."""
        if self.fault is not None:
            raise TrialAborted(f"the trial was stopped ({self.fault}); nothing of it is learned; "
                               f"start the next trial (fmi2Reset)")
        n, at = self.n, self._at
        if not len(x) == len(x_dot) == len(force) == n:
            raise ValueError(f"X, Xdot, F, X_d, Xdot_d must have {n} entries each")
        put = self._put
        put(at["X"], x)
        put(at["Xdot"], x_dot)
        put(at["F"], force)
        if self._xd is None:
            if x_desired is None or x_desired_dot is None:
                raise ValueError("x_desired and x_desired_dot are needed without a built-in reference")
            if not len(x_desired) == len(x_desired_dot) == n:
                raise ValueError(f"X, Xdot, F, X_d, Xdot_d must have {n} entries each")
            put(at["X_d"], x_desired)
            put(at["Xdot_d"], x_desired_dot)
        self.step_in_place()
        buf, t, z, m = self._buf, at["T"], at["z"], at["m"]
        return buf[t:t + n].tolist(), buf[z:z + n].tolist(), buf[m:m + n].tolist()

    def _put(self, o: int, values) -> None:
        """``values`` (n numbers) into the buffer from index ``o`` on."""
        buf = self._buf
        if self.n == 3:
            buf[o], buf[o + 1], buf[o + 2] = values
        else:
            for i, v in enumerate(values):
                buf[o + i] = v

    def step_in_place(self) -> bool:
        """:meth:`step` on the inputs in :attr:`buffer`; the outputs ``T, z, m`` go there.

        The inputs ``X, Ẋ, F`` (and ``X_d, Ẋ_d`` without a built-in reference) are the
        blocks of :data:`~lic_controller.step_kernel.BLOCKS` of the same names, as are the
        outputs; the FMU's FMI layer writes and reads them there. Raises as :meth:`step`.

        Returns
        -------
        bool
            :attr:`saturated`: whether ``T`` was saturated to the torque limit.
        """
        if self.fault is not None:
            raise TrialAborted(f"the trial was stopped ({self.fault}); nothing of it is learned; "
                               f"start the next trial (fmi2Reset)")
        code = self._step_function(self._step_arrays)
        if code:
            self._refuse(code)
        buf = self._buf
        if buf[1] == self._samples:
            self._complete_trial()
        return buf[4] != 0.0

    def _refuse(self, code: int):
        """Stop the trial for what the kernel found (``code``) in sample ``j``."""
        j, n, buf, at = self.sample, self.n, self._buf, self._at

        def block(name):
            return buf[at[name]:at[name] + n].tolist()

        x = block("X")
        if self._xd is not None:
            xd, xd_dot = (v.tolist() for v in self.desired(j))
        else:
            xd, xd_dot = block("X_d"), block("Xdot_d")
        if code == step_kernel.NONFINITE_INPUT:
            self._abort(SignalError, f"non-finite input at sample {j}: X={x}, "
                        f"Xdot={block('Xdot')}, F={block('F')}, X_d={xd}, Xdot_d={xd_dot}")
        if code == step_kernel.DIVERGED:
            e = [a - b for a, b in zip(xd, x)]
            i = int(np.argmax(np.abs(e) - self._e_max))
            self._abort(DivergenceError, f"diverged at sample {j}: position error e[{i + 1}] = "
                        f"{float(e[i])!r} exceeds divergence_bound[{i + 1}] = "
                        f"{float(self._e_max[i])!r}")
        self._abort(SignalError, f"non-finite output at sample {j} (T = {block('T_new')}): "
                    f"the inputs are too large")

    def _abort(self, kind, message: str):
        """Stop the trial: nothing of it is committed; raise ``kind(message)``."""
        self.fault = message
        raise kind(message + "; the trial is stopped and not committed")

    def _complete_trial(self) -> None:
        """The trial reached its end: apply (14) (if learning) and commit."""
        profile = self.profile
        if self.learning:
            feedforward = learning_update(profile.feedforward, self.z_record,
                                          self.gains.learning_gain, self.gains.lead, self.q_filter)
            if self._t_max is not None:  # anti-windup: no feedforward beyond the torque limit
                feedforward = np.clip(feedforward, -self._t_max, self._t_max)
            updates = profile.updates + 1
        else:
            feedforward = profile.feedforward
            updates = profile.updates
        if not np.all(np.isfinite(feedforward)):
            self._abort(SignalError, "learning update is not finite")
        committed = LearnedProfile(feedforward, profile.step_size, profile.trials + 1, updates,
                                   gains_record(self.gains))
        self.store.commit(self.key, committed, self.memory_file)
        self.completed = True
        # the running trial keeps applying the profile it started with; the next trial
        # (after reset / start_trial) uses the committed one
        self.committed_profile = committed

    def next_trial(self) -> None:
        """Reload the committed profile and start the next trial (what ``fmi2Reset`` does)."""
        self.profile = self._load()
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
        self._bind()
