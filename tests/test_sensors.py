"""The sensors where a real robot's are: the scenario's [sensors] section, the plant FMU's
measured outputs through fmpy (every sample of a long step, its FMU state, its own trial
count, its refusals), the three impedance errors of summary.json, and what a memory learned
with other gains or another Q-filter meets (refused, or accepted with --force)."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave

from lic.cli import main
from lic.experiment import run_scenario
from lic.master import _log_router, plant_parameters
from lic.scenario import default_scenario, load_scenario
from lic.ssp import connections
from lic_controller.parameters import ParameterError
from sensor_models import SensorModel, encoder_resolution

H = 1.0 / 244.0
SENSORS = {"position_resolution": [1.044e-5, 0.0, 0.0],
           "encoder_pulses_per_revolution": [0.0, 600.0, 800.0],
           "encoder_gear_ratio": [1.0, 50.0, 50.0], "differentiate_position": True,
           "velocity_cutoff": 20.0, "force_bias": 0.5, "force_noise_std": 0.2,
           "force_cutoff": 50.0}
NOISE = {"position_std": 1e-5, "velocity_std": 2e-3, "force_std": 0.5}


def test_the_sensors_section_maps_onto_the_sensor_models():
    s = load_scenario("examples/paper-hardware.toml")
    p = s.sensors
    assert p.position_resolution == (1.044e-5, encoder_resolution(600, 4, 50.0),
                                     encoder_resolution(800, 4, 50.0))
    assert p.position_resolution[1] == pytest.approx(2 * math.pi / 120000)
    assert p.differentiate_position and p.velocity_cutoff == (20.0, 20.0, 20.0)
    # a number for a force key is the force sensor's: the channels it reads (f1, (34))
    assert p.force_bias == (0.5, 0.0, 0.0) and p.force_cutoff == (50.0, 0.0, 0.0)
    assert s.gains.q_cutoff.tolist() == [0.5, 0.5, 0.5] and s.gains.q_order == 1
    # the paper's default: every sensor model off, Q off -- the law and the signals of before
    d = default_scenario()
    assert not d.sensors.active and not d.gains.filters_update
    assert default_scenario().with_overrides({"noise": NOISE}).sensors.position_std == (1e-5,) * 3


@pytest.mark.parametrize("override, name, allowed", [
    ({"sensors": {"velocity_cutoff": 130.0}}, "sensors.velocity_cutoff", "(0, 122)"),
    ({"sensors": {"force_cutoff": [200.0, 0.0, 0.0]}}, "sensors.force_cutoff", "below 1/(2h)"),
    ({"sensors": {"encoder_pulses_per_revolution": [600.0, 0.0, 0.0]}},
     "sensors.encoder_pulses_per_revolution", "prismatic joint 1"),
    ({"sensors": {"encoder_quadrature": 3}}, "sensors.encoder_quadrature", "1, 2 or 4"),
    ({"sensors": {"encoder_pulses_per_revolution": 600.0, "encoder_gear_ratio": 0.0,
                  "position_resolution": [1e-5, 0.0, 0.0]}},
     "sensors.encoder_pulses_per_revolution", "prismatic"),
    ({"sensors": {"force_noise_std": -0.1}}, "sensors.force_noise_std", "[0, 1000]"),
    ({"sensors": {"force_measured": [1, 0, 0]}}, "sensors.force_measured", "true/false"),
    ({"sensors": {"differentiate_position": "yes"}}, "sensors.differentiate_position", "true or false"),
    ({"sensors": {"position_resolution": 2.0}}, "sensors.position_resolution", "[0, 1]"),
    ({"controller": {"q_cutoff": [0.0, 150.0, 0.0]}}, "controller.q_cutoff", "(0, 122)"),
    ({"controller": {"q_order": 0}}, "controller.q_order", "[1, 8]"),
    ({"noise": NOISE, "trial": {"seed": 2**40}}, "trial.seed", "[0, 2147483647]"),
])
def test_bad_sensor_and_q_keys_are_named_with_their_range(override, name, allowed):
    with pytest.raises(ParameterError) as info:
        default_scenario().with_overrides(override)
    assert info.value.name == name and allowed in info.value.allowed, str(info.value)


def test_lic_run_refuses_a_bad_sensors_file_in_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[sensors]\nvelocity_cutoff = 500.0\n")
    assert main(["run", "--config", str(bad), "--engine", "in-process",
                 "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "sensors.velocity_cutoff" in err and "Traceback" not in err and err.count("\n") == 1


# -- the plant FMU's sensors, through fmpy --------------------------------------------------
class _Plant:
    def __init__(self, fmus, name):
        path = str(fmus["plant"])
        self.md = read_model_description(path)
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.types = {v.name: v.type for v in self.md.modelVariables}
        self.s = FMU2Slave(guid=self.md.guid, unzipDirectory=extract(path),
                           modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        # fmpy's logger proxy calls the Python logger registered last in the process (the
        # master's router, once any co-simulation ran): route this instance's messages there
        router = _log_router()
        self.messages = router.sinks[name] = []
        self.s.instantiate(callbacks=router.callbacks)
        self.started = False

    def start(self, params: dict):
        if self.started:
            self.s.reset()
        self.started = True
        self.s.setupExperiment(startTime=0.0)
        for name, value in params.items():
            setter = {"Real": self.s.setReal, "Integer": self.s.setInteger,
                      "Boolean": self.s.setBoolean, "String": self.s.setString}[self.types[name]]
            setter([self.vr[name]], [value])
        self.s.enterInitializationMode()
        self.s.exitInitializationMode()

    def get(self, *names):
        return self.s.getReal([self.vr[f"{n}[{i}]"] for n in names for i in (1, 2, 3)])

    def drive(self, j):
        self.s.setReal([self.vr[f"T[{i}]"] for i in (1, 2, 3)],
                       [39.24 - 30.0 * math.sin(2.0 * j * H), 0.3 * math.sin(3.0 * j * H), -0.1])

    def close(self):
        self.s.terminate()
        self.s.freeInstance()


def _scenario():
    return default_scenario().with_overrides({"sensors": SENSORS, "noise": NOISE,
                                              "environment": {"contact_height": -0.005}})


def test_sensors_off_the_measured_outputs_are_the_true_ones(fmus):
    p = _Plant(fmus, "sensors-off")
    try:
        p.start(plant_parameters(default_scenario(), -0.005, 0))
        for j in range(200):
            assert p.get("X_meas", "Xdot_meas", "F_meas") == p.get("X", "Xdot", "F")
            p.drive(j)
            p.s.doStep(currentCommunicationPoint=j * H, communicationStepSize=H)
    finally:
        p.close()


def test_the_plant_fmu_measures_what_the_sensor_chain_gives_at_every_sample(fmus):
    """One doStep of 4 samples measures every sample (the filters run at h): its outputs are
    those of 4 single steps, and both are the sensor chain of the FMU's own true outputs."""
    scenario = _scenario()
    single, multi = _Plant(fmus, "meas-single"), _Plant(fmus, "meas-multi")
    try:
        for p in (single, multi):
            p.start(plant_parameters(scenario, -0.005, 3))
        model = SensorModel(scenario.sensors, H, scenario.seed, 3, scenario.grid.samples)
        forces = []
        for j in range(400):
            x, v, f = (list(single.get(n)) for n in ("X", "Xdot", "F"))
            forces.append(f[0])
            assert list(single.get("X_meas", "Xdot_meas", "F_meas")) == sum(model.measure(j, x, v, f), [])
            if j % 4 == 0:
                assert single.get("X_meas", "Xdot_meas", "F_meas") == multi.get("X_meas", "Xdot_meas", "F_meas")
                multi.drive(j)
                multi.s.doStep(currentCommunicationPoint=j * H, communicationStepSize=4 * H)
            single.drive(j - j % 4)
            single.s.doStep(currentCommunicationPoint=j * H, communicationStepSize=H)
        assert max(forces) > 1.0                          # the force sensor had a force to read
    finally:
        single.close()
        multi.close()


def test_the_plant_fmu_state_holds_its_sensors(fmus):
    scenario = _scenario()
    p = _Plant(fmus, "meas-state")
    try:
        p.start(plant_parameters(scenario, -0.005, 1))
        for j in range(150):
            p.drive(j)
            p.s.doStep(currentCommunicationPoint=j * H, communicationStepSize=H)
        state = p.s.getFMUstate()
        blob = p.s.serializeFMUstate(state)

        def rest():
            out = []
            for j in range(150, 300):
                p.drive(j)
                p.s.doStep(currentCommunicationPoint=j * H, communicationStepSize=H)
                out.append(p.get("X_meas", "Xdot_meas", "F_meas"))
            return out
        first = rest()
        p.s.setFMUstate(state)
        assert rest() == first
        doc = json.loads(bytes(blob).decode("utf-8"))
        assert doc["sensors"]["trial"] == 1 and doc["sensors"]["state"]["sample"] == 151
        p.s.freeFMUstate(state)
    finally:
        p.close()
    other = _Plant(fmus, "meas-state-new")     # a new instance, not initialised
    try:
        restored = other.s.deSerializeFMUstate(blob)
        other.s.setFMUstate(restored)
        other.s.freeFMUstate(restored)
        p = other
        assert rest() == first
    finally:
        other.close()


def test_a_host_that_resets_the_plant_gets_every_trial_its_own_draws(fmus):
    """sensor_trial = -1 (the SSP's value): the plant numbers the trials of its instance."""
    scenario = default_scenario().with_overrides({"noise": NOISE})
    params = plant_parameters(scenario, -0.02)                 # trial -1
    assert params["sensor_trial"] == -1
    p = _Plant(fmus, "meas-count")
    try:
        for k in range(3):
            p.start(params)
            x, v, f = (list(p.get(n)) for n in ("X", "Xdot", "F"))
            expected = SensorModel(scenario.sensors, H, 0, k, 3600).measure(0, x, v, f)
            assert list(p.get("X_meas", "Xdot_meas", "F_meas")) == sum(expected, [])
    finally:
        p.close()


@pytest.mark.parametrize("name, value, text", [
    ("sensor_velocity_cutoff[2]", 200.0, "sensor_velocity_cutoff"),
    ("sensor_force_noise_std[1]", -1.0, "sensor_force_noise_std"),
    ("sensor_seed", -5, "sensor_seed"),
])
def test_the_plant_fmu_refuses_bad_sensor_parameters_by_name(fmus, name, value, text):
    p = _Plant(fmus, f"meas-bad-{text}")
    params = plant_parameters(_scenario(), -0.02, 0)
    params[name] = value
    try:
        with pytest.raises(FMICallException, match="fmi2ExitInitializationMode"):
            p.start(params)
        logged = "\n".join(p.messages)
        assert f"parameter '{text}'" in logged and "allowed" in logged, logged
    finally:
        p.close()


def test_the_ssp_connects_the_measured_outputs():
    assert (("plant", "X_meas[2]", "controller", "X[2]") in connections()
            and ("plant", "F_meas[1]", "controller", "F[1]") in connections())
    assert not [c for c in connections() if c[1] in ("X[1]", "Xdot[1]", "F[1]") and c[0] == "plant"]


# -- summary.json: the three impedance errors ----------------------------------------------
def test_summary_has_the_true_the_over_the_hold_and_the_measured_error():
    off = run_scenario(default_scenario().with_overrides({"trial": {"samples": 600}}),
                       trials=2, engine="in-process")
    on = run_scenario(_scenario().with_overrides({"trial": {"samples": 600}}), trials=2,
                      engine="in-process")
    for m in off.metrics:     # no sensor model: what the controller got is the true signals
        assert m["rms_impedance_error_measured"] == m["rms_impedance_error_over_hold"]
        assert m["rms_impedance_error"] != m["rms_impedance_error_over_hold"]
    for m in on.metrics:
        assert m["rms_impedance_error_measured"] != m["rms_impedance_error_over_hold"]
        assert len(m["rms_impedance_error_measured"]) == 3


# -- a memory learned with other gains -----------------------------------------------------
def test_lic_run_refuses_a_memory_of_another_q_unless_forced(tmp_path, capsys):
    memory = str(tmp_path / "memory.json")
    base = tmp_path / "q.toml"
    base.write_text("[trial]\nsamples = 300\ntrials = 1\n[controller]\nq_cutoff = 5.0\n")
    other = tmp_path / "other.toml"
    other.write_text("[trial]\nsamples = 300\ntrials = 1\n[controller]\nq_cutoff = 2.0\n")
    common = ["--engine", "in-process", "--memory-file", memory, "--no-progress"]
    assert main(["run", "--config", str(base), "--out", str(tmp_path / "a"), *common]) == 0
    capsys.readouterr()
    assert main(["run", "--config", str(other), "--out", str(tmp_path / "b"), *common]) == 2
    err = capsys.readouterr().err
    assert "q_cutoff: the memory file records [5.0, 5.0, 5.0], the run [2.0, 2.0, 2.0]" in err and "--force" in err
    assert main(["run", "--config", str(other), "--out", str(tmp_path / "c"), *common, "--force"]) == 0
    assert "warning" in capsys.readouterr().err


def test_the_controller_fmu_refuses_another_q_unless_accept_other_gains(fmus, tmp_path):
    from lic.master import CoSimulation, CoSimulationError
    from lic_controller.memory import default_store

    memory = str(tmp_path / "memory.json")
    s = default_scenario().with_overrides({"trial": {"samples": 300},
                                           "controller": {"q_cutoff": 5.0}})
    other = s.with_overrides({"controller": {"q_cutoff": 2.0, "q_order": 3}})
    for name, scenario, accept in (("gains-a", s, False), ("gains-b", other, False),
                                   ("gains-c", other, True)):
        default_store.forget(name)
        with CoSimulation(fmus["controller"], fmus["plant"], controller_name=name,
                          memory_file=memory, accept_other_gains=accept) as cosim:
            if name == "gains-b":
                with pytest.raises(CoSimulationError) as info:
                    cosim.run_trial(scenario, 0, -0.02)
                text = str(info.value)
                assert "q_cutoff: the profile records [5.0, 5.0, 5.0], this controller [2.0, 2.0, 2.0]" in text
                assert "q_order: the profile records 2, this controller 3" in text and "accept_other_gains" in text
            else:
                rec = cosim.run_trial(scenario, 0, -0.02)
                assert rec.completed
                if accept:
                    assert any("learned with other gains" in m for m in cosim.logger.messages)
        default_store.forget(name)
    doc = json.load(open(memory))
    assert doc["gains"]["q_cutoff"] == [2.0, 2.0, 2.0] and doc["trials"] == 2
