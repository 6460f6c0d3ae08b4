"""Compose the MuJoCo scene and read geometry and limits back from it.

The robot is ``models/diffdrive/diffdrive.xml`` and the world (floor, light,
the ``obstacle`` default class) is ``models/diffdrive/scene.xml``; this module
assembles them with :class:`mujoco.MjSpec` and never writes XML by hand:

1. ``scene.xml`` is loaded and the one robot it includes for standalone
   viewing is deleted (body ``base`` with its subtree, and its actuators), so
   the compiler options (``option`` of ``diffdrive.xml``: implicitfast,
   elliptic cones) and the world come from the MJCF files.
2. ``diffdrive.xml`` is attached once per robot, on a frame at the world
   origin, with the prefix ``f"{name}/"`` (bodies ``leader/base``, joints
   ``leader/x``, actuators ``follower1/left`` ...).
3. Each robot's actuator ``ctrlrange`` is set to ``±wheel_speed_max[i]``.
4. Each obstacle is its own static body ``obstacle{k}`` (1-based) holding one
   cylinder geom ``obstacle{k}`` of class ``obstacle``, standing on the floor.
5. **Start pose: a keyframe named** ``"start"`` (:data:`START_KEY`). The
   planar slide joints are expressed in world axes (robot frames sit at the
   origin with identity orientation), so ``qpos[x], qpos[y], qpos[yaw]`` *are*
   the world pose (x [m], y [m], phi [rad]); the keyframe sets them and puts
   ``z`` and the wheel angles at 0, i.e. wheels just touching the floor.
   :func:`compile_scene` resets the data to that keyframe and calls
   ``mj_forward``. ``mj_resetData`` without the keyframe would put every
   robot at the origin.

:func:`fleet_geometry` is the project's one source of truth for wheel radius,
half track, footprint radius, wheel speed limits and obstacles.
:class:`FleetIndex` holds the index arrays the hot path uses instead of
named access.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from formation_mj.world.diffdrive import (
    ACTUATORS,
    BASE,
    BUMPER,
    OBSTACLE_CLASS,
    POSE_JOINTS,
    START_KEY,
    WHEELS,
    Z_JOINT,
    robot_xml,
    scene_xml,
    scoped,
)
from formation_mj.world.geometry import FleetGeometry


def obstacle_names(n_obstacles: int) -> tuple[str, ...]:
    """Names of the obstacles, 1-based as in the paper: ``("obstacle1", ...)``."""
    return tuple(f"obstacle{k}" for k in range(1, n_obstacles + 1))


def _validated(
    robot_names: Sequence[str],
    starts: np.ndarray,
    wheel_speed_max: np.ndarray,
    obstacle_centers: np.ndarray,
    obstacle_radii: np.ndarray,
    timestep: float,
    obstacle_height: float,
) -> tuple[tuple[str, ...], np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    names = tuple(robot_names)
    n = len(names)
    if n == 0:
        raise ValueError("at least one robot is needed")
    if len(set(names)) != n:
        raise ValueError(f"robot names must be unique, got {names}")
    for name in names:
        if not name or "/" in name or name.startswith("obstacle"):
            raise ValueError(f"invalid robot name {name!r} (empty, contains '/' or 'obstacle*')")
    starts = np.asarray(starts, dtype=float)
    if starts.shape != (n, 3) or not np.isfinite(starts).all():
        raise ValueError(f"starts must be finite with shape ({n}, 3), got {starts.shape}")
    wmax = np.asarray(wheel_speed_max, dtype=float)
    if wmax.shape != (n,) or not (np.isfinite(wmax).all() and (wmax > 0).all()):
        raise ValueError(f"wheel_speed_max must be positive with shape ({n},), got {wmax}")
    centers = np.asarray(obstacle_centers, dtype=float).reshape(-1, 2)
    radii = np.asarray(obstacle_radii, dtype=float).reshape(-1)
    if centers.shape[0] != radii.shape[0]:
        raise ValueError(f"{centers.shape[0]} obstacle centres but {radii.shape[0]} obstacle radii")
    if not (np.isfinite(centers).all() and np.isfinite(radii).all() and (radii > 0).all()):
        raise ValueError("obstacle centres must be finite and radii positive")
    if not (np.isfinite(timestep) and timestep > 0):
        raise ValueError(f"timestep must be positive, got {timestep}")
    if not (np.isfinite(obstacle_height) and obstacle_height > 0):
        raise ValueError(f"obstacle_height must be positive, got {obstacle_height}")
    return names, starts, wmax, centers, radii


def _start_qpos(robot: mujoco.MjSpec, starts: np.ndarray) -> np.ndarray:
    """Full-scene qpos [m, rad] for the start poses.

    The robots are the only bodies with joints and are attached in order, so
    the scene qpos is the robot's qpos0 tiled n times; the robot's own layout
    is read from a compiled copy of the robot file (obstacles are static).
    """
    rm = robot.compile()
    adr = [rm.jnt_qposadr[rm.joint(j).id] for j in POSE_JOINTS]
    qpos = np.tile(rm.qpos0, (starts.shape[0], 1))
    qpos[:, adr] = starts
    return qpos.reshape(-1)


@functools.cache
def default_wheel_friction() -> float:
    """The wheels' sliding friction as the robot MJCF declares it (read from the file)."""
    model = mujoco.MjModel.from_xml_path(str(robot_xml()))
    return float(model.geom_friction[model.geom(WHEELS[0]).id, 0])


@dataclass(frozen=True)
class PhysicalVariation:
    """Per-robot physical variation the MuJoCo plant applies (``[noise]``).

    Attributes
    ----------
    wheel_friction : ndarray, shape (n,)
        Sliding friction coefficient of both wheels' collision geoms
        (the MJCF default is 2); the wheels have contact priority, so theirs
        is the wheel-floor friction.
    payload_mass : ndarray, shape (n,)
        Mass added to the chassis [kg]; the chassis inertia is scaled by the
        same factor (a payload distributed like the chassis).
    """

    wheel_friction: np.ndarray
    payload_mass: np.ndarray


def build_scene(
    robot_names: Sequence[str],
    starts: np.ndarray,
    wheel_speed_max: np.ndarray,
    obstacle_centers: np.ndarray,
    obstacle_radii: np.ndarray,
    timestep: float,
    obstacle_height: float = 0.3,
    variation: PhysicalVariation | None = None,
) -> mujoco.MjSpec:
    """Assemble the scene as an :class:`mujoco.MjSpec` (not compiled).

    Parameters
    ----------
    robot_names : sequence of str, length n
        Robot names, used as prefixes ``f"{name}/"``; index 0 is the leader.
    starts : ndarray, shape (n, 3)
        Start poses [x m, y m, phi rad], stored in the keyframe ``"start"``.
    wheel_speed_max : ndarray, shape (n,)
        Wheel speed limit of each robot [rad/s], set as actuator ctrlrange
        ``±wheel_speed_max[i]`` on both wheels.
    obstacle_centers : ndarray, shape (m, 2)
        Obstacle cylinder axes in the plane [m].
    obstacle_radii : ndarray, shape (m,)
        Obstacle cylinder radii [m].
    timestep : float
        Physics timestep [s], written to ``option.timestep``.
    obstacle_height : float, optional
        Height of the obstacle cylinders [m], standing on the floor; must
        exceed the bumper top (0.15 m) to be hit. Default 0.3.
    variation : PhysicalVariation, optional
        Per-robot wheel friction and payload; default: the model's values.

    Returns
    -------
    mujoco.MjSpec
        The scene; compile it with ``spec.compile()`` and reset to keyframe
        :data:`START_KEY`, or use :func:`compile_scene`.
    """
    names, starts, wmax, centers, radii = _validated(
        robot_names,
        starts,
        wheel_speed_max,
        obstacle_centers,
        obstacle_radii,
        timestep,
        obstacle_height,
    )
    spec = mujoco.MjSpec.from_file(str(scene_xml()))
    # Remove the robot scene.xml includes for standalone viewing.
    spec.delete(spec.body(BASE))
    for actuator in list(spec.actuators):
        spec.delete(actuator)
    for sensor in list(spec.sensors):
        spec.delete(sensor)
    for key in list(spec.keys):
        spec.delete(key)
    # Attaching one child spec several times needs deep copies.
    spec.copy_during_attach = True

    robot = mujoco.MjSpec.from_file(str(robot_xml()))
    for name, limit in zip(names, wmax, strict=True):
        frame = spec.worldbody.add_frame(name=f"{name}/mount")
        spec.attach(robot, frame=frame, prefix=f"{name}/")
        for act in ACTUATORS:
            spec.actuator(scoped(name, act)).ctrlrange = [-float(limit), float(limit)]
    if variation is not None:
        for i, name in enumerate(names):
            for wheel in WHEELS:
                geom = spec.geom(scoped(name, wheel))
                friction = list(geom.friction)
                friction[0] = float(variation.wheel_friction[i])
                geom.friction = friction
            base = spec.body(scoped(name, BASE))
            scale = (base.mass + float(variation.payload_mass[i])) / base.mass
            base.mass = base.mass * scale
            base.inertia = [float(v) * scale for v in base.inertia]

    # After attaching: MuJoCo logs an attach conflict when the parent's
    # timestep already differs from the robot file's.
    spec.option.timestep = float(timestep)
    obstacle_class = spec.find_default(OBSTACLE_CLASS)
    half_height = 0.5 * float(obstacle_height)
    for name, (cx, cy), radius in zip(obstacle_names(len(radii)), centers, radii, strict=True):
        body = spec.worldbody.add_body(name=name, pos=[float(cx), float(cy), half_height])
        body.add_geom(
            default=obstacle_class,
            name=name,
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[float(radius), half_height, 0.0],
        )

    spec.add_key(name=START_KEY, time=0.0, qpos=_start_qpos(robot, starts).tolist())
    return spec


def compile_scene(
    robot_names: Sequence[str],
    starts: np.ndarray,
    wheel_speed_max: np.ndarray,
    obstacle_centers: np.ndarray,
    obstacle_radii: np.ndarray,
    timestep: float,
    obstacle_height: float = 0.3,
    variation: PhysicalVariation | None = None,
) -> tuple[mujoco.MjModel, mujoco.MjData]:
    """Build and compile the scene; the data is at the start poses.

    Parameters are those of :func:`build_scene`.

    Returns
    -------
    model : mujoco.MjModel
    data : mujoco.MjData
        Reset to keyframe :data:`START_KEY`, ``mj_forward`` done.
    """
    spec = build_scene(
        robot_names,
        starts,
        wheel_speed_max,
        obstacle_centers,
        obstacle_radii,
        timestep,
        obstacle_height,
        variation,
    )
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key(START_KEY).id)
    mujoco.mj_forward(model, data)
    index = FleetIndex.from_model(model, robot_names, obstacle_names(len(obstacle_radii)))
    placed = data.qpos[index.qpos_pose]
    expected = np.asarray(starts, dtype=float)
    if not np.allclose(placed, expected, rtol=0.0, atol=1e-12):
        raise RuntimeError(f"start keyframe misplaced the robots: {placed} != {expected}")
    return model, data


@dataclass(frozen=True)
class FleetIndex:
    """Index arrays into a compiled scene, for vectorised access.

    Attributes
    ----------
    robot_names : tuple[str, ...]
        Robots, in entity order 0..n-1.
    obstacle_names : tuple[str, ...]
        Obstacles, entity order n..n+m-1.
    qpos_pose : ndarray of int, shape (n, 3)
        qpos addresses of the joints x [m], y [m], yaw [rad] of each robot.
    qpos_z : ndarray of int, shape (n,)
        qpos address of the vertical slide z [m] of each robot.
    qvel_pose : ndarray of int, shape (n, 3)
        qvel (dof) addresses of x, y [m/s] and yaw [rad/s] of each robot.
    qvel_wheel : ndarray of int, shape (n, 2)
        qvel (dof) addresses of the [left, right] wheel hinges [rad/s].
    actuator : ndarray of int, shape (n, 2)
        Actuator ids [left, right] (index into ``data.ctrl``).
    geom_entity : ndarray of int, shape (ngeom,)
        Entity of each geom: robot i for its ``bumper`` geom, n + k for
        obstacle geom k, -1 for every other geom (floor, wheels, visuals).
    """

    robot_names: tuple[str, ...]
    obstacle_names: tuple[str, ...]
    qpos_pose: np.ndarray
    qpos_z: np.ndarray
    qvel_pose: np.ndarray
    qvel_wheel: np.ndarray
    actuator: np.ndarray
    geom_entity: np.ndarray

    @classmethod
    def from_model(
        cls,
        model: mujoco.MjModel,
        robot_names: Sequence[str],
        obstacle_names: Sequence[str],
    ) -> FleetIndex:
        """Look every address up by name once.

        Parameters
        ----------
        model : mujoco.MjModel
            A scene compiled from :func:`build_scene`.
        robot_names, obstacle_names : sequence of str
            Entity names, in entity order.
        """
        robots = tuple(robot_names)
        obstacles = tuple(obstacle_names)

        def jid(name: str) -> int:
            return model.joint(name).id

        qpos_pose = np.array(
            [[model.jnt_qposadr[jid(scoped(r, j))] for j in POSE_JOINTS] for r in robots],
            dtype=np.intp,
        ).reshape(-1, 3)
        qpos_z = np.array([model.jnt_qposadr[jid(scoped(r, Z_JOINT))] for r in robots],
                          dtype=np.intp)
        qvel_pose = np.array(
            [[model.jnt_dofadr[jid(scoped(r, j))] for j in POSE_JOINTS] for r in robots],
            dtype=np.intp,
        ).reshape(-1, 3)
        qvel_wheel = np.array(
            [[model.jnt_dofadr[jid(scoped(r, w))] for w in WHEELS] for r in robots],
            dtype=np.intp,
        ).reshape(-1, 2)
        actuator = np.array(
            [[model.actuator(scoped(r, a)).id for a in ACTUATORS] for r in robots],
            dtype=np.intp,
        ).reshape(-1, 2)
        geom_entity = np.full(model.ngeom, -1, dtype=np.intp)
        for i, r in enumerate(robots):
            geom_entity[model.geom(scoped(r, BUMPER)).id] = i
        for k, o in enumerate(obstacles):
            geom_entity[model.geom(o).id] = len(robots) + k
        for arr in (qpos_pose, qpos_z, qvel_pose, qvel_wheel, actuator, geom_entity):
            arr.setflags(write=False)
        return cls(
            robots, obstacles, qpos_pose, qpos_z, qvel_pose, qvel_wheel, actuator, geom_entity
        )

    @property
    def n_robots(self) -> int:
        return len(self.robot_names)

    @property
    def n_obstacles(self) -> int:
        return len(self.obstacle_names)


def wheel_accel_max(model: mujoco.MjModel, robot_names: Sequence[str]) -> np.ndarray:
    """The wheel acceleration each robot's actuators give driving straight [rad/s²].

    Both wheels at their torque limit τ_max = gear · forcerange accelerate
    the generalised velocity s = (ẋ = r, left wheel = 1, right wheel = 1)
    per unit wheel speed, whose inertia is sᵀ M s (M the joint-space inertia
    at ``qpos0``: the robot's mass with its payload times r², both wheels'
    spin inertia with the rotor armature); so α = 2 τ_max / (sᵀ M s). With
    the shipped model (2.2 kg, r = 0.06 m, armature 0.01 kg m², τ_max =
    1.2 N m): 2.4 / 0.0283 = 84.9 rad/s², what the MuJoCo plant's wheels
    are measured to reach. Joint damping and the velocity servo's gain only
    lower it; a robot turning on the spot meets less inertia per wheel, so
    this is the bound for every motion. ``inf`` for an actuator without a
    force limit.
    """
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    out = np.empty(len(robot_names))
    for i, r in enumerate(robot_names):
        s = np.zeros(model.nv)
        radius = model.geom_size[model.geom(scoped(r, WHEELS[0])).id, 0]
        s[model.jnt_dofadr[model.joint(scoped(r, POSE_JOINTS[0])).id]] = radius
        for w in WHEELS:
            s[model.jnt_dofadr[model.joint(scoped(r, w)).id]] = 1.0
        torque = np.inf
        for a in ACTUATORS:
            act = model.actuator(scoped(r, a)).id
            if model.actuator_forcelimited[act]:
                limit = abs(model.actuator_gear[act, 0]) * min(
                    abs(model.actuator_forcerange[act, 0]), abs(model.actuator_forcerange[act, 1]))
                torque = min(torque, limit)
        ms = np.zeros(model.nv)
        mujoco.mj_mulM(model, data, ms, s)
        out[i] = 2.0 * torque / float(s @ ms)
    return out


def fleet_geometry(
    model: mujoco.MjModel,
    robot_names: Sequence[str],
    obstacle_names: Sequence[str],
) -> FleetGeometry:
    """Read geometry and wheel limits from the compiled model.

    Parameters
    ----------
    model : mujoco.MjModel
        A scene compiled from :func:`build_scene`.
    robot_names : sequence of str, length n
        Robot names (prefixes), index 0 the leader.
    obstacle_names : sequence of str, length m
        Obstacle names (body and geom), e.g. :func:`obstacle_names` (m).

    Returns
    -------
    FleetGeometry
        ``wheel_radius`` [m] = ``geom_size[0]`` of the wheel geoms,
        ``half_track`` b [m] = half the y distance between the wheel bodies,
        ``footprint_radius`` [m] = ``geom_size[0]`` of ``{name}/bumper``,
        ``wheel_speed_max`` [rad/s] = upper ``actuator_ctrlrange``,
        obstacle centres [m] = body + geom position, radii [m] = ``geom_size[0]``,
        ``bumper_height`` [m] = z of ``{name}/bumper`` at ``qpos0``,
        ``wheel_accel_max`` [rad/s²] from the joint-space inertia
        (:func:`wheel_accel_max`).

    Raises
    ------
    ValueError
        If the two wheels of a robot differ in radius or limit, or a
        ctrlrange is not symmetric.
    """
    robots = tuple(robot_names)
    obstacles = tuple(obstacle_names)
    n = len(robots)
    wheel_radius = np.empty(n)
    half_track = np.empty(n)
    footprint = np.empty(n)
    wmax = np.empty(n)
    for i, r in enumerate(robots):
        radii = [model.geom_size[model.geom(scoped(r, w)).id, 0] for w in WHEELS]
        if not np.isclose(radii[0], radii[1], rtol=1e-12, atol=0.0):
            raise ValueError(f"{r}: left and right wheel radii differ: {radii}")
        wheel_radius[i] = radii[0]
        y_left = model.body_pos[model.body(scoped(r, WHEELS[0])).id, 1]
        y_right = model.body_pos[model.body(scoped(r, WHEELS[1])).id, 1]
        half_track[i] = 0.5 * (y_left - y_right)
        footprint[i] = model.geom_size[model.geom(scoped(r, BUMPER)).id, 0]
        ranges = np.array(
            [model.actuator_ctrlrange[model.actuator(scoped(r, a)).id] for a in ACTUATORS]
        )
        if not (np.allclose(ranges[:, 0], -ranges[:, 1]) and np.isclose(*ranges[:, 1])):
            raise ValueError(f"{r}: wheel ctrlranges must be symmetric and equal, got {ranges}")
        wmax[i] = ranges[0, 1]
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)  # at qpos0; the planar joints keep z
    bumper_z = np.array([data.geom_xpos[model.geom(scoped(r, BUMPER)).id, 2] for r in robots])
    accel = wheel_accel_max(model, robots)
    m = len(obstacles)
    centers = np.empty((m, 2))
    obstacle_radii = np.empty(m)
    for k, o in enumerate(obstacles):
        g = model.geom(o).id
        body = model.geom_bodyid[g]
        centers[k] = model.body_pos[body, :2] + model.geom_pos[g, :2]
        obstacle_radii[k] = model.geom_size[g, 0]
    return FleetGeometry(
        robot_names=robots,
        wheel_radius=wheel_radius,
        half_track=half_track,
        footprint_radius=footprint,
        wheel_speed_max=wmax,
        obstacle_names=obstacles,
        obstacle_centers=centers,
        obstacle_radii=obstacle_radii,
        bumper_height=bumper_z,
        wheel_accel_max=accel,
    )
