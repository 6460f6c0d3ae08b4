"""The MJCF robot and scene: names, warnings, geometry read back, contact bits."""

from __future__ import annotations

import itertools

import mujoco
import numpy as np
import pytest

from formation_mj.world.diffdrive import START_KEY, model_dir, robot_xml, scene_xml
from formation_mj.world.scene import (
    FleetIndex,
    build_scene,
    compile_scene,
    fleet_geometry,
    obstacle_names,
)

NAMES = ("leader", "follower1", "follower2")
STARTS = np.array([[0.0, 0.0, 0.3], [-0.8, 0.4, 0.0], [-0.8, -0.4, -2.0]])
WMAX = np.array([15.0, 27.0, 27.0])
OBST_C = np.array([[1.5, 0.2], [2.5, -0.6]])
OBST_R = np.array([0.2, 0.35])
DT = 0.002


@pytest.fixture(scope="module")
def scene() -> tuple[mujoco.MjModel, mujoco.MjData]:
    return compile_scene(NAMES, STARTS, WMAX, OBST_C, OBST_R, DT)


def _warnings(d: mujoco.MjData) -> int:
    return sum(d.warning[i].number for i in range(int(mujoco.mjtWarning.mjNWARNING)))


def test_model_dir_holds_the_robot() -> None:
    assert (model_dir() / "diffdrive" / "diffdrive.xml").is_file()
    assert robot_xml().is_file() and scene_xml().is_file()


@pytest.mark.parametrize("path", [robot_xml(), scene_xml()], ids=["diffdrive", "scene"])
def test_files_load_and_everything_is_named(path) -> None:
    m = mujoco.MjModel.from_xml_path(str(path))
    assert m.nu == 2 and m.njnt == 6
    for objtype, count in [
        (mujoco.mjtObj.mjOBJ_BODY, m.nbody),
        (mujoco.mjtObj.mjOBJ_JOINT, m.njnt),
        (mujoco.mjtObj.mjOBJ_GEOM, m.ngeom),
        (mujoco.mjtObj.mjOBJ_ACTUATOR, m.nu),
    ]:
        for i in range(count):
            assert mujoco.mj_id2name(m, objtype, i), f"unnamed {objtype.name} {i} in {path.name}"


def test_built_scene_is_named_and_prefixed(scene) -> None:
    m, _ = scene
    for i in range(m.nbody):
        assert m.body(i).name
    for i in range(m.ngeom):
        assert m.geom(i).name
    for i in range(m.nu):
        assert m.actuator(i).name
    assert m.body("follower1/base").id > 0
    assert m.actuator("follower2/right").id == 5
    assert m.body("obstacle2").geomnum[0] == 1
    assert m.geom("obstacle2").bodyid[0] == m.body("obstacle2").id
    assert m.opt.timestep == DT
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC


def test_start_keyframe_places_robots(scene) -> None:
    m, d = scene
    idx = FleetIndex.from_model(m, NAMES, obstacle_names(2))
    np.testing.assert_array_equal(d.qpos[idx.qpos_pose], STARTS)
    np.testing.assert_array_equal(m.key(START_KEY).qpos[idx.qpos_pose], STARTS)
    # world pose of the base equals the qpos pose; wheels just touch z = 0
    for i, name in enumerate(NAMES):
        np.testing.assert_allclose(d.xpos[m.body(f"{name}/base").id, :2], STARTS[i, :2])
        for side in ("left", "right"):
            g = m.geom(f"{name}/{side}_wheel").id
            assert d.geom_xpos[g, 2] - m.geom_size[g, 0] == pytest.approx(0.0, abs=1e-12)


def test_random_commands_for_one_second_give_no_warning() -> None:
    m, d = compile_scene(NAMES, STARTS, WMAX, OBST_C, OBST_R, DT)
    rng = np.random.default_rng(1234)
    lo, hi = m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1]
    for k in range(round(1.0 / DT)):
        if k % 25 == 0:
            d.ctrl[:] = rng.uniform(1.2 * lo, 1.2 * hi)
        mujoco.mj_step(m, d)
    assert _warnings(d) == 0
    assert np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()
    assert d.time == pytest.approx(1.0)


def test_fleet_geometry_reads_the_model(scene) -> None:
    m, _ = scene
    g = fleet_geometry(m, NAMES, obstacle_names(2))
    assert g.robot_names == NAMES and g.obstacle_names == ("obstacle1", "obstacle2")
    np.testing.assert_allclose(g.wheel_radius, 0.06, rtol=0, atol=1e-15)
    np.testing.assert_allclose(g.half_track, 0.15, rtol=0, atol=1e-15)
    np.testing.assert_allclose(g.footprint_radius, 0.18, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(g.wheel_speed_max, [15.0, 27.0, 27.0])
    np.testing.assert_allclose(g.obstacle_centers, OBST_C, rtol=0, atol=1e-15)
    np.testing.assert_allclose(g.obstacle_radii, OBST_R, rtol=0, atol=1e-15)
    assert g.entity_names == (*NAMES, "obstacle1", "obstacle2")
    np.testing.assert_array_equal(m.actuator_ctrlrange[m.actuator("leader/left").id], [-15, 15])


def test_index_maps_geoms_to_entities(scene) -> None:
    m, _ = scene
    idx = FleetIndex.from_model(m, NAMES, obstacle_names(2))
    assert idx.geom_entity.shape == (m.ngeom,)
    assert idx.geom_entity[m.geom("follower1/bumper").id] == 1
    assert idx.geom_entity[m.geom("obstacle2").id] == 4
    assert (idx.geom_entity >= 0).sum() == 5
    assert idx.geom_entity[m.geom("floor").id] == -1
    assert idx.geom_entity[m.geom("leader/left_wheel").id] == -1
    np.testing.assert_array_equal(idx.actuator, [[0, 1], [2, 3], [4, 5]])
    assert m.jnt_dofadr[m.joint("follower2/right_wheel").id] == idx.qvel_wheel[2, 1]


def test_bumper_encloses_wheels_and_clears_the_floor(scene) -> None:
    m, d = scene
    g = fleet_geometry(m, NAMES, obstacle_names(2))
    for i, name in enumerate(NAMES):
        half_width = m.geom_size[m.geom(f"{name}/left_tyre").id, 1]
        assert half_width == pytest.approx(0.0125)
        assert g.footprint_radius[i] >= g.half_track[i] + half_width
        bumper = m.geom(f"{name}/bumper").id
        bottom = d.geom_xpos[bumper, 2] - m.geom_size[bumper, 1]
        assert bottom == pytest.approx(0.05, abs=1e-12)  # 5 cm above the floor
        assert d.geom_xpos[bumper, 2] + m.geom_size[bumper, 1] < 0.3  # under the obstacle top


def test_only_wheels_touch_the_floor_at_rest() -> None:
    m, d = compile_scene(NAMES, STARTS, WMAX, OBST_C, OBST_R, DT)
    for _ in range(250):
        mujoco.mj_step(m, d)
    floor = m.geom("floor").id
    touching = {
        m.geom(int(g)).name
        for pair in d.contact.geom[: d.ncon]
        for g in pair
        if floor in pair and g != floor
    }
    assert touching == {f"{n}/{s}_wheel" for n in NAMES for s in ("left", "right")}
    assert d.ncon == 2 * len(NAMES)
    # at rest the wheels sink less than 0.1 mm: rolling radius within 0.1 % of r
    assert (-d.contact.dist[: d.ncon] < 1e-4).all()


def _collides(m: mujoco.MjModel, g1: int, g2: int) -> bool:
    return bool(
        (m.geom_contype[g1] & m.geom_conaffinity[g2])
        or (m.geom_contype[g2] & m.geom_conaffinity[g1])
    )


def test_contact_bits(scene) -> None:
    m, _ = scene
    floor = m.geom("floor").id
    wheel = m.geom("leader/left_wheel").id
    wheel2 = m.geom("follower1/right_wheel").id
    bumper = m.geom("leader/bumper").id
    bumper2 = m.geom("follower1/bumper").id
    obst = m.geom("obstacle1").id
    obst2 = m.geom("obstacle2").id
    allowed = {
        frozenset((floor, wheel)),
        frozenset((floor, wheel2)),
        frozenset((bumper, bumper2)),
        frozenset((bumper, obst)),
        frozenset((bumper, obst2)),
        frozenset((bumper2, obst)),
        frozenset((bumper2, obst2)),
    }
    named = [floor, wheel, wheel2, bumper, bumper2, obst, obst2]
    for g1, g2 in itertools.combinations(named, 2):
        assert _collides(m, g1, g2) == (frozenset((g1, g2)) in allowed), (
            f"{m.geom(g1).name} vs {m.geom(g2).name}"
        )
    # visual geoms never collide
    for g in range(m.ngeom):
        if m.geom_group[g] == 2:
            assert m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0, m.geom(g).name


def test_actuator_limits_are_consistent(scene) -> None:
    """forcerange under the traction limit; free wheel not chattering when saturated."""
    m, _ = scene
    a = m.actuator("leader/left").id
    kv = m.actuator_gainprm[a, 0]
    assert kv == pytest.approx(5.0)
    assert m.actuator_biasprm[a, 2] == pytest.approx(-kv)
    jnt = m.actuator_trnid[a, 0]
    dof = m.jnt_dofadr[jnt]
    body = m.jnt_bodyid[jnt]
    wheel_inertia = m.body_inertia[body, 1] + m.dof_armature[dof]  # about the hinge (y)
    # explicit update of a clamped free wheel: deadbeat when kv dt / I <= 1
    assert kv * m.opt.timestep / wheel_inertia <= 1.0
    robot_mass = m.body_subtreemass[m.body("leader/base").id]
    assert robot_mass == pytest.approx(2.2)
    g = fleet_geometry(m, NAMES, obstacle_names(2))
    mu = m.geom_friction[m.geom("leader/left_wheel").id, 0]
    traction = mu * robot_mass * 9.81 / 2 * g.wheel_radius[0]  # [N m] per wheel
    assert m.actuator_forcerange[a, 1] < traction
    assert m.actuator_forcerange[a, 1] > 0.9 * traction


def test_build_scene_returns_a_spec_and_validates() -> None:
    spec = build_scene(["solo"], np.zeros((1, 3)), np.array([10.0]), np.zeros((0, 2)), [], DT)
    assert isinstance(spec, mujoco.MjSpec)
    m = spec.compile()
    assert m.nu == 2 and m.nkey == 1
    with pytest.raises(ValueError, match="starts"):
        build_scene(["a", "b"], np.zeros((1, 3)), np.ones(2), np.zeros((0, 2)), [], DT)
    with pytest.raises(ValueError, match="unique"):
        build_scene(["a", "a"], np.zeros((2, 3)), np.ones(2), np.zeros((0, 2)), [], DT)
    with pytest.raises(ValueError, match="wheel_speed_max"):
        build_scene(["a"], np.zeros((1, 3)), np.zeros(1), np.zeros((0, 2)), [], DT)
    with pytest.raises(ValueError, match="radii"):
        build_scene(["a"], np.zeros((1, 3)), np.ones(1), np.zeros((2, 2)), [0.1], DT)
