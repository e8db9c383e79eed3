"""Scenarios of N task axes and of a URDF robot plant: the sections and keys, their defaults
and validation (every bad value named with what is allowed), and the SCARA's waypoints.

Reading a robot scenario needs no pinocchio (robot_plant.parameters); running one does.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from lic.scenario import (DEFAULT_ROBOT_SCENARIO, PARAMETER_ERRORS, ScenarioError, default_scenario,
                          load_scenario, scenario_from_dict)

ROOT = Path(__file__).resolve().parents[1]
ROBOT = {"plant": {"kind": "robot"}}


def test_the_example_file_is_the_robot_default():
    example = load_scenario(str(ROOT / "examples" / "ur5-plane.toml"))
    default = scenario_from_dict(ROBOT)
    assert example.units == default.units
    assert example.with_overrides({"controller": {"units": []}}).data == default.data
    assert example.plant == "robot" and example.n == 6
    assert example.units == ("m", "m", "m", "rad", "rad", "rad")
    assert example.axis_names == ("x", "y", "z", "phi_x", "phi_y", "phi_z")
    assert example.axis_labels[3:] == ("φx", "φy", "φz")
    assert example.trajectory.initial_position() == [0.61, 0.11, 0.25, 0.0, 0.0, 0.0]
    assert example.environment.normal == (0.0, 0.0, 1.0) and example.contact_height == 0.23
    assert example.robot.orientation_reference is None          # [] in the file
    assert example.contact_axes == (0, 1, 2)


def test_the_scara_default_keeps_its_values_and_gains_the_new_keys():
    s = default_scenario()
    assert s.plant == "scara" and s.units == ("m", "rad", "rad") and s.n == 3
    assert s.data["plant"] == {"kind": "scara"} and s.data["trajectory"]["kind"] == "paper"
    assert s.data["controller"]["axes"] == 3 and s.data["controller"]["units"] == []
    assert s.contact_axes == (0,)


def test_the_scara_reference_as_waypoints_is_the_same_reference():
    paper = default_scenario()
    waypoints = paper.with_overrides({"trajectory": {"kind": "waypoints"}})
    assert set(waypoints.data["trajectory"]) == {"kind", "waypoints"}
    times = paper.grid.times()
    for a, b in zip(paper.trajectory.sample(times), waypoints.trajectory.sample(times)):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("override, key, allowed", [
    ({"controller": {"axes": 6}}, "controller.axes", "3 for the SCARA"),
    ({**ROBOT, "controller": {"axes": 7}}, "controller.axes", "task joints"),
    ({**ROBOT, "controller": {"units": ["m", "m", "m", "rad", "rad"]}}, "controller.units", "6 units"),
    ({**ROBOT, "controller": {"units": ["m", "m", "rad", "rad", "rad", "rad"]}}, "controller.units",
     "the plant's task space"),
    ({**ROBOT, "controller": {"k1": [1.0, 2.0, 3.0]}}, "controller.k1", "6 numbers"),
    ({**ROBOT, "controller": {"beta": 2.5}}, "controller.beta", "(0, 2)"),
    ({**ROBOT, "trajectory": {"kind": "paper"}}, "trajectory.kind", "waypoints"),
    ({**ROBOT, "trajectory": {"waypoints": [[[0.0, 0.0]]] * 5}}, "trajectory.waypoints", "6 lists"),
    ({**ROBOT, "trajectory": {"waypoints": [[[0.0, 0.0], [0.0, 1.0]]] * 6}},
     "trajectory.waypoints[1].times[2]", "strictly increasing"),
    ({**ROBOT, "robot": {"viscous_friction": -1.0}}, "robot.viscous_friction", "[0, 1e+06]"),
    ({**ROBOT, "robot": {"substeps": 0}}, "robot.substeps", "[1, 10000]"),
    ({**ROBOT, "robot": {"orientation_reference": [0.0, 0.0]}}, "robot.orientation_reference",
     "3 numbers"),
    ({**ROBOT, "robot": {"task_joints": "elbow"}}, "robot.task_joints", "joint names"),
    ({**ROBOT, "environment": {"contact_normal": [0.0, 0.0, 0.0]}}, "environment.contact_normal",
     "non-zero"),
    ({**ROBOT, "environment": {"contact_stiffness": -5.0}}, "environment.contact_stiffness", "[0, 1e+09]"),
])
def test_bad_values_are_named_with_what_is_allowed(override, key, allowed):
    with pytest.raises(PARAMETER_ERRORS) as err:
        scenario_from_dict(override)
    assert err.value.name == key
    assert allowed in str(err.value)


@pytest.mark.parametrize("override, text", [
    ({"plant": {"kind": "puma"}}, "'plant.kind' = 'puma' is unknown; allowed: 'scara', 'robot'"),
    ({"trajectory": {"kind": "spline"}}, "'trajectory.kind' = 'spline' is unknown"),
    ({**ROBOT, "robot": {"m1": 1.0}}, "unknown key 'robot.m1'"),        # a SCARA key
    ({"environment": {"contact_normal": [0, 0, 1]}}, "unknown key 'environment.contact_normal'"),
    ({"robot": {"urdf": "x.urdf"}}, "unknown key 'robot.urdf'"),         # a robot key, SCARA plant
])
def test_keys_of_the_other_kind_are_unknown(override, text):
    with pytest.raises(ScenarioError, match=text.replace("(", r"\(").replace(")", r"\)")):
        scenario_from_dict(override)


def test_a_change_of_kind_starts_from_that_kinds_defaults():
    robot = default_scenario().with_overrides(ROBOT)
    assert robot.data == scenario_from_dict(DEFAULT_ROBOT_SCENARIO).data
    assert robot.with_overrides({"plant": {"kind": "scara"}}).data == default_scenario().data


def test_a_robot_with_task_joints_has_more_axes():
    """Seven axes: the 6 pose coordinates and one task joint (reading only: the UR5 has six
    joints, so the model check refuses it when the plant is built)."""
    s = scenario_from_dict({**ROBOT, "controller": {
        "axes": 7, "inertia": 40.0, "damping": 200.0, "stiffness": 1000.0, "k1": 10.0, "a": 1.0,
        "alpha": 4.0, "beta": 1.0, "torque_limit": 0.0, "divergence_bound": 0.0},
        "robot": {"task_joints": ["elbow_joint"]},
        "trajectory": {"waypoints": [[[0.0, 0.0]]] * 7}})
    assert s.n == 7 and s.units[-1] == "rad" and s.axis_names[-1] == "elbow_joint"
    assert s.target.inertia.shape == (7,)


def test_lic_run_reports_a_bad_robot_key_in_one_line(tmp_path, capsys):
    from lic.cli import main

    bad = tmp_path / "bad.toml"
    bad.write_text('[plant]\nkind = "robot"\n[environment]\ncontact_normal = [0, 0]\n')
    assert main(["run", "--config", str(bad), "--engine", "in-process", "--out",
                 str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "environment.contact_normal" in err and "3 numbers" in err and "Traceback" not in err


ROBOT_VALUES = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6),
                         st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=5),
                         st.lists(st.floats(-1e3, 1e3), max_size=7),
                         st.lists(st.text(max_size=4), max_size=2),
                         st.dictionaries(st.text(max_size=3), st.integers(), max_size=2))


@settings(max_examples=200, deadline=None)
@given(st.data())
def test_any_robot_scenario_value_is_accepted_or_refused_with_a_named_error(data):
    """Any value of any key of a robot scenario is read, or refused with an error naming it."""
    section = data.draw(st.sampled_from(sorted(k for k, v in DEFAULT_ROBOT_SCENARIO.items()
                                               if isinstance(v, dict))))
    key = data.draw(st.sampled_from(sorted(DEFAULT_ROBOT_SCENARIO[section])))
    value = data.draw(ROBOT_VALUES)
    try:
        scenario_from_dict({**ROBOT, section: {**ROBOT.get(section, {}), key: value}})
    except PARAMETER_ERRORS as exc:
        assert key in exc.name or key in str(exc), (section, key, value, str(exc))
    except ScenarioError as exc:
        assert key in str(exc), (section, key, value, str(exc))


@pytest.mark.parametrize("override, key", [
    ({"noise": {"force_std": 0.1}}, "noise.force_std"),
    ({"sensors": {"position_resolution": 1e-5}}, "sensors.position_resolution"),
    ({"sensors": {"differentiate_position": True}}, "sensors.differentiate_position")])
def test_a_robot_scenario_with_sensor_models_is_refused_naming_the_key(override, key):
    """The RobotPlant FMU measures exactly (its outputs have no sensor models): a robot
    scenario that turns one on is refused, naming the key, rather than run without it."""
    with pytest.raises(PARAMETER_ERRORS) as info:
        default_scenario().with_overrides({"plant": {"kind": "robot"}, **override})
    assert key in str(info.value) and "no sensor models" in str(info.value)
