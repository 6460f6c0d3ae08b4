"""The [expect] table: parsing, key paths in errors, resolution, every key passing and failing."""

from __future__ import annotations

import copy
import tomllib

import pytest
from conftest import MINIMAL

from formation_mj.scenario import ScenarioError, load_scenario, parse_scenario
from formation_mj.scenario.expect import (
    ExpectationError,
    controller_specs,
    key_specs,
    parse_expect,
)
from formation_mj.tools.expectations import evaluate, format_event, report

ROBOTS = ("leader", "follower1", "follower2")


def metrics(**robots: dict) -> dict:
    """A metrics.json-like dict with known values (overridable per robot)."""
    base = {
        "rms_tracking_error_m": 0.02, "max_tracking_error_m": 0.05,
        "min_obstacle_clearance_m": 0.30, "saturation_fraction": 0.01,
        "path_length_m": 5.0, "min_robot_gap_m": 0.25,
        "closest_obstacle": {"name": "obstacle1", "t_s": 2.0, "clearance_m": 0.30},
        "closest_robot": {"name": "follower1", "t_s": 3.0, "gap_m": 0.25},
    }
    out = {"completed": True, "failure": None, "goal_time_s": 20.0, "sim_time_s": 30.0,
           "contacts": [], "geometric_overlaps": [], "mode_switches": [], "robots": {}}
    for name in ROBOTS:
        entry = copy.deepcopy(base)
        if name != "leader":
            entry["rms_formation_error_m"] = 0.05
            entry["max_vac_correction_rad_s"] = 6.0
        entry.update(robots.get(name, {}))
        out["robots"][name] = entry
    return out


def contact(a: str, b: str, t0: float, t1: float, depth: float, geometric: bool = False) -> dict:
    return {"a": a, "b": b, "t_start": t0, "t_end": t1, "max_penetration_m": depth,
            "point": [1.0, 2.0, 0.1], "geometric": geometric}


def rows(table: dict, m: dict, plant: str = "mujoco") -> dict:
    exp = parse_expect(table, ROBOTS)
    return {o.label: o for o in evaluate(exp.limits(plant), m)}


# ---------------------------------------------------------------- parsing


def test_parse_values_robots_and_plants():
    exp = parse_expect({
        "reach_goal_within_s": 40, "max_penetration_m": 0.005,
        "follower1": {"max_rms_tracking_error_m": 0.2},
        "kinematic": {"reach_goal_within_s": 38.0, "follower2": {"max_penetration_m": 0.0}},
        "plants": ["mujoco", "kinematic"],
    }, ROBOTS)
    assert exp.plants == ("mujoco", "kinematic")
    assert dict(exp.base.values) == {"reach_goal_within_s": 40.0, "max_penetration_m": 0.005}
    assert dict(exp.base.robots) == {"follower1": (("max_rms_tracking_error_m", 0.2),)}
    assert dict(exp.by_plant)["kinematic"].values == (("reach_goal_within_s", 38.0),)


def test_default_plants_are_both_and_can_be_restricted():
    assert parse_expect({}, ROBOTS).plants == ("mujoco", "kinematic")
    assert parse_expect({"plants": ["kinematic"]}, ROBOTS).plants == ("kinematic",)


BAD = [
    ({"max_penetration": 0.1}, "expect.max_penetration", "unknown key"),
    ({"follower3": {"max_penetration_m": 0.1}}, "expect.follower3", "unknown key"),
    ({"follower1": {"reach_goal_within_s": 3.0}}, "expect.follower1.reach_goal_within_s",
     "run-wide"),
    ({"follower1": {"nope": 3.0}}, "expect.follower1.nope", "unknown key"),
    ({"leader": {"max_rms_formation_error_m": 0.1}}, "expect.leader.max_rms_formation_error_m",
     "followers only"),
    ({"max_robot_robot_contacts": 0.5}, "expect.max_robot_robot_contacts", "integer"),
    ({"max_robot_robot_contacts": -1}, "expect.max_robot_robot_contacts", ">= 0"),
    ({"max_penetration_m": -0.001}, "expect.max_penetration_m", ">= 0"),
    ({"max_saturation_fraction": 1.5}, "expect.max_saturation_fraction", "[0, 1]"),
    ({"reach_goal_within_s": 0}, "expect.reach_goal_within_s", "> 0"),
    ({"reach_goal_within_s": True}, "expect.reach_goal_within_s", "number"),
    ({"min_robot_gap_m": "0.1"}, "expect.min_robot_gap_m", "number"),
    ({"plants": ["ideal"]}, "expect.plants[1]", "must be one of"),
    ({"plants": []}, "expect.plants", "non-empty"),
    ({"plants": ["mujoco", "mujoco"]}, "expect.plants", "duplicate"),
    ({"kinematic": {"plants": ["mujoco"]}}, "expect.kinematic.plants", "only"),
    ({"kinematic": {"mujoco": {}}}, "expect.kinematic.mujoco", "unknown key"),
    ({"kinematic": {"follower1": {"bad": 1}}}, "expect.kinematic.follower1.bad", "unknown key"),
    ({"mujoco": 3}, "expect.mujoco", "expected a table"),
    ({"follower1": 0.2}, "expect.follower1", "expected a table"),
]


@pytest.mark.parametrize(("table", "key", "words"), BAD)
def test_invalid_tables_name_the_key_path(table, key, words):
    with pytest.raises(ExpectationError) as info:
        parse_expect(table, ROBOTS)
    assert info.value.key == key
    assert words in info.value.problem


def test_unknown_key_message_lists_keys_robots_and_plants():
    with pytest.raises(ExpectationError) as info:
        parse_expect({"folower1": {}}, ROBOTS)
    msg = info.value.problem
    assert "max_penetration_m" in msg and "follower2" in msg and "kinematic" in msg


def test_robot_named_like_a_plant_is_refused():
    with pytest.raises(ExpectationError, match="rename the robot"):
        parse_expect({}, ("leader", "mujoco"))


def test_scenario_file_with_expect(write_scenario):
    sc = load_scenario(write_scenario(MINIMAL + "\n[expect]\nmax_penetration_m = 0.005\n"
                                      "[expect.follower1]\nmin_robot_gap_m = 0.1\n"))
    assert sc.expect is not None and sc.expect.robot_names == ("leader", "follower1")
    assert [lim.label for lim in sc.expect.limits("mujoco")] == [
        "max_penetration_m", "follower1.min_robot_gap_m"]
    assert load_scenario(write_scenario(MINIMAL)).expect is None


@pytest.mark.parametrize(("extra", "key"), [
    ("[expect]\nmax_penetraton_m = 1\n", "expect.max_penetraton_m"),
    ("[expect.follower2]\nmax_penetration_m = 1\n", "expect.follower2"),
    ("[expect.kinematic.follower1]\nreach_goal_within_s = 1\n",
     "expect.kinematic.follower1.reach_goal_within_s"),
    ("expect = 3\n", "expect"),
])
def test_scenario_errors_carry_file_and_key_path(write_scenario, extra, key):
    # top-level `expect = 3` must come before any table in TOML
    text = extra + MINIMAL if extra.startswith("expect =") else MINIMAL + extra
    path = write_scenario(text)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert info.value.key == key
    assert str(path) in str(info.value)


def test_overrides_reach_the_expect_table():
    raw = tomllib.loads(MINIMAL + "\n[expect]\nmax_penetration_m = 0.005\n")
    sc = parse_scenario(raw, overrides={"expect.max_penetration_m": 0.01,
                                        "expect.follower1.min_robot_gap_m": 0.2})
    assert [(lim.label, lim.value) for lim in sc.expect.limits("mujoco")] == [
        ("max_penetration_m", 0.01), ("follower1.min_robot_gap_m", 0.2)]


# ---------------------------------------------------------------- resolution


def test_precedence_plant_robot_over_robot_over_plant_over_base():
    exp = parse_expect({
        "max_rms_tracking_error_m": 0.1,
        "follower1": {"max_rms_tracking_error_m": 0.2},
        "kinematic": {"max_rms_tracking_error_m": 0.05,
                      "follower2": {"max_rms_tracking_error_m": 0.3}},
    }, ROBOTS)
    mj = {(lim.label, lim.robots): lim.value for lim in exp.limits("mujoco")}
    assert mj == {("max_rms_tracking_error_m", ("leader", "follower2")): 0.1,
                  ("follower1.max_rms_tracking_error_m", ("follower1",)): 0.2}
    kin = {(lim.label, lim.robots): lim.value for lim in exp.limits("kinematic")}
    assert kin == {("max_rms_tracking_error_m", ("leader",)): 0.05,
                   ("follower1.max_rms_tracking_error_m", ("follower1",)): 0.2,
                   ("follower2.max_rms_tracking_error_m", ("follower2",)): 0.3}


def test_follower_only_key_at_top_level_covers_followers_only():
    exp = parse_expect({"max_rms_formation_error_m": 0.1}, ROBOTS)
    (lim,) = exp.limits("mujoco")
    assert lim.robots == ("follower1", "follower2")


# ---------------------------------------------------------------- evaluation


def test_completed_row_is_always_first_and_fails_on_physics_error():
    m = metrics()
    assert [o.label for o in evaluate([], m)] == ["completed"]
    m["completed"], m["failure"] = False, "MuJoCo warning at t = 3 s"
    (row,) = evaluate([], m)
    assert not row.passed and "MuJoCo warning" in row.note


def test_reach_goal_within():
    assert rows({"reach_goal_within_s": 20.0}, metrics())["reach_goal_within_s"].passed
    r = rows({"reach_goal_within_s": 19.99}, metrics())["reach_goal_within_s"]
    assert not r.passed and r.measured == 20.0
    m = metrics()
    m["goal_time_s"] = None
    r = rows({"reach_goal_within_s": 100.0}, m)["reach_goal_within_s"]
    assert not r.passed and r.measured_text == "not reached" and "did not reach" in r.note


def test_convoy_switches_min():
    m = metrics()
    m["mode_switches"] = [{"t": 4.3, "to": "convoy"}, {"t": 30.0, "to": "formation"}]
    assert rows({"convoy_switches_min": 1}, m)["convoy_switches_min"].passed
    r = rows({"convoy_switches_min": 2}, m)["convoy_switches_min"]
    assert not r.passed and r.measured == 1 and "convoy at 4.30 s" in r.note


def test_robot_robot_contacts_count_per_robot_with_events():
    m = metrics()
    m["contacts"] = [contact("follower1", "follower2", 1.0, 1.2, 0.002),
                     contact("follower1", "obstacle1", 2.0, 2.5, 0.001)]
    r = rows({"max_robot_robot_contacts": 0}, m)["max_robot_robot_contacts"]
    assert not r.passed and r.measured == 1
    assert [(e["a"], e["b"], e["kind"]) for e in r.events] == [
        ("follower1", "follower2", "contact")]  # the obstacle contact is not counted
    assert rows({"max_robot_robot_contacts": 1}, m)["max_robot_robot_contacts"].passed
    # the leader alone has none
    assert rows({"leader": {"max_robot_robot_contacts": 0}}, m)[
        "leader.max_robot_robot_contacts"].passed


def test_robot_obstacle_contacts():
    m = metrics()
    m["contacts"] = [contact("follower1", "obstacle1", 2.0, 2.5, 0.001),
                     contact("follower1", "obstacle2", 3.0, 3.1, 0.001),
                     contact("follower1", "follower2", 1.0, 1.2, 0.002)]
    r = rows({"max_robot_obstacle_contacts": 1}, m)["max_robot_obstacle_contacts"]
    assert not r.passed and r.measured == 2 and r.worst == "follower1"
    assert [e["b"] for e in r.events] == ["obstacle1", "obstacle2"]
    assert rows({"max_robot_obstacle_contacts": 2}, m)["max_robot_obstacle_contacts"].passed


def test_max_penetration_lists_only_events_deeper_than_the_limit():
    m = metrics()
    m["contacts"] = [contact("follower1", "obstacle1", 2.0, 2.5, 0.004),
                     contact("follower2", "obstacle1", 5.0, 5.5, 0.009)]
    r = rows({"max_penetration_m": 0.005}, m)["max_penetration_m"]
    assert not r.passed and r.measured == pytest.approx(0.009) and r.worst == "follower2"
    assert [e["a"] for e in r.events] == ["follower2"]
    assert rows({"max_penetration_m": 0.009}, m)["max_penetration_m"].passed
    # per robot: follower1's deepest is 4 mm
    assert rows({"follower1": {"max_penetration_m": 0.005}}, m)[
        "follower1.max_penetration_m"].passed
    # no contact at all: 0 m
    assert rows({"max_penetration_m": 0.0}, metrics())["max_penetration_m"].measured == 0.0


def test_min_obstacle_clearance_with_closest_approach_and_overlaps():
    m = metrics(follower2={"min_obstacle_clearance_m": -0.01,
                           "closest_obstacle": {"name": "obstacle3", "t_s": 7.5,
                                                "clearance_m": -0.01}})
    m["geometric_overlaps"] = [contact("follower2", "obstacle3", 7.4, 7.6, 0.01, True)]
    r = rows({"min_obstacle_clearance_m": 0.05}, m)["min_obstacle_clearance_m"]
    assert not r.passed and r.measured == -0.01 and r.worst == "follower2"
    kinds = [(e["kind"], e["b"]) for e in r.events]
    assert kinds == [("overlap", "obstacle3"), ("closest", "obstacle3")]
    assert "closest approach, gap -10.0 mm" in format_event(r.events[1])
    assert rows({"min_obstacle_clearance_m": -0.02}, m)["min_obstacle_clearance_m"].passed


def test_min_clearance_without_obstacles_holds():
    m = metrics(**{r: {"min_obstacle_clearance_m": None, "closest_obstacle": None}
                   for r in ROBOTS})
    r = rows({"min_obstacle_clearance_m": 1.0}, m)["min_obstacle_clearance_m"]
    assert r.passed and r.measured_text == "none nearby"


def test_min_robot_gap():
    m = metrics(follower1={"min_robot_gap_m": 0.03,
                           "closest_robot": {"name": "follower2", "t_s": 1.5, "gap_m": 0.03}},
                follower2={"min_robot_gap_m": 0.03,
                           "closest_robot": {"name": "follower1", "t_s": 1.5, "gap_m": 0.03}})
    r = rows({"min_robot_gap_m": 0.05}, m)["min_robot_gap_m"]
    assert not r.passed and r.measured == 0.03
    assert "fails for follower1, follower2" in r.note
    # the same closest approach seen from both robots is listed once per robot pair side
    assert {(e["a"], e["b"]) for e in r.events} == {("follower1", "follower2"),
                                                   ("follower2", "follower1")}
    # an override for the two followers, the default still applies to the leader
    out = rows({"min_robot_gap_m": 0.05, "follower1": {"min_robot_gap_m": 0.02},
                "follower2": {"min_robot_gap_m": 0.02}}, m)
    assert out["min_robot_gap_m"].passed and out["min_robot_gap_m"].measured == 0.25
    assert out["follower1.min_robot_gap_m"].passed


@pytest.mark.parametrize(("key", "field", "good", "bad"), [
    ("max_rms_tracking_error_m", "rms_tracking_error_m", 0.1, 0.3),
    ("max_rms_formation_error_m", "rms_formation_error_m", 0.1, 0.3),
    ("max_saturation_fraction", "saturation_fraction", 0.1, 0.3),
])
def test_max_per_robot_values(key, field, good, bad):
    m = metrics(follower2={field: 0.2})
    assert rows({key: 0.2}, m)[key].passed  # the limit itself holds
    r = rows({key: 0.19}, m)[key]
    assert not r.passed and r.measured == 0.2 and r.worst == "follower2"
    assert "(follower2)" in r.measured_text
    assert rows({"follower2": {key: bad}}, m)[f"follower2.{key}"].passed
    assert not rows({"follower2": {key: good}}, m)[f"follower2.{key}"].passed


def test_min_vac_correction():
    m = metrics(follower1={"max_vac_correction_rad_s": 12.0})
    assert rows({"follower1": {"min_vac_correction_rad_s": 10.0}}, m)[
        "follower1.min_vac_correction_rad_s"].passed
    r = rows({"min_vac_correction_rad_s": 10.0}, m)["min_vac_correction_rad_s"]
    assert not r.passed and r.worst == "follower2" and r.measured == 6.0


def test_safety_infeasible_steps():
    key = "max_safety_infeasible_steps"
    m = metrics()
    m.update(safety={"filter": "cbf", "label": "cbf, d_s = 0.03 m", "infeasible_steps": 3},
             safety_infeasible_steps=3)
    assert rows({key: 3}, m)[key].passed
    r = rows({key: 2}, m)[key]
    assert not r.passed and r.measured == 3 and r.measured_text == "3"
    assert "cbf, d_s = 0.03 m" in r.note
    # A run without a filter: not applicable, and not a failure.
    r = rows({key: 0}, metrics())[key]
    assert r.passed and r.measured is None and r.measured_text == "n/a (none)"
    # A filter that reports no count fails the limit rather than passing it silently.
    m.update(safety_infeasible_steps=None)
    r = rows({key: 5}, m)[key]
    assert not r.passed and r.measured_text == "not reported"
    with pytest.raises(ExpectationError):
        parse_expect({"follower1": {key: 1}}, ROBOTS)  # a run-wide key


@pytest.mark.parametrize("key", ["max_pose_error_m", "max_state_age_s"])
def test_sensing_keys_limit_the_layer_metrics_and_are_na_without_it(key):
    """The sensing layer's keys: per robot, the worst robot reported; "n/a" when the
    run's layer does not measure them (the controllers saw the truth, no radio)."""
    m = metrics(leader={key: 0.002}, follower1={key: 0.004}, follower2={key: 0.003})
    r = rows({key: 0.005}, m)[key]
    assert r.passed and r.measured == 0.004 and "follower1" in r.measured_text
    r = rows({key: 0.0035}, m)[key]
    assert not r.passed
    r = rows({key: 0.0035, "leader": {key: 0.001}}, m)
    assert not r[f"leader.{key}"].passed
    r = rows({key: 0.0}, metrics())[key]
    assert r.passed and r.measured is None and r.measured_text == "n/a"


def test_every_key_has_a_passing_and_failing_test_above():
    # guard: adding a key to expectations.py without a test here fails
    tested = {"reach_goal_within_s", "convoy_switches_min", "max_robot_robot_contacts",
              "max_robot_obstacle_contacts", "max_penetration_m", "min_obstacle_clearance_m",
              "min_robot_gap_m", "max_rms_tracking_error_m", "max_rms_formation_error_m",
              "max_saturation_fraction", "max_safety_infeasible_steps", "max_pose_error_m",
              "max_state_age_s"}
    assert set(key_specs()) == tested
    # ... and the keys the built-in controllers declare.
    assert set(controller_specs()) >= {"min_vac_correction_rad_s"}


def test_a_controller_key_of_another_controller_is_not_applicable():
    """min_vac_correction_rad_s is cosic2013's: a run of another controller has no VAC."""
    m = metrics(follower1={"max_vac_correction_rad_s": 12.0})
    m["controller"] = "orca"
    r = rows({"min_vac_correction_rad_s": 10.0}, m)["min_vac_correction_rad_s"]
    assert r.passed and r.measured is None and r.measured_text == "n/a (orca)"
    assert "declared by controller cosic2013" in r.note


def test_plant_specific_limit_changes_the_verdict():
    m = metrics(leader={"rms_tracking_error_m": 0.04})
    table = {"max_rms_tracking_error_m": 0.05, "kinematic": {"max_rms_tracking_error_m": 0.03}}
    assert rows(table, m, "mujoco")["max_rms_tracking_error_m"].passed
    assert not rows(table, m, "kinematic")["max_rms_tracking_error_m"].passed


def test_report_has_table_and_failure_events():
    m = metrics()
    m["contacts"] = [contact("follower1", "follower2", 1.25, 1.31, 0.0021)]
    exp = parse_expect({"max_robot_robot_contacts": 0, "max_penetration_m": 0.005}, ROBOTS)
    text = report("demo", "mujoco", evaluate(exp.limits("mujoco"), m))
    lines = text.splitlines()
    assert lines[0].split() == ["scenario", "plant", "expectation", "limit", "measured", "result"]
    assert any(line.split()[2:3] == ["max_penetration_m"] and line.endswith("pass")
               for line in lines)
    assert "FAIL demo [mujoco] max_robot_robot_contacts: limit <= 0, measured 1" in text
    assert "t = 1.250-1.310 s  follower1 - follower2  contact, depth 2.10 mm at (1.00, 2.00)" \
        in text
