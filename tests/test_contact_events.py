"""Contact events end to end: hand-built MuJoCo scenes with known contact times,
merging at physics-step resolution, and the geometric overlaps of both plants.

tests/test_contacts.py covers the first-contact times, the classifier on
synthetic arrays and merge_events on hand-made samples; this module adds the
*end* of contacts, grazes shorter than a control period, and the events as
they reach metrics.json (``contacts`` and ``geometric_overlaps``).
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import MINIMAL, SCENARIOS

from formation_mj.metrics.compute import (
    bumper_height,
    compute_metrics,
    geometric_overlap_samples,
)
from formation_mj.scenario import load_scenario, parse_scenario
from formation_mj.simulation import prepare, simulate
from formation_mj.world.contacts import ContactSamples, GeometricOverlaps, merge_events
from formation_mj.world.plants import MujocoPlant
from formation_mj.world.scene import FleetIndex, compile_scene, fleet_geometry, obstacle_names

R = 0.06  # wheel radius [m]
FOOT = 0.18  # bumper radius [m]
DT = 0.002  # physics timestep [s]
SPEED = 0.5  # [m/s]
W = SPEED / R  # wheel speed for SPEED [rad/s]


def plant(names, starts, obst_c, obst_r, period=0.01) -> MujocoPlant:
    """MuJoCo plant whose robots already drive forward at SPEED."""
    starts = np.asarray(starts, dtype=float)
    m, d = compile_scene(names, starts, np.full(len(names), 27.0),
                         np.asarray(obst_c, dtype=float).reshape(-1, 2),
                         np.asarray(obst_r, dtype=float), DT)
    obstacles = obstacle_names(len(obst_r))
    idx = FleetIndex.from_model(m, names, obstacles)
    d.qvel[idx.qvel_pose[:, 0]] = SPEED * np.cos(starts[:, 2])
    d.qvel[idx.qvel_pose[:, 1]] = SPEED * np.sin(starts[:, 2])
    d.qvel[idx.qvel_wheel] = W
    return MujocoPlant(m, d, idx, fleet_geometry(m, names, obstacles), period)


def drive(p: MujocoPlant, seconds: float, reverse_at: float | None = None) -> list[dict]:
    """Forward at W, backwards from ``reverse_at`` [s]; the merged events."""
    n = p.geometry.n_robots
    for k in range(round(seconds / p.control_period)):
        t = k * p.control_period
        wheel = -W if reverse_at is not None and t >= reverse_at - 1e-9 else W
        p.step(np.full((n, 2), wheel))
    return merge_events(p.contact_samples(), p.geometry.entity_names, gap=1.5 * DT)


def test_robot_into_cylinder_then_backing_off_is_one_event_with_start_and_end():
    gap0, r_obst = 0.25, 0.2  # footprint gap [m] -> contact at gap0 / SPEED = 0.5 s
    events = drive(plant(["solo"], [[0.0, 0.0, 0.0]], [[FOOT + gap0 + r_obst, 0.0]],
                         [r_obst]), 1.2, reverse_at=0.7)
    assert len(events) == 1, events  # pushing for 0.2 s at 500 Hz is one event
    (ev,) = events
    assert (ev["a"], ev["b"], ev["geometric"]) == ("solo", "obstacle1", False)
    assert ev["t_start"] == pytest.approx(gap0 / SPEED, abs=2 * DT)
    # it ends once the wheels, reversed at 0.7 s, have pulled the robot off
    assert 0.7 < ev["t_end"] < 0.75
    assert 0.0 < ev["max_penetration_m"] < 0.01
    x, y, z = ev["point"]
    assert x == pytest.approx(FOOT + gap0, abs=5e-3) and abs(y) < 1e-3 and 0.05 < z < 0.15


def test_head_on_then_reversed_event_ends_after_the_reversal():
    gap0 = 0.25  # closing at 2 * SPEED -> contact at 0.25 s
    half = FOOT + gap0 / 2
    events = drive(plant(["a", "b"], [[-half, 0.0, 0.0], [half, 0.0, np.pi]], [], []),
                   0.8, reverse_at=0.4)
    assert len(events) == 1, events
    (ev,) = events
    assert (ev["a"], ev["b"]) == ("a", "b")
    assert ev["t_start"] == pytest.approx(gap0 / (2 * SPEED), abs=2 * DT)
    assert 0.4 < ev["t_end"] < 0.46
    assert np.hypot(ev["point"][0], ev["point"][1]) < 1e-3  # midway, on the line of centres


def test_graze_shorter_than_a_control_period_is_caught_at_physics_steps():
    # Passing a cylinder whose footprint overlaps the robot's by 0.2 mm: the
    # contact pushes the robot off within a few milliseconds.
    delta, r_obst, xc = 2e-4, 0.3, 1.0
    rsum = FOOT + r_obst
    p = plant(["solo"], [[0.0, 0.0, 0.0]], [[xc, rsum - delta]], [r_obst], period=0.05)
    events = drive(p, 3.0)
    assert len(events) == 1, events
    (ev,) = events
    t_touch = (xc - np.sqrt(rsum**2 - (rsum - delta) ** 2)) / SPEED  # 1.9723 s
    assert t_touch - DT <= ev["t_start"] <= t_touch + 3 * DT
    assert ev["t_end"] - ev["t_start"] < 0.01  # shorter than even a 10 ms control period
    assert ev["t_end"] - ev["t_start"] < p.control_period
    assert 0.0 < ev["max_penetration_m"] <= delta


def test_vectorised_overlaps_equal_the_plant_geometric_overlaps():
    rng = np.random.default_rng(3)
    fp = np.array([0.18, 0.18, 0.2])
    oc, orr = np.array([[0.5, 0.0], [-0.4, 0.3]]), np.array([0.3, 0.2])
    per_call = GeometricOverlaps(fp, oc, orr, height=0.1)
    t = np.arange(200) * 0.01
    xy = rng.uniform(-0.8, 0.8, size=(200, 3, 2))
    got = geometric_overlap_samples(t, xy, fp, oc, orr, 0.1)
    parts = []
    for k in range(len(t)):
        found = per_call(xy[k])
        if found is not None:
            parts.append(ContactSamples(np.full(len(found[1]), t[k]), *found, geometric=True))
    want = ContactSamples.concatenate(parts, geometric=True)
    assert len(want) > 50  # the random poses overlap often
    for field in ("t", "pair", "depth", "point"):
        np.testing.assert_allclose(getattr(got, field), getattr(want, field), atol=1e-12)
    assert got.geometric


def test_overlaps_with_nothing_to_overlap():
    empty = geometric_overlap_samples(np.zeros(3), np.zeros((3, 1, 2)), np.array([0.18]),
                                      np.zeros((0, 2)), np.zeros(0), 0.1)
    assert len(empty) == 0 and empty.geometric


def test_bumper_height_is_read_from_the_model():
    assert bumper_height() == pytest.approx(0.10, abs=1e-9)  # bumper z 0.05-0.15 m


# Two followers start on the wrong sides, mirrored: they drive into each other.
SWAP = MINIMAL.replace("duration = 4.0", "duration = 1.5\n[control]\npreset = \"smooth\"").replace(
    'goal = [1.5, 0.0]', 'goal = [3.0, 0.0]').replace(
    "start = [-0.8, -0.4, 0.0]\np = 0.8\nq = 0.4",
    "start = [-0.9, 0.6, 0.0]\np = 0.8\nq = 0.4\n\n[[followers]]\n"
    "start = [-0.9, -0.6, 0.0]\np = 0.8\nq = -0.4")


@pytest.fixture(scope="module")
def swap_runs():
    import tomllib

    out = {}
    for kind in ("kinematic", "mujoco"):
        prep = prepare(parse_scenario(tomllib.loads(SWAP), "swap", plant=kind))
        rec = simulate(prep)
        out[kind] = (prep, rec, compute_metrics(prep, rec))
    return out


def test_kinematic_plant_contacts_are_the_geometric_overlaps(swap_runs):
    _, _, m = swap_runs["kinematic"]
    assert m["contacts"], "the mirrored starts must overlap"
    assert all(e["geometric"] for e in m["contacts"])
    assert m["geometric_overlaps"] == m["contacts"]
    (ev,) = m["contacts"]
    assert (ev["a"], ev["b"]) == ("follower1", "follower2")
    assert ev["max_penetration_m"] == pytest.approx(-m["min_robot_gap_m"], abs=1e-9)


def test_mujoco_plant_reports_physics_contacts_and_geometric_overlaps(swap_runs):
    m = swap_runs["mujoco"][2]
    phys, geo = m["contacts"], m["geometric_overlaps"]
    assert phys and geo
    assert not any(e["geometric"] for e in phys) and all(e["geometric"] for e in geo)
    assert {(e["a"], e["b"]) for e in phys} == {("follower1", "follower2")}
    # physics samples are 2 ms apart, the geometric ones 10 ms: the first
    # physics contact comes no later than the first control step that sees
    # the footprints overlap
    assert phys[0]["t_start"] <= geo[0]["t_start"] + 1e-9
    # the deepest overlap of the recorded poses is minus the smallest gap
    assert max(e["max_penetration_m"] for e in geo) == pytest.approx(-m["min_robot_gap_m"],
                                                                     abs=1e-9)
    # JSON-safe: plain floats and lists
    for e in phys + geo:
        assert isinstance(e["t_start"], float) and len(e["point"]) == 3


def test_closest_approach_is_where_the_gap_is_smallest(swap_runs):
    prep, rec, m = swap_runs["kinematic"]
    r = m["robots"]
    assert r["follower1"]["closest_robot"]["name"] == "follower2"
    assert r["follower1"]["closest_robot"]["gap_m"] == r["follower1"]["min_robot_gap_m"]
    assert r["follower1"]["min_robot_gap_m"] == m["min_robot_gap_m"]
    k = round(r["follower1"]["closest_robot"]["t_s"] / prep.scenario.control.control_period)
    s = rec.series
    gap = np.hypot(s["x"][k, 1] - s["x"][k, 2], s["y"][k, 1] - s["y"][k, 2]) - 2 * FOOT
    assert gap == pytest.approx(m["min_robot_gap_m"], abs=1e-9)
    # obstacle clearance: the same as the controllers' d_TO
    for name, i in (("leader", 0), ("follower1", 1)):
        c = r[name]["closest_obstacle"]
        assert c["name"] == "obstacle1"
        assert c["clearance_m"] == pytest.approx(r[name]["min_obstacle_clearance_m"], abs=1e-9)
        assert c["clearance_m"] == pytest.approx(float(s["d_to"][:, i].min()), abs=1e-9)


def test_bumper_height_is_the_same_from_every_scene():
    """The run's geometry (any plant, any scene) and a one-robot scene agree."""
    one = bumper_height()
    for plant in ("mujoco", "kinematic"):
        prep = prepare(load_scenario(SCENARIOS / "paper.toml", overrides={"plant": plant}))
        np.testing.assert_array_equal(prep.geometry.bumper_height, np.full(3, one))
        assert bumper_height(prep) == one
