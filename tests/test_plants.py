"""Both plants against eq. 1: MuJoCo fidelity to 1 %, kinematics exact."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from formation_mj.world.geometry import wrap_angle
from formation_mj.world.plants import (
    KinematicPlant,
    MujocoPlant,
    PhysicsError,
    Plant,
    make_plant,
)
from formation_mj.world.scene import FleetIndex, compile_scene, fleet_geometry

R, B = 0.06, 0.15  # paper: wheel radius, half track [m]
DT = 0.002
NO_OBST = (np.zeros((0, 2)), np.zeros(0))


def _solo(kind: str, wmax: float = 27.0, period: float = 0.1, start=(0.0, 0.0, 0.0)) -> Plant:
    return make_plant(kind, ["solo"], np.array([start]), np.array([wmax]), *NO_OBST, DT, period)


def _drive(plant: Plant, cmd: tuple[float, float], seconds: float) -> np.ndarray:
    """Poses (k+1, 3) at every control step, phi unwrapped."""
    out = [plant.poses()[0]]
    for _ in range(round(seconds / plant.control_period)):
        plant.step(np.array([cmd]))
        out.append(plant.poses()[0])
    p = np.array(out)
    p[:, 2] = np.unwrap(p[:, 2])
    return p


def _steady(cmd: tuple[float, float]) -> tuple[float, float, np.ndarray]:
    """Linear speed [m/s], yaw rate [rad/s] and poses over [1 s, 3 s] of a MuJoCo drive."""
    plant = _solo("mujoco")
    p = _drive(plant, cmd, 3.0)
    k0 = round(1.0 / plant.control_period)  # a settling second
    seg = p[k0:]
    span = (len(seg) - 1) * plant.control_period
    chords = np.hypot(*np.diff(seg[:, :2], axis=0).T)
    turns = np.diff(seg[:, 2])
    path = np.sum(chords / np.sinc(turns / (2 * np.pi)))  # arc length = chord / sinc(dphi/2)
    return path / span, (seg[-1, 2] - seg[0, 2]) / span, seg


def test_both_kinds_are_plants() -> None:
    for kind in ("mujoco", "kinematic"):
        plant = _solo(kind)
        assert isinstance(plant, Plant)
        assert plant.kind == kind
        assert plant.time == 0.0
        np.testing.assert_allclose(plant.geometry.wheel_radius, [R])
        np.testing.assert_allclose(plant.geometry.half_track, [B])


def test_mujoco_straight_drive_matches_eq1() -> None:
    v, w, seg = _steady((10.0, 10.0))
    assert v == pytest.approx(R / 2 * 20.0, rel=0.01)  # 0.6 m/s
    assert abs(w) < 1e-6
    assert seg[-1, 0] > seg[0, 0] + 1.0  # forward (+x) for positive commands
    assert np.abs(seg[:, 1]).max() < 1e-6  # no drift sideways


def test_mujoco_spin_in_place_matches_eq1() -> None:
    _, w, seg = _steady((-10.0, 10.0))
    assert w == pytest.approx(R / (2 * B) * 20.0, rel=0.01)  # 4 rad/s
    assert np.abs(seg[:, :2]).max() < 1e-4  # stays on the spot


def test_mujoco_arc_matches_eq1() -> None:
    wl, wd = 5.0, 12.0
    v, w, seg = _steady((wl, wd))
    assert v == pytest.approx(R / 2 * (wl + wd), rel=0.01)
    assert w == pytest.approx(R / (2 * B) * (wd - wl), rel=0.01)
    # radius of the circle through the steady poses (least squares)
    x, y = seg[:, 0], seg[:, 1]
    a = np.column_stack([2 * x, 2 * y, np.ones_like(x)])
    cx, cy, c = np.linalg.lstsq(a, x**2 + y**2, rcond=None)[0]
    radius = np.sqrt(c + cx**2 + cy**2)
    assert radius == pytest.approx(B * (wd + wl) / (wd - wl), rel=0.01)


def test_kinematic_arc_is_closed_form() -> None:
    period = 0.25
    plant = KinematicPlant(_solo("kinematic").geometry, np.array([[1.0, -2.0, 0.7]]), period)
    wl, wd = 4.0, 9.0
    plant.step(np.array([[wl, wd]]))
    v = R / 2 * (wl + wd)  # 0.39 m/s
    w = R / (2 * B) * (wd - wl)  # 1.0 rad/s
    phi1 = 0.7 + w * period
    expected = [
        1.0 + v / w * (np.sin(phi1) - np.sin(0.7)),
        -2.0 - v / w * (np.cos(phi1) - np.cos(0.7)),
        phi1,
    ]
    np.testing.assert_allclose(plant.poses()[0], expected, rtol=0, atol=1e-12)
    assert plant.time == period
    np.testing.assert_array_equal(plant.wheel_speeds(), [[wl, wd]])


def test_kinematic_straight_line_is_exact() -> None:
    plant = KinematicPlant(_solo("kinematic").geometry, np.array([[0.0, 0.0, np.pi / 6]]), 0.1)
    plant.step(np.array([[10.0, 10.0]]))
    np.testing.assert_array_equal(plant.poses()[0, 2], np.pi / 6)
    np.testing.assert_allclose(
        plant.poses()[0, :2], 0.06 * np.array([np.cos(np.pi / 6), np.sin(np.pi / 6)]), atol=1e-15
    )
    # w -> 0: a 1e-9 rad/s wheel difference bends the path by O(1e-12) only
    plant2 = KinematicPlant(plant.geometry, np.zeros((1, 3)), 1.0)
    plant2.step(np.array([[10.0, 10.0 + 1e-9]]))
    x, y, phi = plant2.poses()[0]
    v, h = R / 2 * (20.0 + 1e-9), R / (2 * B) * 1e-9
    assert phi == pytest.approx(h, rel=1e-12)
    # series of the arc: x = v T (1 - h^2/6 ...), y = v T h / 2 (1 - h^2/12 ...)
    assert x == pytest.approx(v, rel=1e-15)
    assert y == pytest.approx(v * h / 2, rel=1e-12)


def test_kinematic_is_vectorised_and_wraps() -> None:
    geometry = make_plant(
        "kinematic", ["a", "b"], np.zeros((2, 3)), np.array([27.0, 27.0]), *NO_OBST, DT, 0.1
    ).geometry
    plant = KinematicPlant(geometry, np.array([[0, 0, 3.0], [5, 5, 0]]), 0.1)
    for _ in range(10):
        plant.step(np.array([[-10.0, 10.0], [10.0, 10.0]]))
    phi = plant.poses()[:, 2]
    assert phi[0] == pytest.approx(wrap_angle(np.array(3.0 + 4.0))[()], abs=1e-12)
    assert -np.pi < phi[0] <= np.pi
    np.testing.assert_allclose(plant.poses()[1], [5.6, 5.0, 0.0], atol=1e-12)


def test_wrap_angle_range() -> None:
    a = np.array([np.pi, -np.pi, 3 * np.pi, 0.0, -3.5])
    np.testing.assert_allclose(wrap_angle(a), [np.pi, np.pi, np.pi, 0.0, 2 * np.pi - 3.5])


@pytest.mark.parametrize("kind", ["mujoco", "kinematic"])
def test_commands_beyond_the_limit_are_clipped(kind: str) -> None:
    plant = _solo(kind, wmax=15.0)
    p = _drive(plant, (40.0, 40.0), 2.0)
    k0 = round(1.0 / plant.control_period)
    speed = (p[-1, 0] - p[k0, 0]) / (plant.time - k0 * plant.control_period)
    tol = 1e-12 if kind == "kinematic" else 0.01
    assert speed == pytest.approx(15.0 * R, rel=tol)  # 0.9 m/s
    np.testing.assert_allclose(plant.wheel_speeds(), [[15.0, 15.0]], rtol=tol)


def test_mujoco_pose_reads_qpos_and_wraps() -> None:
    plant = _solo("mujoco", start=(0.5, -0.25, 3.0))
    np.testing.assert_array_equal(plant.poses(), [[0.5, -0.25, 3.0]])
    for _ in range(10):
        plant.step(np.array([[-27.0, 27.0]]))
    assert -np.pi < plant.poses()[0, 2] <= np.pi
    assert plant.time == pytest.approx(1.0)


def test_control_period_must_be_a_whole_number_of_steps() -> None:
    with pytest.raises(ValueError, match="whole multiple"):
        _solo("mujoco", period=0.005)
    with pytest.raises(ValueError, match="whole multiple"):
        _solo("mujoco", period=0.001)
    assert _solo("mujoco", period=0.05).n_substeps == 25


def test_unknown_kind_raises() -> None:
    with pytest.raises(ValueError, match="unknown plant kind 'bullet'"):
        _solo("bullet")


def test_bad_command_shape_raises() -> None:
    plant = _solo("mujoco")
    with pytest.raises(ValueError, match="shape"):
        plant.step(np.zeros(2))
    with pytest.raises(ValueError, match="finite"):
        plant.step(np.array([[np.nan, 0.0]]))


def test_nan_state_raises_physics_error(monkeypatch, tmp_path) -> None:
    monkeypatch.chdir(tmp_path)  # MuJoCo appends its warnings to ./MUJOCO_LOG.TXT
    plant = _solo("mujoco")
    assert isinstance(plant, MujocoPlant)
    plant.step(np.array([[5.0, 5.0]]))
    plant.data.qvel[plant.index.qvel_wheel[0, 0]] = np.nan
    with pytest.raises(
        PhysicsError,
        match=r"t = \[0\.1, 0\.2\] s: mjWARN_BADQVEL x1 \(dof 4, joint solo/left_wheel\)",
    ):
        plant.step(np.array([[5.0, 5.0]]))


def test_exploding_state_raises_physics_error(monkeypatch, tmp_path) -> None:
    monkeypatch.chdir(tmp_path)  # MuJoCo appends its warnings to ./MUJOCO_LOG.TXT
    plant = _solo("mujoco")
    plant.data.qvel[plant.index.qvel_pose[0, 0]] = 1e12
    with pytest.raises(PhysicsError, match="mjWARN_BADQVEL"):
        plant.step(np.zeros((1, 2)))


def test_mujoco_replay_is_bit_exact() -> None:
    rng = np.random.default_rng(7)
    cmds = rng.uniform(-27, 27, size=(20, 1, 2))
    runs = []
    for _ in range(2):
        plant = _solo("mujoco")
        for c in cmds:
            plant.step(c)
        runs.append(plant.poses())
    np.testing.assert_array_equal(runs[0], runs[1])


def test_mujoco_plant_accepts_its_own_model() -> None:
    names = ["leader", "follower1"]
    m, d = compile_scene(
        names, np.array([[0, 0, 0], [-1, 0, 0.0]]), np.array([15, 27.0]), *NO_OBST, DT
    )
    idx = FleetIndex.from_model(m, names, ())
    plant = MujocoPlant(m, d, idx, fleet_geometry(m, names, ()), 0.02)
    plant.step(np.array([[10.0, 10.0], [-10.0, 10.0]]))
    assert plant.time == pytest.approx(0.02)
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, "follower1/left") == 2
    assert plant.wheel_speeds()[1, 0] < 0 < plant.wheel_speeds()[1, 1]
