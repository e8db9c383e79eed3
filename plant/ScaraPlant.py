"""pythonfmu slave of the SCARA plant and its environment: FMI variables -> the core.

All math is in :mod:`scara_plant`; this class only maps FMI variables onto it.
"""
import math

from pythonfmu import Fmi2Slave
from pythonfmu.enums import Fmi2Status
from pythonfmu.default_experiment import DefaultExperiment

from fmu_common import VariableTable, add_unit_definitions, restore_variables, variable_values, vector
from fmu_common.state import set_state_or_refuse
from scara_plant.parameters import EnvironmentParameters, ParameterError, ScaraParameters
from scara_plant.plant import ScaraPlant as PlantCore
from fmu_common import hot_path, loader_status

_LENGTH = ("m", "rad", "rad")
_SPEED = ("m/s", "rad/s", "rad/s")
_ACCEL = ("m/s2", "rad/s2", "rad/s2")
_FORCE = ("N", "N.m", "N.m")


class ScaraPlant(Fmi2Slave):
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
        self.env = {"contact_stiffness": env.contact_stiffness,
                    "contact_height": env.contact_height,
                    "contact_damping": env.contact_damping}
        self.X0 = [0.0, 2.017, 1.885]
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
                  causality="parameter", description="fixed RK4 sub-steps per communication step, in [1, 10000]")
        for name, unit, desc in (
                ("contact_stiffness", "N/m", "environment stiffness K_s of (6), in [0, 1e9] (0: no plane)"),
                ("contact_height", "m", "height X_s of the undeformed plane: contact while z1 < X_s"),
                ("contact_damping", "N.s/m", "damping of the plane while in contact, >= 0")):
            v.real(f"environment.{name}", (lambda n=name: self.env[n]),
                   (lambda value, n=name: self.env.__setitem__(n, value)),
                   causality="parameter", unit=unit, description=desc)
        v.real_vector("X0", lambda: self.X0, causality="parameter", units=_LENGTH,
                      description="initial position X{i}(0) of {axis}; the robot starts at rest")
        self._real_read, self._real_write = hot_path.vector_index(
            self, outputs={"X": "X", "Xdot": "Xdot", "F": "F", "T": "T", "Xddot": "_xddot"},
            inputs={"T": "T"})

    # the step's getReal/setReal without pythonfmu's per-variable dispatch (same values)
    get_real = hot_path.get_real
    set_real = hot_path.set_real

    @property
    def _xddot(self):
        return self._acceleration()

    def log(self, msg, status=Fmi2Status.ok, category=None, debug=None):
        # the FMI logger takes the message as a printf format (pythonfmu passes it on as
        # one, and so does fmpy's logger proxy): a '%' in it (a file name, say) would make
        # the host read arguments that are not there (SIGSEGV). Escape it.
        super().log(str(msg).replace("%", "%%"), status, category)

    def to_xml(self, model_options=dict()):
        return add_unit_definitions(super().to_xml(model_options), self._variables.units)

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
                                    substeps=self.substeps, **self.params)
            env = EnvironmentParameters(**self.env)
            for i, value in enumerate(self.X0):
                if not math.isfinite(value):
                    raise ParameterError(f"X0[{i + 1}]", value, "a finite number")
        except Exception as exc:  # noqa: BLE001 - never let an exception reach pythonfmu 0.7:
            # it answers fmi2Fatal and releases the slave's references twice (host SIGSEGV);
            # the error is logged and every doStep returns fmi2Discard
            self.core = None
            self.init_error = str(exc)
            self.log(self.init_error, Fmi2Status.error)
            if not getattr(self, "_restoring_state", False):
                loader_status.initialization_failed(self)  # -> fmi2Error (fmu_common.loader_status)
            return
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
                     Fmi2Status.error)
            return False
        tau = self.T
        if not (math.isfinite(tau[0]) and math.isfinite(tau[1]) and math.isfinite(tau[2])):
            self.log(f"doStep at t = {current_time!r}: non-finite input T = {tau}", Fmi2Status.error)
            return False
        if core.tau != tau:  # usually set already by the Xddot output (direct feedthrough)
            core.set_torque(tau)
        core.step(step_size)
        self._publish()
        return True

    # -- FMU state: canGetAndSetFMUstate, canSerializeFMUstate (JSON, see fmu_common.state) --
    def _get_fmu_state(self):
        """The variables' values and the core's state (``q, q̇``, held torque, outputs)."""
        core = None if self.core is None else self.core.get_state()
        return {"variables": variable_values(self), "core": core}

    def _set_fmu_state(self, state):
        set_state_or_refuse(self, state)  # fmu_common.state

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
