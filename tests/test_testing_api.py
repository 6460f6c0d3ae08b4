"""formation_mj.testing: run_scenario and the assertion helpers."""

from __future__ import annotations

import tomllib

import pytest
from test_check import CROSS, GOOD

from formation_mj.scenario import ScenarioError, parse_scenario
from formation_mj.testing import (
    ExpectationFailed,
    assert_completed,
    assert_expectations,
    assert_max_penetration,
    assert_min_clearance,
    assert_no_obstacle_contacts,
    assert_no_robot_contacts,
    assert_reached_goal,
    run_scenario,
)


@pytest.fixture(scope="module")
def good():
    """GOOD on the kinematic plant (reaches the goal at 6.04 s, no contact)."""
    return run_scenario(tomllib.loads(GOOD), plant="kinematic")


@pytest.fixture(scope="module")
def cross():
    """CROSS on MuJoCo: the followers collide (4 contact events each)."""
    return run_scenario(tomllib.loads(CROSS), plant="mujoco")


def test_run_scenario_result(good):
    assert good.plant == "kinematic" and good.scenario.name == "good"
    assert good.metrics["reached_goal"] and good.events == [] and good.overlaps == []
    assert good.record.steps == 700
    rows = good.check()  # the scenario's own [expect] table
    assert [o.label for o in rows][:2] == ["completed", "reach_goal_within_s"]
    assert_expectations(good)
    assert_completed(good)
    assert_no_robot_contacts(good)
    assert_no_obstacle_contacts(good)
    assert_max_penetration(good, 0.0)
    assert_reached_goal(good)
    assert_reached_goal(good, within_s=6.1)
    assert_min_clearance(good, obstacle_m=0.5, robot_gap_m=0.3)


def test_helpers_fail_with_the_report(good, cross):
    with pytest.raises(ExpectationFailed) as info:
        assert_reached_goal(good, within_s=6.0)
    assert "good [kinematic] reach_goal_within_s: limit <= 6.00 s, measured 6.04 s" in str(
        info.value)
    with pytest.raises(ExpectationFailed) as info:
        assert_no_robot_contacts(cross)
    text = str(info.value)
    assert text.splitlines()[0].split()[:3] == ["scenario", "plant", "expectation"]
    assert "follower1 - follower2  contact, depth" in text
    assert [o.label for o in info.value.outcomes if not o.passed] == ["max_robot_robot_contacts"]
    with pytest.raises(AssertionError, match="max_penetration_m"):
        assert_max_penetration(cross, 0.005, robot="follower2")
    assert_no_robot_contacts(cross, robot="leader")  # the leader was not involved
    with pytest.raises(AssertionError, match="min_robot_gap_m"):
        assert_min_clearance(cross, robot_gap_m=0.0)
    with pytest.raises(TypeError):
        assert_min_clearance(cross)


def test_ad_hoc_limits_use_the_same_schema(cross):
    assert len(cross.robot_robot_events) >= 2 and cross.robot_obstacle_events == []
    cross.check(max_robot_robot_contacts=10, leader={"max_rms_tracking_error_m": 0.05})
    with pytest.raises(ExpectationFailed):
        cross.check(follower1={"max_robot_robot_contacts": 1})
    from formation_mj.scenario.expect import ExpectationError

    with pytest.raises(ExpectationError, match=r"limits\.follower9"):
        cross.check(follower9={"max_penetration_m": 0.1})


def test_overrides(tmp_path):
    path = tmp_path / "good.toml"
    path.write_text(GOOD)
    res = run_scenario(path, plant="kinematic", duration=1.0,
                       control__followers__k_vac=0.0, overrides={"seed": 3})
    assert res.record.steps == 100 and res.scenario.seed == 3
    assert dict(res.scenario.control.config.followers)["k_vac"] == 0.0
    assert res.metrics["robots"]["follower1"]["max_vac_correction_rad_s"] == 0.0
    with pytest.raises(ScenarioError, match=r"control\.followers\.kvac"):
        run_scenario(path, control__followers__kvac=0.0)


def test_parsed_scenario_input():
    sc = parse_scenario(tomllib.loads(GOOD), "good")
    res = run_scenario(sc, plant="kinematic", duration=0.5)
    assert res.record.steps == 50 and res.plant == "kinematic"
    with pytest.raises(TypeError, match="pass the scenario file"):
        run_scenario(sc, control__leader__kp=3.0)
    with pytest.raises(ScenarioError, match="duration"):
        run_scenario(sc, duration=0.0)
    with pytest.raises(ScenarioError, match="plant"):
        run_scenario(sc, plant="ideal")
