"""Scenario schema: defaults, overrides and every schema-level bad input."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import MINIMAL, SCENARIOS

from formation_mj.control.cosic2013.params import Cosic2013Config, FollowerGains, LeaderGains
from formation_mj.scenario import ScenarioError, load_scenario, parse_value

R, B = 0.06, 0.15  # the robot model's wheel radius and half track [m]


def gains(sc):
    """The cosic2013 gains in effect for the model's robot."""
    return sc.control.config.gains(R, B)


def test_minimal_gets_the_papers_defaults(write_scenario):
    sc = load_scenario(write_scenario())
    assert sc.control.controller == "cosic2013"
    assert sc.control.config == Cosic2013Config()
    leader, followers = gains(sc)
    assert leader == LeaderGains() and followers == FollowerGains()
    assert leader.a_v == 66.68 and followers.k_vac == 27.0
    np.testing.assert_array_equal(sc.wheel_speed_max, [15.0, 27.0])
    assert sc.robot_names == ("leader", "follower1")
    assert sc.obstacles[0].name == "obstacle1"
    assert sc.n_substeps == 5 and sc.n_steps == 400
    assert sc.plant == "mujoco"


def test_preset_then_user_keys(write_scenario):
    text = MINIMAL + '\n[control]\npreset = "smooth"\n[control.leader]\na_phi = 1.0\n'
    sc = load_scenario(write_scenario(text))
    leader, followers = gains(sc)
    assert leader.a_v == 1 / R
    assert leader.a_phi == 1.0  # user key beats the preset
    assert followers.a_phi == 0.2 * B / R
    # The same table under its own name, [control.cosic2013], is the same config.
    new = (MINIMAL + '\n[control.cosic2013]\npreset = "smooth"\n'
           '[control.cosic2013.leader]\na_phi = 1.0\n')
    assert load_scenario(write_scenario(new)).control.config == sc.control.config


def test_dotted_overrides_and_plant(write_scenario):
    sc = load_scenario(write_scenario(), plant="kinematic",
                       overrides={"control.followers.k_oac": 14.0, "followers.1.q": -0.3,
                                  "duration": 2.0})
    assert sc.plant == "kinematic"
    assert gains(sc)[1].k_oac == 14.0
    assert sc.followers[0].q == -0.3
    assert sc.duration == 2.0


def test_parse_value():
    assert parse_value("3") == 3 and parse_value("2.5") == 2.5
    assert parse_value('"clip"') == "clip" and parse_value("scale") == "scale"
    assert parse_value("[1, 2]") == [1, 2] and parse_value("true") is True


BAD = [
    # (replace this, with this, expected key path, expected words)
    ('duration = 4.0', 'duration = 4.0 x', "", "TOML syntax error"),
    ('duration = 4.0', 'duration = -1.0', "duration", "must be > 0"),
    ('duration = 4.0', 'duration = 0', "duration", "must be > 0"),
    ('duration = 4.0', 'duration = "long"', "duration", "expected a number"),
    ('duration = 4.0', 'duraton = 4.0', "duraton", "unknown key"),
    ('name = "mini"\n', '', "name", "required key is missing"),
    ('goal = [1.5, 0.0]', 'goal = [1.5]', "path.goal", "expected 2 numbers"),
    ('goal = [1.5, 0.0]', 'goal = [1.5, "a"]', "path.goal[1]", "expected a number"),
    ('start = [0.0, 0.0, 0.0]', 'start = [0.0, 0.0]', "leader.start", "expected 3 numbers"),
    ('radius = 0.3', 'radius = -0.3', "obstacles[1].radius", "must be > 0"),
    ('radius = 0.3', 'radius = 0.0', "obstacles[1].radius", "must be > 0"),
    ('radius = 0.3', 'radius = 0.3\ncolour = "red"', "obstacles[1].colour", "unknown key"),
    ('q = 0.4', 'q = 0.4\nkp = 3', "followers[1].kp", "unknown key"),
    ('p = 0.8', 'p = -0.8', "followers[1].p", "must be >= 0"),
    ('p = 0.8\n', '', "followers[1].p", "required key is missing"),
]


@pytest.mark.parametrize(("old", "new", "key", "words"), BAD)
def test_bad_input_names_file_key_and_problem(write_scenario, old, new, key, words):
    assert old in MINIMAL
    path = write_scenario(MINIMAL.replace(old, new, 1))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert info.value.key == key
    assert words in info.value.problem
    assert str(path) in str(info.value)


@pytest.mark.parametrize(("extra", "key", "words"), [
    ("[control]\ncontrol_period = 0.003\n", "control.control_period", "whole multiple"),
    ("[control]\ncontrol_period = 0.001\n", "control.control_period", "whole multiple"),
    ("[control]\ncontrol_period = -0.01\n", "control.control_period", "must be > 0"),
    ("[control]\nsaturation = \"squash\"\n", "control.saturation", "must be one of"),
    ("[control]\npreset = \"fast\"\n", "control.preset", "must be one of"),
    ("[control.leader]\nkpp = 3\n", "control.leader.kpp", "unknown key"),
    ("[control.leader]\nk_vac = 3\n", "control.leader.k_vac", "unknown key"),
    ("[control.followers]\nk2_max = 1.5\n", "control.followers.k2_max", "must be in [0, 1]"),
    ("[control.followers]\nd_c2 = 0.1\n", "control.followers.d_c2", "must be > d_c1"),
    ("[control.followers]\nwheel_speed_max = 0\n", "control.followers.wheel_speed_max",
     "must be > 0"),
    ("[control]\ncontroller = \"nope\"\n", "control.controller", "unknown controller 'nope'"),
    ("[control]\ncontroller = 3\n", "control.controller", "expected a string"),
    ("[control.cosic2013]\npreset = \"fast\"\n", "control.cosic2013.preset", "must be one of"),
    ("[control.cosic2013.followers]\nk2_max = 2\n", "control.cosic2013.followers.k2_max",
     "must be in [0, 1]"),
    ("[control]\npreset = \"smooth\"\n[control.cosic2013]\npreset = \"paper\"\n",
     "control.preset", "also given as control.cosic2013.preset"),
    ("[control.gotoslot]\ngain = 1\n", "control.gotoslot", "unknown key"),
    ("[control]\ncosic2013 = 3\n", "control.cosic2013", "expected the table of controller"),
    ("[control.cosic2013.leader]\nwheel_speed_max = 20\n",
     "control.cosic2013.leader.wheel_speed_max", "a wheel limit is the robot's"),
    ("[physics]\ntimestep = 0\n", "physics.timestep", "must be > 0"),
    ("[switching]\nramp_time = 1.0\n", "switching.ramp_time", "unknown key"),
    ("[[followers]]\nname = \"follower1\"\nstart = [3, 3, 0]\np = 1\nq = 0\n",
     "followers[2].name", "duplicate robot name"),
    ("[[followers]]\nname = \"leader\"\nstart = [3, 3, 0]\np = 1\nq = 0\n",
     "followers[2].name", "duplicate robot name"),
    ("[[followers]]\nname = \"obstacle1\"\nstart = [3, 3, 0]\np = 1\nq = 0\n",
     "followers[2].name", "may not start with 'obstacle'"),
    ("[[obstacles]]\nname = \"rock\"\ncenter = [3, 3]\nradius = 0.2\n",
     "obstacles[2].name", "unknown key"),
])
def test_bad_sections(write_scenario, extra, key, words):
    with pytest.raises(ScenarioError) as info:
        load_scenario(write_scenario(MINIMAL + extra))
    assert info.value.key.startswith(key.split("[")[0])
    assert words in info.value.problem, str(info.value)


def test_wheel_limits_are_the_robots_and_the_older_keys_still_set_them(write_scenario):
    own = MINIMAL.replace("start = [0.0, 0.0, 0.0]",
                          "start = [0.0, 0.0, 0.0]\nwheel_speed_max = 12")
    own = own.replace("q = 0.4\n", "q = 0.4\nwheel_speed_max = 20\n", 1)
    np.testing.assert_array_equal(load_scenario(write_scenario(own)).wheel_speed_max, [12, 20])
    old = MINIMAL + "[control.leader]\nwheel_speed_max = 12\n[control.followers]\n" \
                    "wheel_speed_max = 20\nk_oac = 14\n"
    sc = load_scenario(write_scenario(old))
    np.testing.assert_array_equal(sc.wheel_speed_max, [12, 20])
    assert gains(sc)[1].k_oac == 14
    with pytest.raises(ScenarioError, match=r"also set as leader\.wheel_speed_max"):
        load_scenario(write_scenario(own + "[control.leader]\nwheel_speed_max = 10\n"))


def test_a_set_of_the_older_name_changes_the_key_where_the_file_has_it(write_scenario):
    """``--set control.preset=paper`` on a file with [control.cosic2013] preset, and
    ``--set control.cosic2013.preset=smooth`` on one with [control] preset."""
    new = write_scenario(MINIMAL + '[control.cosic2013]\npreset = "smooth"\n', "new.toml")
    old = write_scenario(MINIMAL + '[control]\npreset = "smooth"\n', "old.toml")
    assert load_scenario(new, overrides={"control.preset": "paper"}).control.config.preset == \
        "paper"
    assert load_scenario(old, overrides={"control.cosic2013.preset": "paper"}).control.config \
        .preset == "paper"
    sc = load_scenario(new, overrides={"control.followers.k_vac": 0.0})
    assert gains(sc)[1].k_vac == 0.0 and sc.control.config.preset == "smooth"


def test_followers_must_be_an_array_of_tables(write_scenario):
    text = "followers = 3\n" + MINIMAL.split("[[followers]]")[0]
    with pytest.raises(ScenarioError) as info:
        load_scenario(write_scenario(text))
    assert info.value.key == "followers"
    assert "array of tables" in info.value.problem


def test_missing_file(tmp_path):
    with pytest.raises(ScenarioError, match="cannot read file"):
        load_scenario(tmp_path / "nope.toml")


def test_bad_override_index(write_scenario):
    with pytest.raises(ScenarioError, match="no such entry"):
        load_scenario(write_scenario(), overrides={"followers.5.p": 1.0})


def test_every_shipped_scenario_loads():
    files = sorted(SCENARIOS.glob("*.toml"))
    assert files, "scenarios/ is empty"
    for f in files:
        load_scenario(f)
