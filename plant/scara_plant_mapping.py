"""The plant FMU's FMI variables mapped onto the core -- written once, for FMI 2 and 3.

All math is in :mod:`scara_plant`; :class:`ScaraPlantMapping` only maps FMI variables onto
it. The slave classes are this mapping on an FMI framework: ``plant/ScaraPlant.py`` (FMI
2.0, pythonfmu) and ``plant/ScaraPlant_fmi3.py`` (FMI 3.0, pythonfmu3), each with its
version's adapter from :mod:`fmu_common` first (vectors as ``X[1..3]`` or as the array
``X``). The plant lives on the sample grid ``step_size`` like the controller: a ``doStep``
of ``k`` samples integrates ``k`` samples of ``step_size`` with the torque held (0: any
step, integrated as one sample of its own length).
"""
from __future__ import annotations

import math

from fmu_common import VariableTable, restore_variables, variable_values, vector
from fmu_common.protocol import (ERROR, DefaultExperiment, Status, log_text, samples_in_step,
                                 step_refusal)
from fmu_common.state import set_state_or_refuse
from scara_plant.parameters import EnvironmentParameters, ParameterError, ScaraParameters
from scara_plant.plant import ScaraPlant as PlantCore

_LENGTH = ("m", "rad", "rad")
_SPEED = ("m/s", "rad/s", "rad/s")
_ACCEL = ("m/s2", "rad/s2", "rad/s2")
_FORCE = ("N", "N.m", "N.m")


class ScaraPlantMapping:
    """FMI variables of the SCARA plant and its environment -> :mod:`scara_plant`."""

    author = "learning-impedance-control project"
    description = ("3-DOF SCARA robot (SEIKO TT3000 structure, dynamics (29)-(30)) with a "
                   "one-sided compliant plane on the z axis (6); joint space = task space")
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=3600.0 / 244.0,
                                           step_size=1.0 / 244.0)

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
        self.T = [0.0] * 3
        self.core = None
        self.X, self.Xdot, self.F = list(self.X0), [0.0] * 3, [0.0] * 3
        self._Xddot = [0.0] * 3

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
        v.fast_access(outputs={"X": "X", "Xdot": "Xdot", "F": "F", "T": "T", "Xddot": "_xddot"},
                      inputs={"T": "T"})

    @property
    def _xddot(self):
        return self._acceleration()

    def log(self, msg, status=Status.ok, category=None, debug=None):
        super().log(log_text(self, msg), status, category)  # '%' for pythonfmu's binary

    def _acceleration(self):
        core = self.core
        if core is None:
            return self._Xddot
        if core.tau != self.T:  # the input changed since the last step: direct feedthrough
            core.set_torque(self.T)
        return core.acceleration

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
        except Exception as exc:  # noqa: BLE001 - an exception would reach pythonfmu's binary
            # (FMUs built without a C compiler: fmi2Fatal, the slave released twice, host
            # SIGSEGV); logged instead: the native layer answers fmi2Error (ERROR), every
            # doStep then fmi2Discard
            self.core = None
            self.init_error = str(exc)
            self.log(self.init_error, Status.error)
            return ERROR
        self.core = PlantCore(robot, env, self.X0)
        self.core.set_torque(self.T)
        self._publish()

    def _publish(self):
        core = self.core
        self.X, self.Xdot, self.F = core.q, core.qd, core.force

    def do_step(self, current_time, step_size):
        core = self.core
        if core is None:
            self.log(f"doStep: the plant is not initialised: "
                     f"{getattr(self, 'init_error', None) or 'exitInitializationMode was not called'}",
                     Status.error)
            return False
        h = self._sample_period
        if h == 0.0:
            samples, h = 1, step_size
        else:
            samples = samples_in_step(step_size, h)
            if samples is None:
                self.log(step_refusal(step_size, h), Status.error)
                return ERROR
        tau = self.T
        if not (math.isfinite(tau[0]) and math.isfinite(tau[1]) and math.isfinite(tau[2])):
            self.log(f"doStep at t = {current_time!r}: non-finite input T = {tau}", Status.error)
            return False
        before = core.get_state() if samples > 1 else None
        q, qd, force = core.q, core.qd, core.force   # core.step replaces these lists
        try:
            if core.tau != tau:  # usually set already by the Xddot output (direct feedthrough)
                core.set_torque(tau)
            for _ in range(samples):
                core.step(h)
            problem = None if math.isfinite(sum(core.q) + sum(core.qd)) else "a non-finite state"
        except (ArithmeticError, ValueError) as exc:  # e.g. math domain error for T = 1e300
            problem = f"{type(exc).__name__}: {exc}"
        if problem is not None:
            if before is None:
                before = {"q": q, "qd": qd, "tau": core.tau, "force": force, "qdd": None}
            core.set_state(before)       # the sample is not taken: the state stays at t
            self.log(f"doStep at t = {current_time!r}: the input T = {tau} gives {problem}; "
                     f"the plant stays at t (the step is discarded)", Status.error)
            return False
        self._publish()
        return True

    # -- FMU state: canGetAndSetFMUstate, canSerializeFMUstate (JSON, see fmu_common.state) --
    def _get_fmu_state(self):
        """The variables' values and the core's state (``q, q̇``, held torque, outputs)."""
        core = None if self.core is None else self.core.get_state()
        return {"variables": variable_values(self), "core": core}

    def _set_fmu_state(self, state):
        return set_state_or_refuse(self, state)  # fmu_common.state: ERROR if unusable

    def _restore_state(self, state):
        values = state["variables"]
        restore_variables(self, values)
        if state["core"] is None:
            self.core = None
            self.X, self.Xdot, self.F = (vector(values, name) for name in ("X", "Xdot", "F"))
            return
        if self.core is None:  # a new instance: build the core from the restored parameters
            self.exit_initialization_mode()
            if self.core is None:
                raise ValueError(self.init_error)
        self.core.set_state(state["core"])
        self._publish()
