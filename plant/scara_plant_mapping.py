"""The plant FMU's FMI variables mapped onto the cores -- written once, for FMI 2 and 3.

All math is in :mod:`scara_plant` and :mod:`sensor_models`; :class:`ScaraPlantMapping` only
maps FMI variables onto them. The slave classes are this mapping on an FMI framework:
``plant/ScaraPlant.py`` (FMI 2.0, pythonfmu) and ``plant/ScaraPlant_fmi3.py`` (FMI 3.0,
pythonfmu3), each with its version's adapter from :mod:`fmu_common` first (vectors as
``X[1..3]`` or as the array ``X``). The plant lives on the sample grid ``step_size`` like the
controller: a ``doStep`` of ``k`` samples integrates ``k`` samples of ``step_size`` with the
torque held (0: any step, integrated as one sample of its own length).

Beside the true ``X, Xdot, F`` it outputs what the robot's sensors measure of them,
``X_meas, Xdot_meas, F_meas`` (encoders, a velocity estimator, a force sensor, additive
noise; parameters ``sensor_*``, all off by default, when the measured outputs are the true
ones bit for bit). The sensors measure at every sample of the grid, so their filters run at
``step_size`` whatever the communication step; each trial has its own seeded draws
(``sensor_seed``, ``sensor_trial``).

The inputs ``T`` and outputs ``X, Xdot, F, Xddot, X_meas, Xdot_meas, F_meas`` live in arrays
this slave shares with the FMU's native FMI layer (:mod:`fmu_common.shared`; the true state
in the core's kernel buffer): while stepping, their ``fmi2GetReal``/``fmi2SetReal`` are
served in C (``Xddot`` computed there by the compiled kernel when ``T`` changed). With the
sensor models off, ``X_meas, Xdot_meas, F_meas`` are the cells of ``X, Xdot, F``; with one
on, cells of their own that ``doStep`` fills after each sample.
"""
from __future__ import annotations

import math
from math import isfinite

from fmu_common import VariableTable, restore_variables, shared, variable_values, vector
from fmu_common.protocol import (ERROR, DefaultExperiment, Status, log_text, samples_in_step,
                                 step_refusal)
from fmu_common.state import set_state_or_refuse
from scara_plant.kernels import BUFFER_SIZE, LAYOUT
from scara_plant.native import default_kernels
from scara_plant.parameters import EnvironmentParameters, ParameterError, ScaraParameters
from scara_plant.plant import ScaraPlant as PlantCore
from sensor_models import SensorModel, SensorParameterError, SensorParameters

_LENGTH = ("m", "rad", "rad")
_SPEED = ("m/s", "rad/s", "rad/s")
_ACCEL = ("m/s2", "rad/s2", "rad/s2")
_FORCE = ("N", "N.m", "N.m")
_HZ = ("Hz", "Hz", "Hz")
_MEASURED = ("X_meas", "Xdot_meas", "F_meas")

_INITIALISATIONS: dict = {}
"""(slave module, instance name) -> trials initialised in this process (``sensor_trial =
-1``: the trial index); the FMI 2 and FMI 3 plants count apart, as two FMUs."""

_SENSOR_VECTORS = (  # name, units, description of the per-joint sensor parameters
    ("position_resolution", _LENGTH, "encoder resolution of {axis} per count, in [0, 1]; 0: exact position"),
    ("velocity_cutoff", _HZ, "cut-off of the velocity estimator's first-order low-pass on {axis}, "
                             "0 (the raw backward difference) or below 1/(2 step_size)"),
    ("force_bias", _FORCE, "constant bias of the force sensor on {axis}, |b| <= 1e6"),
    ("force_noise_std", _FORCE, "standard deviation of the force sensor's own noise on {axis} "
                                "(before its low-pass), in [0, 1e3]"),
    ("force_cutoff", _HZ, "cut-off of the force sensor's first-order low-pass on {axis}, "
                          "0 (none) or below 1/(2 step_size)"),
    ("position_std", _LENGTH, "standard deviation of Gaussian noise added to X_meas{i}, in [0, 1e3]"),
    ("velocity_std", _SPEED, "standard deviation of Gaussian noise added to Xdot_meas{i}, in [0, 1e3]"),
    ("force_std", _FORCE, "standard deviation of Gaussian noise added to F_meas{i} (where the "
                          "force sensor reads), in [0, 1e3]"),
)


class ScaraPlantMapping:
    """FMI variables of the SCARA plant, its environment and its sensors -> the cores."""

    author = "learning-impedance-control project"
    description = ("3-DOF SCARA robot (SEIKO TT3000 structure, dynamics (29)-(30)) with a "
                   "one-sided compliant plane on the z axis (6); joint space = task space")
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=3600.0 / 244.0,
                                           step_size=1.0 / 244.0)
    # the input and outputs: cells of the core's kernel buffer (fmu_common.shared)
    T, X, Xdot, F, X_meas, Xdot_meas, F_meas = (shared.SharedAttribute() for _ in range(7))

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        robot, env = ScaraParameters(), EnvironmentParameters()
        self.params = {name: getattr(robot, name) for name in
                       ("m1", "m2", "m3", "a2", "a3", "gravity", "coulomb_velocity")}
        self.viscous_friction = list(robot.viscous_friction)
        self.coulomb_friction = list(robot.coulomb_friction)
        self.substeps = robot.substeps
        self.integrator = robot.integrator
        self.tolerance = robot.tolerance
        self.env = {"contact_stiffness": env.contact_stiffness,
                    "contact_height": env.contact_height,
                    "contact_damping": env.contact_damping}
        self.X0 = [0.0, 2.017, 1.885]
        self.step_size = type(self).default_experiment.step_size  # the paper's 1/244 s
        self.core = None
        self._kernels = default_kernels()
        self._buffer, _ = self._kernels.buffer(BUFFER_SIZE)
        buf, zeros = self._buffer, shared.new_array(2)   # F[2], F[3] are always 0
        shared.bind(self, "X", shared.SharedVector.of(buf, LAYOUT["q"], 3))
        shared.bind(self, "Xdot", shared.SharedVector.of(buf, LAYOUT["qd"], 3))
        shared.bind(self, "F", shared.SharedVector([(buf, LAYOUT["f1"]), (zeros, 0), (zeros, 1)]))
        shared.bind(self, "T", shared.SharedVector.of(buf, LAYOUT["tau"], 3,
                                                      stale=(buf, LAYOUT["stale"])))
        self.X = self.X0
        self._Xddot = [0.0] * 3
        # sensor models (sensor_models.SensorParameters), all off
        self.sensor = {name: [0.0] * 3 for name, _, _ in _SENSOR_VECTORS}
        self.sensor["force_measured"] = [True, False, False]
        self.sensor_differentiate_position = False
        self.sensor_seed, self.sensor_trial, self.sensor_samples = 0, -1, 3600
        self.sensors = None
        self._measured = shared.new_array(9)   # X_meas, Xdot_meas, F_meas with a sensor on
        self._bind_measured()

        v = VariableTable(self)
        self._variables = v
        v.real_vector("T", lambda: self.T, causality="input", units=_FORCE,
                      description="applied force/torque T{i} on {axis} (zero-order hold over the step)")
        v.real_vector("X", lambda: self.X, causality="output", units=_LENGTH,
                      description="position X{i} of {axis}")
        v.real_vector("Xdot", lambda: self.Xdot, causality="output", units=_SPEED,
                      description="velocity dX{i}/dt of {axis}")
        v.real_vector("Xddot", self._acceleration, causality="output", units=_ACCEL,
                      description="acceleration d2X{i}/dt2 of {axis} with the current input T (direct feedthrough)")
        v.real_vector("F", lambda: self.F, causality="output", units=_FORCE,
                      description="contact force F{i} of the environment (6) on {axis}")
        v.real_vector("X_meas", lambda: self.X_meas, causality="output", units=_LENGTH,
                      description="position X{i} of {axis} as the sensors measure it (X{i} "
                                  "with the sensor models off)")
        v.real_vector("Xdot_meas", lambda: self.Xdot_meas, causality="output", units=_SPEED,
                      description="velocity dX{i}/dt of {axis} as the sensors measure it")
        v.real_vector("F_meas", lambda: self.F_meas, causality="output", units=_FORCE,
                      description="contact force F{i} on {axis} as the force sensor measures it")
        for name, unit, desc in (
                ("m1", "kg", "mass of link one (the z carriage), > 0"),
                ("m2", "kg", "mass of link two, > 0"),
                ("m3", "kg", "mass of link three, > 0"),
                ("a2", "m", "length of link two, > 0"),
                ("a3", "m", "length of link three, > 0"),
                ("gravity", "m/s2", "gravitational acceleration along -z, in [0, 100]"),
                ("coulomb_velocity", "m/s", "velocity scale v_c of the smooth Coulomb friction Fc tanh(v/v_c), > 0")):
            v.real(name, (lambda n=name: self.params[n]),
                   (lambda value, n=name: self.params.__setitem__(n, value)),
                   causality="parameter", unit=unit, description=desc)
        v.real_vector("viscous_friction", lambda: self.viscous_friction, causality="parameter",
                      units=("N.s/m", "N.m.s/rad", "N.m.s/rad"),
                      description="viscous friction b{i} of {axis}, >= 0")
        v.real_vector("coulomb_friction", lambda: self.coulomb_friction, causality="parameter",
                      units=_FORCE, description="Coulomb friction level Fc{i} of {axis}, >= 0")
        v.integer("substeps", lambda: self.substeps, lambda value: setattr(self, "substeps", value),
                  causality="parameter",
                  description="integration sub-steps per sample, the fewest (more where the "
                              "error estimate exceeds tolerance), in [1, 10000]")
        v.string("integrator", lambda: self.integrator, lambda value: setattr(self, "integrator", value),
                 causality="parameter",
                 description="integration method of a sub-step: dop853 (default, with error control), "
                             "rk4, rk6 or the others of scara_plant.integrators.METHODS")
        v.real("tolerance", lambda: self.tolerance, lambda value: setattr(self, "tolerance", value),
               causality="parameter", unit="m",
               description="local error tolerance of a sub-step [m, rad], in [0, 1] (0: always "
                           "substeps); only for a method with an error estimate (dop853)")
        for name, unit, desc in (
                ("contact_stiffness", "N/m", "environment stiffness K_s of (6), in [0, 1e9] (0: no plane)"),
                ("contact_height", "m", "height X_s of the undeformed plane: contact while z1 < X_s"),
                ("contact_damping", "N.s/m", "damping of the plane while in contact, >= 0")):
            v.real(f"environment.{name}", (lambda n=name: self.env[n]),
                   (lambda value, n=name: self.env.__setitem__(n, value)),
                   causality="parameter", unit=unit, description=desc)
        v.real_vector("X0", lambda: self.X0, causality="parameter", units=_LENGTH,
                      description="initial position X{i}(0) of {axis}; the robot starts at rest")
        v.real("step_size", lambda: self.step_size, lambda value: setattr(self, "step_size", value),
               causality="parameter", unit="s",
               description="sample period h: a doStep of k h integrates k samples of h with T held "
                           "(k a whole number); 0: any step, integrated as one sample; 0 or in [1e-06, 1]")
        for name, units, desc in _SENSOR_VECTORS:
            v.real_vector(f"sensor_{name}", (lambda n=name: self.sensor[n]), causality="parameter",
                          units=units, description=desc)
        v.boolean_vector("sensor_force_measured", lambda: self.sensor["force_measured"], 3,
                         causality="parameter",
                         description="the force sensor reads channel {i}; the others pass F through",
                         array_text="the channels the force sensor reads; the others pass F "
                                    "through")
        v.boolean("sensor_differentiate_position", lambda: self.sensor_differentiate_position,
                  lambda value: setattr(self, "sensor_differentiate_position", value),
                  causality="parameter",
                  description="Xdot_meas is the low-passed backward difference of X_meas (needs "
                              "step_size > 0) instead of the velocity plus its noise")
        v.integer("sensor_seed", lambda: self.sensor_seed, lambda value: setattr(self, "sensor_seed", value),
                  causality="parameter", description="seed of the sensors' random draws, in [0, 2147483647]")
        v.integer("sensor_trial", lambda: self.sensor_trial,
                  lambda value: setattr(self, "sensor_trial", value), causality="parameter",
                  description="trial index of the draws, >= 0; -1: the number of trials this "
                              "instance name initialised before in this process (a host that "
                              "resets the FMU between trials gets new draws every trial)")
        v.integer("sensor_samples", lambda: self.sensor_samples,
                  lambda value: setattr(self, "sensor_samples", value), causality="parameter",
                  description="samples per trial: the draws of a trial come in blocks of this "
                              "many samples, in [1, 10000000]")
        v.fast_access(outputs={"X": "X", "Xdot": "Xdot", "F": "F", "T": "T", "Xddot": "_xddot",
                           "X_meas": "X_meas", "Xdot_meas": "Xdot_meas", "F_meas": "F_meas"},
                      inputs={"T": "T"})

    def fmi_shared_reals(self):
        """The input and outputs for the native FMI layer to serve in C (once the core exists);
        ``Xddot`` too where the kernels are compiled (the layer computes it with ``acc``).
        ``X_meas, Xdot_meas, F_meas`` are served from the cells they are bound to
        (:meth:`_bind_measured`), which ``doStep`` fills when a sensor model is on."""
        if self.core is None:
            return None
        k, buf, stale = self._kernels, self._buffer, (self._buffer, LAYOUT["stale"])
        if k.acc_address is None:
            return shared.declare(self, read=("X", "Xdot", "F", "T") + _MEASURED, write=("T",),
                                  invalidating=("T",), stale=stale)
        return shared.declare(self, read=("X", "Xdot", "F", "T", "Xddot") + _MEASURED, write=("T",),
                              invalidating=("T",), refreshed=("Xddot",),
                              refresh=(k.acc_address, buf), stale=stale, keep=k,
                              views={"Xddot": shared.SharedVector.of(buf, LAYOUT["qdd"], 3)})

    @property
    def _xddot(self):
        return self._acceleration()

    def log(self, msg, status=Status.ok, category=None, debug=None):
        super().log(log_text(self, msg), status, category)  # '%' for pythonfmu's binary

    def _acceleration(self):
        core = self.core
        if core is None:
            return self._Xddot
        return core.acceleration  # with the torque in the buffer (direct feedthrough)

    def exit_initialization_mode(self):
        try:
            robot = ScaraParameters(viscous_friction=tuple(self.viscous_friction),
                                    coulomb_friction=tuple(self.coulomb_friction),
                                    substeps=self.substeps, integrator=self.integrator,
                                    tolerance=self.tolerance, **self.params)
            env = EnvironmentParameters(**self.env)
            for i, value in enumerate(self.X0):
                if not math.isfinite(value):
                    raise ParameterError(f"X0[{i + 1}]", value, "a finite number")
            h = self.step_size
            if isinstance(h, bool) or not isinstance(h, (int, float)) or not (
                    h == 0.0 or 1e-6 <= h <= 1.0):
                raise ParameterError("step_size", h, "0 or in [1e-06, 1]")
            self._sample_period = float(h)
            sensors = self._sensor_model(h)
        except Exception as exc:  # noqa: BLE001 - an exception would reach pythonfmu's binary
            # (FMUs built without a C compiler: fmi2Fatal, the slave released twice, host
            # SIGSEGV); logged instead: the native layer answers fmi2Error (ERROR), every
            # doStep then fmi2Discard
            self.core = None
            self.init_error = str(exc)
            self.log(self.init_error, Status.error)
            return ERROR
        tau = self.T.tolist()   # the core starts the buffer afresh
        self.core = PlantCore(robot, env, self.X0, kernels=self._kernels, buffer=self._buffer)
        self.core.set_torque(tau)
        self.sensors = sensors
        self._bind_measured()
        self._measure()

    def _sensor_model(self, h):
        """The sensor models of this trial (``None`` when all are off)."""
        try:
            params = SensorParameters(
                joints=3, differentiate_position=self.sensor_differentiate_position,
                **{name: tuple(values) for name, values in self.sensor.items()})
            if params.active and h > 0.0:
                params.check_step_size(h)
        except SensorParameterError as exc:   # named as the FMU's parameter
            raise ParameterError(f"sensor_{exc.name}", exc.value, exc.allowed) from None
        if not params.active:
            return None
        for name, value, high in (("sensor_seed", self.sensor_seed, 2**31 - 1),
                                  ("sensor_trial", self.sensor_trial, 2**31 - 1),
                                  ("sensor_samples", self.sensor_samples, 10_000_000)):
            low = -1 if name == "sensor_trial" else (1 if name == "sensor_samples" else 0)
            if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
                raise ParameterError(name, value, f"an integer in [{low}, {high}]")
        if h == 0.0:
            raise ParameterError("step_size", h, "a sample period in [1e-06, 1] s when a sensor "
                                                 "model is on (its filters run on the sample grid)")
        trial = self.sensor_trial
        if trial < 0:
            key = (type(self).__module__, self.instance_name)
            trial = _INITIALISATIONS.get(key, 0)
            _INITIALISATIONS[key] = trial + 1
        return SensorModel(params, h, self.sensor_seed, trial, self.sensor_samples)

    def _bind_measured(self):
        """``X_meas, Xdot_meas, F_meas``: the cells of ``X, Xdot, F`` with the sensors off
        (the same values, bit for bit), cells of their own with a sensor model on."""
        if self.sensors is None:
            views = (self.X, self.Xdot, self.F)
        else:
            views = tuple(shared.SharedVector.of(self._measured, 3 * i, 3) for i in range(3))
        for name, view in zip(("X_meas", "Xdot_meas", "F_meas"), views):
            shared.bind(self, name, view)

    def _measure(self):
        """The sensors measure the state at the current sample."""
        sensors = self.sensors
        if sensors is not None:
            core = self.core
            self.X_meas, self.Xdot_meas, self.F_meas = sensors.measure(
                sensors.sample, core.q, core.qd, core.force)

    def do_step(self, current_time, step_size):
        core = self.core
        if core is None:
            self.log(f"doStep: the plant is not initialised: "
                     f"{getattr(self, 'init_error', None) or 'exitInitializationMode was not called'}",
                     Status.error)
            return False
        h = self._sample_period
        if step_size == h:
            samples = 1
        elif h == 0.0:
            samples, h = 1, step_size
        else:
            samples = samples_in_step(step_size, h)
            if samples is None:
                self.log(step_refusal(step_size, h), Status.error)
                return ERROR
        before = core.get_state() if samples > 1 else None
        sensors = self.sensors
        measured = None if sensors is None else (
            sensors.get_state(), self.X_meas.tolist(), self.Xdot_meas.tolist(), self.F_meas.tolist())
        try:
            for _ in range(samples):
                core.step(h)   # a failed step leaves the core's state as it was
                if sensors is not None:   # the sensors sample every step_size
                    self.X_meas, self.Xdot_meas, self.F_meas = sensors.measure(
                        sensors.sample, core.q, core.qd, core.force)
        except (ArithmeticError, ValueError) as exc:  # e.g. math domain error for T = 1e300
            if before is not None:
                core.set_state(before)   # the samples are not taken: the state stays at t
            if measured is not None:
                sensors.set_state(measured[0])
                self.X_meas, self.Xdot_meas, self.F_meas = measured[1:]
            tau = self.T.tolist()
            if not (isfinite(tau[0]) and isfinite(tau[1]) and isfinite(tau[2])):
                self.log(f"doStep at t = {current_time!r}: non-finite input T = {tau}",
                         Status.error)
            else:
                self.log(f"doStep at t = {current_time!r}: the input T = {tau} gives "
                         f"{type(exc).__name__}: {exc}; the plant stays at t (the step is "
                         f"discarded)", Status.error)
            return False
        return True

    # -- FMU state: canGetAndSetFMUstate, canSerializeFMUstate (JSON, see fmu_common.state) --
    def _get_fmu_state(self):
        """The variables' values, the core's state (``q, q̇``, held torque, outputs) and the
        sensors' (their filters, the sample, the trial of their draws)."""
        core = None if self.core is None else self.core.get_state()
        sensors = self.sensors
        return {"variables": variable_values(self), "core": core,
                "sensors": None if sensors is None or core is None else
                {"trial": sensors.trial, "state": sensors.get_state()}}

    def _set_fmu_state(self, state):
        return set_state_or_refuse(self, state)  # fmu_common.state: ERROR if unusable

    def _restore_state(self, state):
        values = state["variables"]
        restore_variables(self, values)
        if state["core"] is None:
            self.core = None
            self.X, self.Xdot, self.F = (vector(values, name) for name in ("X", "Xdot", "F"))
            self.X_meas, self.Xdot_meas, self.F_meas = (
                vector(values, name) for name in ("X_meas", "Xdot_meas", "F_meas"))
            return
        sensed = state.get("sensors")
        if self.core is None:  # a new instance: build the core from the restored parameters
            trial = self.sensor_trial
            if sensed is not None:
                self.sensor_trial = sensed["trial"]    # the trial of the state, not a new one
            try:
                self.exit_initialization_mode()
            finally:
                self.sensor_trial = trial
            if self.core is None:
                raise ValueError(self.init_error)
        self.core.set_state(state["core"])
        if self.sensors is not None:
            if sensed is None or sensed["trial"] != self.sensors.trial:
                self.sensors = SensorModel(self.sensors.params, self.sensors.step_size,
                                           self.sensors.seed, sensed["trial"] if sensed else 0,
                                           self.sensors.samples)
            if sensed is not None:
                self.sensors.set_state(sensed["state"])
            self.X_meas, self.Xdot_meas, self.F_meas = (
                vector(values, name) for name in ("X_meas", "Xdot_meas", "F_meas"))
