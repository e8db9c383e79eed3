"""pythonfmu slave of a URDF robot plant with a contact plane: FMI variables -> the core.

All math is in :mod:`robot_plant` (pinocchio); this class only maps FMI variables onto it.
The build (:func:`lic.build.robot_plant_source`) fixes the robot -- its URDF, bundled in
``resources/``, the end-effector frame and the task joints, hence the ``n`` task axes
``X = [p, φ, q_t]`` -- and writes it into ``resources/axes.json`` with the defaults of the
parameters. The plant lives on the sample grid ``step_size`` like the controller: a
``doStep`` of ``k`` samples integrates ``k`` samples with ``T`` held.

Statuses: a parameter out of range, or no pinocchio in the Python that runs the FMU, is
reported by ``fmi2ExitInitializationMode`` (fmi2Error, the message names the parameter or
the package to install); a step that would end where the task Jacobian is near-singular is
not taken (fmi2Discard with the condition number; the plant stays at ``t``); a non-finite
input ``T`` is refused (fmi2Discard). No output is ever NaN.
"""
import math
import os
import re

from pythonfmu import Fmi2Slave
from pythonfmu.enums import Fmi2Status
from pythonfmu.default_experiment import DefaultExperiment

from fmu_common import VariableTable, add_unit_definitions, restore_variables, variable_values, vector
from fmu_common.axes import AxisLayout, read_config
from fmu_common.protocol import ERROR, log_text, samples_in_step, step_refusal
from fmu_common.state import set_state_or_refuse
from fmu_common import hot_path
from robot_plant.parameters import UR5_START, ParameterError, PlaneParameters, RobotParameters

_UR5 = {  # without resources/axes.json (not built by lic build): example-robot-data's UR5
    "units": ["m"] * 3 + ["rad"] * 3, "names": ["x", "y", "z", "phi_x", "phi_y", "phi_z"],
    "urdf": "", "joints": [{"name": n, "unit": "rad"} for n in (
        "shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
        "wrist_2_joint", "wrist_3_joint")],
    "defaults": {"X0": [0.61, 0.11, 0.25, 0.0, 0.0, 0.0]}}
_PER_JOINT = {"viscous_friction": ("damping", "viscous friction b{i} of joint {axis}, >= 0"),
              "coulomb_friction": ("force", "Coulomb friction level F_c{i} of joint {axis}, >= 0"),
              "armature": ("inertia", "reflected rotor inertia of the drive of joint {axis}, "
                                      "added to the diagonal of M(q), >= 0"),
              "initial_configuration": ("position", "joint coordinate q{i}(0) of {axis} the robot "
                                                    "starts from (the inverse kinematics' seed)")}
_JOINT_UNITS = {"m": {"damping": "N.s/m", "force": "N", "inertia": "kg", "position": "m"},
                "rad": {"damping": "N.m.s/rad", "force": "N.m", "inertia": "kg.m2", "position": "rad"}}


class RobotPlant(Fmi2Slave):
    author = "learning-impedance-control project"
    description = ("URDF robot (pinocchio) in the task space X = [tool position, rotation "
                   "vector from the start orientation, task joints], driven by the task-space "
                   "force T (tau = J_X^T T held over the sample), with joint friction, gravity "
                   "and a one-sided compliant contact plane (6)")
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=3600.0 / 244.0,
                                           step_size=1.0 / 244.0)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        config = read_config(self.resources) or _UR5
        layout = AxisLayout(tuple(config["units"]), tuple(config["names"]))
        n = self.axes = layout.n
        joints = config["joints"]
        self._bundled = config["urdf"]
        robot = RobotParameters()
        d = {**{k: getattr(robot, k) for k in ("end_effector", "gravity", "coulomb_velocity",
                                               "substeps", "condition_bound", "rotation_bound")},
             "task_joints": list(robot.task_joints), "orientation_reference": None,
             "viscous_friction": list(robot.viscous_friction),
             "coulomb_friction": list(robot.coulomb_friction), "armature": list(robot.armature),
             "initial_configuration": list(UR5_START), **config["defaults"]}
        self.urdf = ""
        self.end_effector = d["end_effector"]
        self.task_joints = ",".join(d["task_joints"])
        self.params = {k: float(d[k]) for k in ("gravity", "coulomb_velocity", "condition_bound",
                                                 "rotation_bound")}
        self.substeps = int(d["substeps"])
        for name in _PER_JOINT:
            setattr(self, name, [float(v) for v in d[name]])
        self.orientation_at_start = d["orientation_reference"] is None
        self.orientation_reference = list(d["orientation_reference"] or (0.0, 0.0, 0.0))
        plane = PlaneParameters()
        self.env = {"contact_height": plane.height, "contact_stiffness": plane.stiffness,
                    "contact_damping": plane.damping}
        self.contact_normal = list(plane.normal)
        self.X0 = [float(v) for v in d["X0"]]
        self.step_size = type(self).default_experiment.step_size
        self.T = [0.0] * n
        self.core = None
        self.X, self.Xdot, self.F = list(self.X0), [0.0] * n, [0.0] * n
        self._Xddot = [0.0] * n

        v = VariableTable(self, layout.names)
        self._variables = v
        v.real_vector("T", lambda: self.T, causality="input", units=layout.of("force"),
                      description="task-space force/torque T{i} on {axis}; the joints get "
                                  "tau = J_X(q_j)^T T, held over the step")
        v.real_vector("X", lambda: self.X, causality="output", units=layout.of("position"),
                      description="task-space position X{i}: {axis}")
        v.real_vector("Xdot", lambda: self.Xdot, causality="output", units=layout.of("velocity"),
                      description="task-space velocity dX{i}/dt = (J_X dq/dt){i}: {axis}")
        v.real_vector("Xddot", self._acceleration, causality="output",
                      units=layout.of("acceleration"),
                      description="task-space acceleration d2X{i}/dt2 of {axis} with the current "
                                  "input T (direct feedthrough)")
        v.real_vector("F", lambda: self.F, causality="output", units=layout.of("force"),
                      description="task-space contact force F{i} of the plane (6) on {axis}")
        v.string("urdf", lambda: self.urdf, self._setter("urdf"), causality="parameter",
                 description="URDF file of the robot; empty: the one bundled in the FMU"
                             + (f" ({self._bundled})" if self._bundled else
                                " (example-robot-data's UR5)")
                             + "; another must have the same joints")
        v.string("end_effector", lambda: self.end_effector, self._setter("end_effector"),
                 causality="parameter",
                 description="frame of the URDF whose origin is the tool (contact) point and "
                             "whose orientation is the task's")
        v.string("task_joints", lambda: self.task_joints, self._setter("task_joints"),
                 causality="parameter",
                 description="comma-separated joints whose coordinates follow the 6 pose "
                             "coordinates in X (a robot with more than 6 joints)")
        for name, unit, desc in (
                ("gravity", "m/s2", "gravitational acceleration along the world's -z, in [0, 100]; "
                                    "not compensated"),
                ("coulomb_velocity", "rad/s", "velocity scale v_c of the smooth Coulomb friction "
                                              "F_c tanh(dq/dt / v_c), > 0"),
                ("condition_bound", None, "largest condition number of J_X accepted at a "
                                          "communication point, > 1; beyond it the step is refused"),
                ("rotation_bound", "rad", "largest rotation |phi| from the reference orientation "
                                          "accepted, in (0, 3.1]")):
            v.real(name, (lambda n=name: self.params[n]),
                   (lambda value, n=name: self.params.__setitem__(n, value)),
                   causality="parameter", unit=unit, description=desc)
        v.integer("substeps", lambda: self.substeps, self._setter("substeps"), causality="parameter",
                  description="RK4 sub-steps per sample, in [1, 10000]")
        v.axes = tuple(j["name"] for j in joints)
        for name, (quantity, desc) in _PER_JOINT.items():
            v.real_vector(name, (lambda n=name: getattr(self, n)), causality="parameter",
                          units=tuple(_JOINT_UNITS[j["unit"]][quantity] for j in joints),
                          description=desc)
        v.axes = ("x", "y", "z")
        v.boolean("orientation_at_start", lambda: self.orientation_at_start,
                  self._setter("orientation_at_start"), causality="parameter",
                  description="the reference orientation R_0 of phi is the end effector's at "
                              "initial_configuration (true) or orientation_reference (false)")
        v.real_vector("orientation_reference", lambda: self.orientation_reference,
                      causality="parameter", units=("rad",) * 3,
                      description="R_0 as a rotation vector in the world frame, {axis} "
                                  "component (used when orientation_at_start = false)")
        v.real_vector("environment.contact_normal", lambda: self.contact_normal,
                      causality="parameter", units=(None,) * 3,
                      description="normal n of the plane {{n . x = contact_height}} in the world, "
                                  "{axis} component (not zero; normalised)")
        v.axes = layout.names
        for name, unit, desc in (
                ("contact_height", "m", "offset X_s of the undeformed plane along the normal: "
                                        "contact while n . p < X_s"),
                ("contact_stiffness", "N/m", "environment stiffness K_s of (6), in [0, 1e9] (0: no plane)"),
                ("contact_damping", "N.s/m", "damping of the plane while in contact, in [0, 1e7]")):
            v.real(f"environment.{name}", (lambda n=name: self.env[n]),
                   (lambda value, n=name: self.env.__setitem__(n, value)),
                   causality="parameter", unit=unit, description=desc)
        v.real_vector("X0", lambda: self.X0, causality="parameter", units=layout.of("position"),
                      description="initial task-space position X{i}(0) of {axis}; the robot "
                                  "starts there at rest (inverse kinematics)")
        v.real("step_size", lambda: self.step_size, self._setter("step_size"),
               causality="parameter", unit="s",
               description="sample period h: a doStep of k h integrates k samples of h with T held "
                           "(k a whole number); in [1e-06, 1]")
        self._real_read, self._real_write = hot_path.vector_index(
            self, outputs={"X": "X", "Xdot": "Xdot", "F": "F", "T": "T", "Xddot": "_xddot"},
            inputs={"T": "T"})

    # the step's getReal/setReal without pythonfmu's per-variable dispatch (same values)
    get_real = hot_path.get_real
    set_real = hot_path.set_real

    @property
    def _xddot(self):
        return self._acceleration()

    def _setter(self, name):
        return lambda value: setattr(self, name, value)

    def log(self, msg, status=Fmi2Status.ok, category=None, debug=None):
        super().log(log_text(self, msg), status, category)  # '%' for pythonfmu's binary

    def to_xml(self, model_options=dict()):
        return add_unit_definitions(super().to_xml(model_options), self._variables.units)

    def _acceleration(self):
        core = self.core
        if core is None:
            return self._Xddot
        if core.T != self.T:  # the input changed since the last step: direct feedthrough
            try:
                core.set_torque(self.T)
            except ValueError:  # a non-finite T: refused by doStep; Ẍ stays that of the last T
                pass
        return core.acceleration

    # -- FMI ------------------------------------------------------------------------------
    def _robot(self) -> RobotParameters:
        """The parameters as the core's (raises its ParameterError)."""
        urdf = self.urdf
        if not isinstance(urdf, str):
            raise ParameterError("urdf", urdf, "a path (text); empty: the bundled URDF")
        if not urdf and self._bundled:
            urdf = os.path.join(str(self.resources), self._bundled)
        joints = [j.strip() for j in str(self.task_joints).split(",") if j.strip()]
        return RobotParameters(
            urdf=urdf, end_effector=self.end_effector, task_joints=tuple(joints),
            viscous_friction=tuple(self.viscous_friction),
            coulomb_friction=tuple(self.coulomb_friction), armature=tuple(self.armature),
            initial_configuration=tuple(self.initial_configuration),
            orientation_reference=None if self.orientation_at_start else
            tuple(self.orientation_reference), substeps=self.substeps, **self.params)

    def exit_initialization_mode(self):
        from robot_plant.model import RobotDependencyError
        from robot_plant.task_space import SingularityError

        try:
            robot = self._robot()
            plane = PlaneParameters(tuple(self.contact_normal), self.env["contact_height"],
                                    self.env["contact_stiffness"], self.env["contact_damping"])
            for i, value in enumerate(self.X0):
                if not math.isfinite(value):
                    raise ParameterError(f"X0[{i + 1}]", value, "a finite number")
            h = self.step_size
            if isinstance(h, bool) or not isinstance(h, (int, float)) or not 1e-6 <= h <= 1.0:
                raise ParameterError("step_size", h, "a number of seconds in [1e-06, 1]")
            from robot_plant.plant import RobotPlant as PlantCore
            core = PlantCore(robot, plane, self.X0)
            if core.n != self.axes:
                raise ParameterError("urdf", robot.urdf, f"a robot with {self.axes} task axes, as "
                                     f"this FMU was built for (this one has {core.n})")
        except (ParameterError, RobotDependencyError, SingularityError, ValueError, OSError) as exc:
            self.core = None
            self.init_error = _fmu_names(str(exc))
            self.log(self.init_error, Fmi2Status.error)
            return ERROR
        except Exception as exc:  # noqa: BLE001 - an exception would reach the FMI layer
            self.core = None
            self.init_error = f"{type(exc).__name__}: {exc}"
            self.log(self.init_error, Fmi2Status.error)
            return ERROR
        self.init_error = None
        self._sample_period = float(h)
        self.core = core
        core.set_torque(self.T if all(math.isfinite(t) for t in self.T) else [0.0] * self.axes)
        self._publish()

    def _publish(self):
        core = self.core
        self.X, self.Xdot, self.F = core.X, core.Xdot, core.force

    def do_step(self, current_time, step_size):
        from robot_plant.task_space import SingularityError

        core = self.core
        if core is None:
            self.log(f"doStep: the plant is not initialised: "
                     f"{getattr(self, 'init_error', None) or 'exitInitializationMode was not called'}",
                     Fmi2Status.error)
            return False
        h = self._sample_period
        samples = samples_in_step(step_size, h)
        if samples is None:
            self.log(step_refusal(step_size, h), Fmi2Status.error)
            return ERROR
        tau = self.T
        if not math.isfinite(sum(tau)):
            self.log(f"doStep at t = {current_time!r}: non-finite input T = {tau}", Fmi2Status.error)
            return False
        before = core.get_state() if samples > 1 else None
        try:
            if core.T != tau:  # usually set already by the Xddot output (direct feedthrough)
                core.set_torque(tau)
            for _ in range(samples):
                core.step(h)
        except SingularityError as exc:
            if before is not None:
                core.set_state(before)      # the doStep is not taken: the state stays at t
            self.log(f"doStep at t = {current_time!r}: {_fmu_names(str(exc))}; the plant stays "
                     f"at t (the step is discarded)", Fmi2Status.error)
            return False
        except ParameterError as exc:       # substeps too few for the fastest mode
            self.log(f"doStep at t = {current_time!r}: {_fmu_names(str(exc))}", Fmi2Status.error)
            return ERROR
        except (ArithmeticError, ValueError) as exc:
            if before is not None:
                core.set_state(before)
            self.log(f"doStep at t = {current_time!r}: the input T = {tau} gives "
                     f"{type(exc).__name__}: {exc}; the plant stays at t", Fmi2Status.error)
            return False
        self._publish()
        return True

    # -- FMU state: canGetAndSetFMUstate, canSerializeFMUstate (JSON, see fmu_common.state) --
    def _get_fmu_state(self):
        """The variables' values and the core's state (``q, q̇``, applied ``T`` and ``τ``)."""
        core = None if self.core is None else self.core.get_state()
        return {"variables": variable_values(self), "core": core}

    def _set_fmu_state(self, state):
        return set_state_or_refuse(self, state)  # fmu_common.state: ERROR if unusable

    def _restore_state(self, state):
        values = state["variables"]
        restore_variables(self, values)
        if state["core"] is None:
            self.core = None
            self.X, self.Xdot, self.F = (vector(values, name, self.axes) for name in ("X", "Xdot", "F"))
            return
        if self.core is None:  # a new instance: build the core from the restored parameters
            if self.exit_initialization_mode() is ERROR or self.core is None:
                raise ValueError(self.init_error)
        self.core.set_state(state["core"])
        self._publish()


def _fmu_names(message: str) -> str:
    """The core's messages name the scenario keys (``robot.substeps``); the FMU's parameters
    are named without the section ``robot.``."""
    return re.sub(r"\brobot\.(?=[a-z_])", "", message)
