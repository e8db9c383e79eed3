"""The controller FMU's FMI variables mapped onto the core -- written once, for FMI 2 and 3.

All math is in :mod:`lic_controller`; :class:`ControllerMapping` only maps FMI variables onto
it. The slave classes are this mapping on an FMI framework:
``fmu_src/LearningImpedanceController.py`` (FMI 2.0, pythonfmu) and
``fmu_src/LearningImpedanceController_fmi3.py`` (FMI 3.0, pythonfmu3), each with its
version's adapter from :mod:`fmu_common` first. :class:`fmu_common.VariableTable` registers
the variables in the version's form (``X[1..3]`` or the array ``X``); the FMI 3 FMU adds
what only arrays can carry: the learned profile ``m_profile[3][N]`` and a warm start
(``warm_start``, ``m_initial[3][N]``).

The learned profile lives in the core's process-wide ``MemoryStore`` keyed by the instance
name, so it survives ``fmi2Reset``/``fmi3Reset`` (which build a new object of the slave
class) and ``FreeInstance`` + ``Instantiate``; with ``memory_file`` it survives the process.
Because the name is the key, the FMU's native layer refuses a second live instance with a
name in use (``exclusive_instance_name``), across both FMI versions (one store). A
``doStep`` of ``k`` samples steps the core ``k`` times with the inputs held
(:func:`fmu_common.protocol.samples_in_step`).

The number of task axes and their kinds (length or angle: the variables' units) are the
build's (``lic build --axes N``, :mod:`fmu_common.axes`), for both FMI versions: a vector has
N entries (FMI 2: ``X[1] .. X[N]``; FMI 3: an array of N), the profile arrays are
``[N][samples]``; without them the FMU has the SCARA's three axes. The built-in reference
is the paper's (33) (``reference.*``, three axes only) or waypoints per axis
(``reference.waypoints``, :mod:`lic_controller.waypoints`).

The inputs ``X, Xdot, F, X_d, Xdot_d`` and outputs ``T, z, m`` live in the core's kernel
buffer, which the FMI 2.0 slave shares with the FMU's native FMI layer
(:mod:`fmu_common.shared`, :meth:`ControllerMapping.fmi_shared_reals`): while stepping, their
``fmi2GetReal``/``fmi2SetReal`` are served in C. The FMI 3.0 layer reads and writes the same
cells through the slave.
"""
from __future__ import annotations

import json

import numpy as np

from fmu_common import VariableTable, restore_variables, shared, variable_values, vector
from fmu_common.axes import read_layout
from fmu_common.protocol import (ERROR, DefaultExperiment, Status, log_text, samples_in_step,
                                 step_refusal)
from fmu_common.state import set_state_or_refuse
from lic_controller import step_kernel
from lic_controller.controller import LearningImpedanceController as ControllerCore, SignalError
from lic_controller.memory import LearnedProfile, MemoryFileError, default_store
from lic_controller.parameters import (LearningGains, ParameterError, SafetyLimits, TargetImpedance,
                                       TrialGrid, paper_gains, paper_grid, paper_target_impedance)
from lic_controller.reference import ReferenceTrajectory
from lic_controller.waypoints import WaypointTrajectory

_REFERENCE_FIELDS = ("z_start", "z_depth", "z_down_time", "z_up_time", "theta2_start",
                     "theta2_end", "theta3_start", "theta3_end", "theta_move_time")
_REFERENCE_UNITS = ("m", "m", "s", "s", "rad", "rad", "rad", "rad", "s")


def builtin_reference(waypoints: str, paper: dict, n: int):
    """The built-in reference of ``n`` axes: the waypoints of the JSON text ``waypoints``
    (``[[[t, x], ...], ...]``, one list per axis), or with ``""`` the paper's (33) from the
    ``reference.*`` values ``paper`` (three axes) or every axis held at 0 (other counts).

    Raises
    ------
    ParameterError
        Naming ``reference.waypoints``: not JSON, not waypoints, or not ``n`` axes.
    """
    if not isinstance(waypoints, str):
        raise ParameterError("reference.waypoints", waypoints, "a JSON text or an empty string")
    if not waypoints.strip():
        if n == 3:
            return ReferenceTrajectory(**paper)
        return WaypointTrajectory.from_waypoints([[[0.0, 0.0]]] * n)
    try:
        data = json.loads(waypoints)
    except ValueError as exc:
        raise ParameterError("reference.waypoints", waypoints[:80],
                             f"JSON text [[[t, x], ...], ...] ({exc})") from None
    reference = WaypointTrajectory.from_waypoints(data)
    if reference.n != n:
        raise ParameterError("reference.waypoints", f"{reference.n} axes",
                             f"one list of [time, value] pairs per axis: {n} lists")
    return reference


class ControllerMapping:
    """FMI variables of the learning impedance controller -> :mod:`lic_controller`."""

    author = "learning-impedance-control project"
    description = ("Learning impedance controller of Cheah & Wang: law (13), compensator (16), "
                   "learned feedforward (14) that persists across fmi2Reset")
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=3600.0 / 244.0,
                                           step_size=1.0 / 244.0)
    exclusive_instance_name = True  # the learned profile is kept under the instance name
    instance_name_scope = "lic_controller.memory.default_store"  # one store for FMI 2 and 3
    _INPUTS, _OUTPUTS = ("X", "Xdot", "F", "X_d", "Xdot_d"), ("T", "z", "m")
    # the inputs and outputs: cells of the core's kernel buffer (fmu_common.shared)
    X, Xdot, F, X_d, Xdot_d, T, z, m = (shared.SharedAttribute() for _ in range(8))

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        layout = read_layout(self.resources)   # the build's axes (default: the SCARA's 3)
        n = self.axes = layout.n
        if n != 3:
            self.modelName = f"{type(self).__name__}_{n}axes"
        target, gains, grid = paper_target_impedance(), paper_gains(), paper_grid()
        # parameters (the paper's (32), (35) for 3 axes; for other counts its z axis' values
        # on length axes and its θ axes' on angle axes)
        pick = (lambda v: v.copy()) if n == 3 else (
            lambda v: np.array([v[0] if u == "m" else v[1] for u in layout.units]))
        self.M_m, self.C_m, self.K_m = (pick(target.inertia), pick(target.damping),
                                        pick(target.stiffness))
        self.k1, self.a = pick(gains.k1), pick(gains.a)
        self.alpha, self.beta = pick(gains.alpha), pick(gains.beta)
        self.lead = gains.lead
        self.q_cutoff, self.q_order = [0.0] * n, gains.q_order
        self.accept_other_gains = False
        self.step_size = grid.step_size
        self.samples = grid.samples
        self.learning = True
        self.use_builtin_reference = True
        self.memory_file = ""
        self.fresh_start = False
        self.warm_start = False      # FMI 3: start from m_initial (a warm start)
        self._m_initial = None
        self.torque_limit = [0.0] * n
        self.divergence_bound = [0.0] * n
        self.saturated_samples = 0
        paper = ReferenceTrajectory()
        self.reference = {name: getattr(paper, name) for name in _REFERENCE_FIELDS}
        self.waypoints = ""
        reference = builtin_reference("", self.reference, n)
        # inputs and outputs, in the buffer the core's kernel works on
        self._buffer = step_kernel.new_buffer(n)
        for name in self._INPUTS + self._OUTPUTS:
            shared.bind(self, name, shared.SharedVector.of(
                self._buffer, step_kernel.offset(name, n), n))
        self.X_d = list(reference.initial_position())
        self.trial = 0
        self.core = None

        v = VariableTable(self, layout.names)
        self._variables = v
        length, speed, force = layout.of("position"), layout.of("velocity"), layout.of("force")
        for name, desc, units in (
                ("X", "measured position X{i} of {axis}", length),
                ("Xdot", "measured velocity dX{i}/dt of {axis}", speed),
                ("F", "measured contact force F{i} on {axis}", force),
                ("X_d", "reference position X_d{i} of {axis} (used when use_builtin_reference=false)", length),
                ("Xdot_d", "reference velocity dX_d{i}/dt of {axis} (used when use_builtin_reference=false)", speed)):
            v.real_vector(name, (lambda n=name: getattr(self, n)), causality="input",
                          description=desc, units=units)
        v.real_vector("T", lambda: self.T, causality="output", units=force,
                      description="task-space force/torque T{i} of (13) on {axis}, held over the sample")
        v.real_vector("z", lambda: self.z, causality="output", units=speed,
                      description="intermediate error z{i} of (15) on {axis}")
        v.real_vector("m", lambda: self.m, causality="output", units=force,
                      description="learned feedforward m_k{i} in use (14) on {axis}")
        v.integer("trial", lambda: self.trial, causality="output",
                  description="index of the current trial: trials completed on this memory before it")
        v.integer("saturated_samples", lambda: self.saturated_samples, causality="output",
                  description="samples of this trial in which T was saturated to torque_limit")
        rate = ("1/s",) * n
        for name, desc, units in (
                ("M_m", "target inertia M_m{i} of (7)/(32), > 0", layout.of("inertia")),
                ("C_m", "target damping C_m{i} of (7)/(32), > 0", layout.of("damping")),
                ("K_m", "target stiffness K_m{i} of (7)/(32), > 0", layout.of("stiffness")),
                ("k1", "feedback gain k1{i} of (22), K_v = K_y = k1, > 0", layout.of("damping")),
                ("a", "position weight a{i} of (15), K_p = a k1, > 0", rate),
                ("alpha", "compensator pole alpha{i} of (16), > 0", rate),
                ("beta", "learning rate beta{i} of (14), in (0, 2)", (None,) * n)):
            v.real_vector(name, (lambda n=name: getattr(self, n)), causality="parameter",
                          description=desc, units=units)
        v.integer("lead", lambda: self.lead, self._setter("lead"), causality="parameter",
                  description="lead of the learning update in samples: m_k+1[j] = m_k[j] + beta k1 z_k[j+lead], >= 0")
        v.real_vector("q_cutoff", lambda: self.q_cutoff, causality="parameter", units=("Hz",) * n,
                      description="cut-off of the zero-phase Butterworth Q-filter of the update on "
                                  "{axis}, m_k+1 = Q(m_k + beta k1 z_k[. + lead]) over the trial; "
                                  "0: no Q-filter (the paper's (14)), else in (0, 1/(2 step_size))")
        v.integer("q_order", lambda: self.q_order, self._setter("q_order"), causality="parameter",
                  description="Butterworth order of one pass of the Q-filter (applied forward "
                              "and backward: zero phase), in [1, 8]")
        v.boolean("accept_other_gains", lambda: self.accept_other_gains,
                  self._setter("accept_other_gains"), causality="parameter",
                  description="go on from a learned profile (memory_file or this process's) "
                              "learned with other gains or another Q-filter, with a warning; "
                              "false: such a profile is refused at initialisation with a "
                              "message naming what differs")
        v.real("step_size", lambda: self.step_size, self._setter("step_size"), causality="parameter",
               unit="s", description="sample period h of the trial grid; a doStep of k h steps k samples "
                                     "with the inputs held (k a whole number)")
        v.integer("samples", lambda: self.samples, self._setter("samples"), causality="parameter",
                  structural=True,
                  description="samples N per trial; the update (14) is committed after sample N-1")
        v.boolean("learning", lambda: self.learning, self._setter("learning"), causality="parameter",
                  description="apply the learning update (14) at the end of each complete trial")
        v.boolean("use_builtin_reference", lambda: self.use_builtin_reference,
                  self._setter("use_builtin_reference"), causality="parameter",
                  description="use the built-in reference (33) or reference.waypoints instead of "
                              "the inputs X_d, Xdot_d")
        v.string("memory_file", lambda: self.memory_file, self._setter("memory_file"),
                 causality="parameter",
                 description="optional file that keeps the learned profile across processes (empty: none)")
        v.boolean("fresh_start", lambda: self.fresh_start, self._setter("fresh_start"),
                  causality="parameter",
                  description="start from m_0 = 0: move memory_file to memory_file.<date>-<time>.bak "
                              "(once per instance name and file in a process; later resets keep learning)")
        v.real_vector("torque_limit", lambda: self.torque_limit, causality="parameter", units=force,
                      description="saturate |T{i}| on {axis} to this (and clip m to it), >= 0; 0: no limit")
        v.real_vector("divergence_bound", lambda: self.divergence_bound, causality="parameter",
                      units=length,
                      description="stop the trial (not committed) when |X_d{i} - X{i}| on {axis} "
                                  "exceeds this, >= 0; 0: no bound")
        if n == 3:
            for name, unit in zip(_REFERENCE_FIELDS, _REFERENCE_UNITS):
                v.real(f"reference.{name}", (lambda n=name: self.reference[n]),
                       (lambda value, n=name: self.reference.__setitem__(n, value)),
                       causality="parameter", unit=unit,
                       description=f"built-in reference (33): {name}")
        v.string("reference.waypoints", lambda: self.waypoints, self._setter("waypoints"),
                 causality="parameter",
                 description="built-in reference as waypoints with quintic blends, JSON "
                             "[[[t, x], ...], ...] (one list of [time s, value] per axis); empty: "
                             + ("the paper's (33) of reference.*" if n == 3 else "every axis holds 0"))
        if v.fmi_version >= 3:  # arrays: the profile as a whole, read or set in one call
            axes = ("axes z1, theta2, theta3 in N, N.m, N.m" if n == 3 else
                    f"axes {', '.join(layout.names)} in {', '.join(force)}")
            v.real_array("m_profile", self._profile_values, causality="output",
                         shape=(n, "samples"), initial="calculated", in_state=False,
                         description="the learned feedforward m_k of (14) for the next trial, "
                                     f"[axis][sample] ({axes}): "
                                     "the profile in use until the trial's last sample, then "
                                     "the committed m_k+1")
            v.boolean("warm_start", lambda: self.warm_start, self._setter("warm_start"),
                      causality="parameter",
                      description="start from m_initial instead of the profile kept under the "
                                  "instance name (memory_file is moved aside as with "
                                  "fresh_start; once per instance name and file in a process)")
            v.real_array("m_initial", self._initial_values, self._set_initial,
                         causality="parameter", shape=(n, "samples"),
                         description="the feedforward a warm start begins with, [axis][sample] "
                                     f"({', '.join(force)}); used when warm_start = true")
        signals = ("X", "Xdot", "F", "X_d", "Xdot_d")
        v.fast_access(outputs={n: n for n in signals + ("T", "z", "m")},
                      inputs={n: n for n in signals})

    def fmi_shared_reals(self):
        """The inputs and outputs for the native FMI layer to serve in C (once the core exists)."""
        if self.core is None:
            return None
        return shared.declare(self, read=self._INPUTS + self._OUTPUTS, write=self._INPUTS)

    def log(self, msg, status=Status.ok, category=None, debug=None):
        super().log(log_text(self, msg), status, category)  # '%' for pythonfmu's binary

    def _setter(self, name):
        return lambda value: setattr(self, name, value)

    # -- the FMI 3 arrays -------------------------------------------------------------------
    def _profile_values(self) -> list:
        """``m_profile``: [axis][sample], flat in row-major order."""
        core = self.core
        if core is None:
            return [0.0] * (self.axes * int(self.samples))
        profile = core.committed_profile if core.completed else core.profile
        return profile.feedforward.T.ravel().tolist()

    def _initial_values(self) -> list:
        values = self._m_initial
        n = self.axes * int(self.samples)
        return list(values) if values is not None and len(values) == n else [0.0] * n

    def _set_initial(self, values) -> None:
        self._m_initial = [float(x) for x in values]

    def _apply_warm_start(self, grid: TrialGrid, gains: LearningGains) -> str | None:
        """Make ``m_initial`` the committed profile of this instance name (once per name and
        memory file in the process, like ``fresh_start``); the old memory file is moved aside.
        Returns where it went, or ``None``."""
        key, file = self.instance_name, self.memory_file
        if default_store.started_fresh(key, file):
            return None
        values = np.asarray(self._initial_values(), dtype=float)
        n = self.axes
        if values.size != n * grid.samples or not np.all(np.isfinite(values)):
            raise ParameterError("m_initial", f"{values.size} values", f"{n} x samples = "
                                 f"{n * grid.samples} finite values")
        moved = default_store.start_fresh(key, file)
        profile = LearnedProfile(values.reshape(n, grid.samples).T.copy(), grid.step_size, 0, 0,
                                 gains.record())
        default_store.commit(key, profile, file)
        return moved

    # -- FMI ------------------------------------------------------------------------------
    def exit_initialization_mode(self):
        try:
            target = TargetImpedance(self.M_m, self.C_m, self.K_m)
            gains = LearningGains(self.k1, self.a, self.alpha, self.beta, self.lead,
                                  q_cutoff=self.q_cutoff, q_order=self.q_order)
            grid = TrialGrid(self.step_size, self.samples)
            limits = SafetyLimits(self.torque_limit, self.divergence_bound)
            if not isinstance(self.memory_file, str):
                raise ParameterError("memory_file", self.memory_file, "a path or an empty string")
            reference = builtin_reference(self.waypoints, self.reference, self.axes) \
                if self.use_builtin_reference else None
            warm_moved = self._apply_warm_start(grid, gains) if self.warm_start else None
            self.core = ControllerCore(target, gains, grid, reference=reference,
                                       learning=self.learning, key=self.instance_name,
                                       memory_file=self.memory_file, limits=limits,
                                       fresh_start=bool(self.fresh_start) and not self.warm_start,
                                       accept_other_gains=bool(self.accept_other_gains),
                                       buffer=self._buffer)
        except Exception as exc:  # noqa: BLE001 - an exception would reach pythonfmu's binary
            # (FMUs built without a C compiler): pythonfmu 0.7 answers fmi2Fatal and releases
            # the slave twice (host SIGSEGV after a few). The error is logged; the native layer
            # answers fmi2Error (ERROR), pythonfmu fmi2OK; every doStep then answers
            # fmi2Discard with the message.
            self.core = None
            self.init_error = f"{type(exc).__name__}: {exc}" if not isinstance(
                exc, (ParameterError, MemoryFileError)) else str(exc)
            self.log(self.init_error, Status.error)
            return ERROR
        self.init_error = None
        moved = self.core.moved_memory_file or warm_moved
        if moved:
            self.log(f"{'warm' if self.warm_start else 'fresh'} start: the old memory file is now "
                     f"{moved!r}", Status.ok)
        for warning in self.core.warnings:
            self.log(warning, Status.warning)
        self.trial = self.core.trial_index
        self.m = list(self.core.m)

    def terminate(self):
        default_store.release(self.instance_name)  # the memory file's lock, for other processes

    def do_step(self, current_time, step_size):
        core = self.core
        if core is None:
            self.log(f"doStep: the controller is not initialised: "
                     f"{getattr(self, 'init_error', None) or 'exitInitializationMode was not called'}",
                     Status.error)
            return False
        # a step of k samples (within 0.5 ns per sample: an engine whose clock counts whole
        # nanoseconds, libcosim, rounds h) steps the core k times with the inputs held
        h = core.grid.step_size
        samples = 1 if step_size == h else samples_in_step(step_size, h)
        if samples is None:
            self.log(step_refusal(step_size, h), Status.error)
            return ERROR
        try:
            for _ in range(samples):
                if core.step_in_place():   # the inputs and outputs are in the shared buffer
                    # T was saturated
                    self.saturated_samples = core.saturated_samples
                    if core.saturated_samples == 1:
                        self.log(f"doStep at t = {current_time!r}: T = {self.T.tolist()} saturated to "
                                 f"torque_limit = {core.limits.torque_limit.tolist()} (reported once "
                                 f"a trial; see the output saturated_samples)", Status.warning)
        except SignalError as exc:
            self.log(f"doStep at t = {current_time!r}: {exc}", Status.error)
            return False
        except (MemoryFileError, OSError) as exc:  # committing the trial to the memory file
            self.log(f"doStep at t = {current_time!r}: the trial's end could not be committed: "
                     f"{exc}", Status.error)
            return False
        except Exception as exc:  # noqa: BLE001 - an exception would crash pythonfmu's binary
            self.log(f"doStep at t = {current_time!r}: {type(exc).__name__}: {exc}", Status.error)
            return False
        if core.completed:
            self.trial = core.trial_index + 1
        return True

    # -- FMU state: canGetAndSetFMUstate, canSerializeFMUstate (JSON, see fmu_common.state) --
    def _get_fmu_state(self):
        """The variables' values and the core's state (compensator ``y``, sample index, the
        trial's recorded ``z``, the learned profile in use and the trial counters)."""
        core = None if self.core is None else self.core.get_state()
        return {"variables": variable_values(self), "trial": int(self.trial), "core": core}

    def _set_fmu_state(self, state):
        return set_state_or_refuse(self, state)  # fmu_common.state: ERROR if unusable

    def _restore_state(self, state):
        values = state["variables"]
        restore_variables(self, values)
        if state["core"] is None:
            self.core = None
        else:
            if self.core is None:  # a new instance: build the core from the restored parameters
                fresh, warm = getattr(self, "fresh_start", False), getattr(self, "warm_start", False)
                self.fresh_start = self.warm_start = False  # restoring never starts afresh
                try:
                    self.exit_initialization_mode()
                finally:
                    self.fresh_start, self.warm_start = fresh, warm
                if self.core is None:
                    raise ValueError(self.init_error)
            self.core.set_state(state["core"])
        self.T, self.z, self.m = (vector(values, name, self.axes) for name in ("T", "z", "m"))
        self.trial = int(state["trial"])
        if "saturated_samples" in values:
            self.saturated_samples = int(values["saturated_samples"])
