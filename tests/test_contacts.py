"""Contact samples and events: known contact times, merging, geometric overlaps."""

from __future__ import annotations

import numpy as np
import pytest

from formation_mj.world.contacts import (
    ContactCollector,
    ContactSamples,
    GeometricOverlaps,
    classify_contacts,
    concat_samples,
    merge_events,
)
from formation_mj.world.plants import KinematicPlant, MujocoPlant, make_plant
from formation_mj.world.scene import FleetIndex, compile_scene, fleet_geometry, obstacle_names

R = 0.06  # wheel radius [m]
FOOT = 0.18  # bumper radius [m]
DT = 0.002
SPEED = 0.5  # [m/s]
W = SPEED / R  # wheel speed for SPEED [rad/s]


def _mujoco(names, starts, obst_c, obst_r, period=0.01, screen=True) -> MujocoPlant:
    """MuJoCo plant whose robots already drive forward at SPEED (steady state)."""
    starts = np.asarray(starts, dtype=float)
    m, d = compile_scene(names, starts, np.full(len(names), 27.0), obst_c, obst_r, DT)
    obstacles = obstacle_names(len(obst_r))
    idx = FleetIndex.from_model(m, names, obstacles)
    d.qvel[idx.qvel_pose[:, 0]] = SPEED * np.cos(starts[:, 2])
    d.qvel[idx.qvel_pose[:, 1]] = SPEED * np.sin(starts[:, 2])
    d.qvel[idx.qvel_wheel] = W
    return MujocoPlant(m, d, idx, fleet_geometry(m, names, obstacles), period, screen)


def _run(plant, seconds: float) -> ContactSamples:
    cmd = np.full((plant.geometry.n_robots, 2), W)
    for _ in range(round(seconds / plant.control_period)):
        plant.step(cmd)
    return plant.contact_samples()


def test_robot_into_cylinder_first_contact_time() -> None:
    gap0, r_obst = 0.25, 0.2  # initial footprint gap [m], obstacle radius [m]
    plant = _mujoco(["solo"], [[0.0, 0.0, 0.0]], [[FOOT + gap0 + r_obst, 0.0]], [r_obst])
    s = _run(plant, 0.7)
    assert not s.geometric and len(s) > 0
    np.testing.assert_array_equal(np.unique(s.pair, axis=0), [[0, 1]])
    assert s.t[0] == pytest.approx(gap0 / SPEED, abs=2 * DT)  # 0.5 s
    assert (s.depth > 0).all()
    # contact on the line of centres, at bumper height (5..15 cm)
    x, y, z = s.point[0]
    assert x == pytest.approx(FOOT + gap0, abs=2e-3)
    assert abs(y) < 1e-3 and 0.05 < z < 0.15
    events = merge_events(s, plant.geometry.entity_names, DT)
    assert [(e["a"], e["b"]) for e in events] == [("solo", "obstacle1")]
    assert events[0]["t_start"] == s.t[0]
    assert events[0]["max_penetration_m"] == pytest.approx(s.depth.max())


def test_head_on_contact_time_from_closing_speed() -> None:
    gap0 = 0.25
    half = FOOT + gap0 / 2
    starts = [[-half, 0.0, 0.0], [half, 0.0, np.pi]]
    plant = _mujoco(["a", "b"], starts, np.zeros((0, 2)), [])
    s = _run(plant, 0.4)
    assert len(s) > 0
    np.testing.assert_array_equal(np.unique(s.pair, axis=0), [[0, 1]])
    assert s.t[0] == pytest.approx(gap0 / (2 * SPEED), abs=2 * DT)  # 0.25 s
    assert abs(s.point[0, 0]) < 1e-3
    events = merge_events(s, plant.geometry.entity_names, DT)
    assert len(events) >= 1 and (events[0]["a"], events[0]["b"]) == ("a", "b")


def test_contact_screen_changes_nothing() -> None:
    starts = [[-0.4, 0.05, 0.0], [0.4, 0.0, np.pi], [0.0, 1.0, -np.pi / 2]]
    runs = [
        _run(_mujoco(["a", "b", "c"], starts, [[0.0, -0.6]], [0.2], period=0.05, screen=on), 2.0)
        for on in (True, False)
    ]
    assert len(runs[0]) > 0
    for field in ("t", "pair", "depth", "point"):
        np.testing.assert_array_equal(getattr(runs[0], field), getattr(runs[1], field))


def test_no_contact_no_samples() -> None:
    plant = _mujoco(["solo"], [[0.0, 0.0, 0.0]], [[0.0, 2.0]], [0.3])
    s = _run(plant, 0.5)
    assert len(s) == 0 and s.pair.shape == (0, 2) and s.point.shape == (0, 3)


def test_classify_keeps_penetrating_entity_pairs_only() -> None:
    geom_entity = np.array([-1, 0, -1, 1, 2])  # floor, bumper0, wheel, bumper1, obstacle
    geom = np.array([[0, 2], [3, 1], [1, 4], [4, 3], [2, 1]])
    dist = np.array([-1e-4, -2e-3, 1e-3, -5e-4, -1e-2])
    pos = np.arange(15.0).reshape(5, 3)
    pair, depth, point = classify_contacts(geom, dist, pos, geom_entity)
    np.testing.assert_array_equal(pair, [[0, 1], [1, 2]])  # sorted a < b
    np.testing.assert_array_equal(depth, [2e-3, 5e-4])
    np.testing.assert_array_equal(point, pos[[1, 3]])
    # margin contacts (dist >= 0) and wheel-floor contacts are not contacts
    assert classify_contacts(geom[[0, 2]], dist[[0, 2]], pos[[0, 2]], geom_entity) is None


def _samples(rows, geometric=False) -> ContactSamples:
    rows = np.array(rows, dtype=float)
    return ContactSamples(
        t=rows[:, 0],
        pair=rows[:, 1:3].astype(np.intp),
        depth=rows[:, 3],
        point=np.column_stack([rows[:, 4], np.zeros(len(rows)), np.full(len(rows), 0.1)]),
        geometric=geometric,
    )


def test_merge_events_splits_on_gap() -> None:
    dt = 0.002
    names = ("leader", "follower1", "obstacle1")
    s = _samples(
        [
            # t, a, b, depth, x
            [5 * dt, 0, 2, 1e-3, 1.0],
            [6 * dt, 0, 2, 3e-3, 2.0],
            [7 * dt, 0, 2, 2e-3, 3.0],
            [9 * dt, 0, 2, 1e-3, 4.0],  # gap of 2 dt: new event
            [6 * dt, 0, 1, 4e-3, 5.0],
            [6 * dt, 0, 1, 5e-3, 6.0],  # two points at one instant
        ]
    )
    events = merge_events(s, names, gap=dt)
    assert [(e["a"], e["b"], e["t_start"], e["t_end"]) for e in events] == [
        ("leader", "obstacle1", 5 * dt, 7 * dt),
        ("leader", "follower1", 6 * dt, 6 * dt),
        ("leader", "obstacle1", 9 * dt, 9 * dt),
    ]
    assert events[0]["max_penetration_m"] == 3e-3
    assert events[0]["point"] == [2.0, 0.0, 0.1]
    assert events[1]["max_penetration_m"] == 5e-3 and events[1]["point"][0] == 6.0
    assert all(e["geometric"] is False for e in events)
    # with a larger gap the obstacle contact is one event
    events = merge_events(s, names, gap=2 * dt)
    assert len(events) == 2 and events[0]["t_end"] == 9 * dt
    assert merge_events(ContactSamples.empty(), names, dt) == []


def test_samples_concatenate_and_collector() -> None:
    a = _samples([[0.1, 0, 1, 1e-3, 0.0]])
    b = _samples([[0.2, 0, 2, 2e-3, 0.0], [0.2, 1, 2, 3e-3, 0.0]])
    c = ContactSamples.concatenate([a, ContactSamples.empty(), b])
    np.testing.assert_array_equal(c.t, [0.1, 0.2, 0.2])
    assert len(c) == 3 and c.pair.shape == (3, 2)
    assert len(ContactSamples.concatenate([], geometric=True)) == 0
    assert concat_samples([], geometric=True).geometric is True
    np.testing.assert_array_equal(concat_samples([b, a]).t, [0.2, 0.2, 0.1])
    with pytest.raises(ValueError, match="geometric"):
        ContactSamples.concatenate([a, _samples([[0.3, 0, 1, 1e-3, 0.0]], geometric=True)])
    col = ContactCollector(geometric=False)
    col.add(0.5, b.pair, b.depth, b.point)
    col.add(0.6, a.pair, a.depth, a.point)
    got = col.take()
    np.testing.assert_array_equal(got.t, [0.5, 0.5, 0.6])
    np.testing.assert_array_equal(got.depth, [2e-3, 3e-3, 1e-3])
    assert len(col.take()) == 0


def test_geometric_overlaps_hand_computed() -> None:
    ov = GeometricOverlaps(np.array([FOOT, FOOT]), np.array([[0.4, -0.3]]), np.array([0.25]), 0.1)
    # robots 0.3 m apart: overlap 0.36 - 0.3; robot 1 0.4 m from the obstacle: 0.43 - 0.4;
    # robot 0 is 0.5 m from the obstacle: no overlap
    pair, depth, point = ov(np.array([[0.0, 0.0], [0.0, -0.3]]))
    np.testing.assert_array_equal(pair, [[0, 1], [1, 2]])
    np.testing.assert_allclose(depth, [0.06, 0.03], atol=1e-15)
    # midpoint of the overlap on the line of centres
    np.testing.assert_allclose(point, [[0.0, -0.15, 0.1], [0.165, -0.3, 0.1]], atol=1e-15)
    assert ov(np.array([[0.0, 0.0], [0.0, 5.0]])) is None


def test_kinematic_plant_head_on_overlap() -> None:
    gap0, period = 0.23, 0.05
    half = FOOT + gap0 / 2
    plant = make_plant(
        "kinematic",
        ["a", "b"],
        np.array([[-half, 0.0, 0.0], [half, 0.0, np.pi]]),
        np.array([27.0, 27.0]),
        np.zeros((0, 2)),
        np.zeros(0),
        DT,
        period,
    )
    assert isinstance(plant, KinematicPlant)
    s = _run(plant, 0.3)
    assert s.geometric
    # closing at 1 m/s: gap 0.23 m closed between 0.20 s and 0.25 s
    np.testing.assert_allclose(s.t, [0.25, 0.30], atol=1e-15)
    np.testing.assert_allclose(s.depth, [0.02, 0.07], atol=1e-12)
    np.testing.assert_allclose(s.point[0], [0.0, 0.0, 0.1], atol=1e-12)  # bumper centre height
    events = merge_events(s, plant.geometry.entity_names, period)
    assert len(events) == 1
    assert events[0] == {
        "a": "a",
        "b": "b",
        "t_start": s.t[0],
        "t_end": s.t[1],
        "max_penetration_m": s.depth[1],
        "point": [float(v) for v in s.point[1]],
        "geometric": True,
    }
