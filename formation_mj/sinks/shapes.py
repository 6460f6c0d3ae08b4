"""Run sinks: the Rerun recording, the MCAP log and the paper's figures.

Each sink module imports its heavy library (rerun, mcap + protobuf,
matplotlib) inside its functions, so ``formation-mj run --no-rrd --no-mcap
--no-figures`` never imports any of them. This module holds what they share
and imports only numpy and mujoco (which the run has loaded anyway):

* :func:`scene_shapes` — the robots' visual geoms and the obstacles' heights
  read back from the compiled MJCF model (one source of truth: no size is
  re-declared here);
* :func:`recording_id` — a deterministic id for a run (scenario, plant, seed);
* :data:`ROBOT_COLORS` — one colour per robot, the same in every sink.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from formation_mj.world.diffdrive import BASE, BUMPER, scoped

if TYPE_CHECKING:
    from formation_mj.scenario import Scenario
    from formation_mj.simulation import Prepared

#: Robot colours as 8-bit RGB (leader first), cycled for larger fleets; the
#: matplotlib "tab10" blue, orange, green, red, purple, brown.
ROBOT_COLORS: tuple[tuple[int, int, int], ...] = (
    (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
    (140, 86, 75),
)


def robot_color(i: int) -> tuple[int, int, int]:
    """RGB colour (0-255) of robot ``i`` (0 = leader)."""
    return ROBOT_COLORS[i % len(ROBOT_COLORS)]


def recording_id(sc: Scenario) -> str:
    """Deterministic id of a run: ``"<scenario>-<plant>-seed<seed>"``."""
    return f"{sc.name}-{sc.plant}-seed{sc.seed}"


@dataclass(frozen=True)
class VisualGeom:
    """One primitive of a robot's body, in the robot frame.

    The robot frame has its origin on the floor under the wheel axle centre,
    x forward, z up: the pose (x, y, phi) of the run places it in the world.

    Attributes
    ----------
    name : geom name without the robot prefix (:data:`~formation_mj.world.diffdrive.CHASSIS`,
        :data:`~formation_mj.world.diffdrive.BUMPER` ...).
    kind : ``"cylinder"`` (axis along the geom's local z) or ``"box"``.
    center : (3,) position in the robot frame [m].
    quat_xyzw : (4,) orientation in the robot frame (x, y, z, w).
    size : for a cylinder (radius, length) [m]; for a box its full
        extents (x, y, z) [m].
    rgba : (4,) colour, components in 0..1.
    """

    name: str
    kind: str
    center: np.ndarray
    quat_xyzw: np.ndarray
    size: np.ndarray
    rgba: np.ndarray


@dataclass(frozen=True)
class SceneShapes:
    """What the sinks draw, read from the compiled model.

    Attributes
    ----------
    body : the robot's visual geoms (chassis, heading marker, tyres) and its
        bumper (the collision footprint), in the robot frame. Every robot is
        the same MJCF model, so one list serves all.
    obstacle_height : (m,) height of each obstacle cylinder [m] (its base on the floor).
    obstacle_rgba : (m, 4) obstacle colours, components in 0..1.
    """

    body: tuple[VisualGeom, ...]
    obstacle_height: np.ndarray
    obstacle_rgba: np.ndarray


def _model(prep: Prepared):  # -> mujoco.MjModel
    """The compiled scene: the MuJoCo plant's own model, or compiled again.

    The kinematic plant keeps no model, so the scene is compiled once more
    from the same inputs as :func:`formation_mj.simulation.prepare` (~20 ms).
    Start poses do not matter for shapes, so all robots stand at the origin.
    """
    model = getattr(prep.plant, "model", None)
    if model is not None:
        return model
    from formation_mj.world.scene import compile_scene

    g = prep.geometry
    model, _ = compile_scene(g.robot_names, np.zeros((g.n_robots, 3)), g.wheel_speed_max,
                             g.obstacle_centers, g.obstacle_radii,
                             prep.scenario.physics.timestep)
    return model


def scene_shapes(prep: Prepared) -> SceneShapes:
    """Read the robot body and the obstacle heights from the compiled model.

    The body is the leader's subtree with every joint at zero (so the robot
    frame is the world frame): its visual geoms (group 2) and the bumper,
    i.e. everything but the wheel collision spheres.
    """
    import mujoco

    model = _model(prep)
    g = prep.geometry
    data = mujoco.MjData(model)
    data.qpos[:] = 0.0
    mujoco.mj_kinematics(model, data)
    prefix = scoped(g.robot_names[0], "")
    base = model.body(scoped(g.robot_names[0], BASE)).id
    body: list[VisualGeom] = []
    for gid in range(model.ngeom):
        name = model.geom(gid).name
        b = int(model.geom_bodyid[gid])
        if not name.startswith(prefix) or not (b == base or model.body_parentid[b] == base):
            continue
        short = name[len(prefix):]
        if int(model.geom_group[gid]) != 2 and short != BUMPER:
            continue
        gtype = int(model.geom_type[gid])
        size = model.geom_size[gid]
        if gtype == mujoco.mjtGeom.mjGEOM_CYLINDER:
            kind, extent = "cylinder", np.array([size[0], 2.0 * size[1]])
        elif gtype == mujoco.mjtGeom.mjGEOM_BOX:
            kind, extent = "box", 2.0 * np.asarray(size, dtype=float)
        else:
            continue
        quat_wxyz = np.empty(4)
        mujoco.mju_mat2Quat(quat_wxyz, data.geom_xmat[gid])
        mat = int(model.geom_matid[gid])
        rgba = model.mat_rgba[mat] if mat >= 0 else model.geom_rgba[gid]
        body.append(VisualGeom(short, kind, data.geom_xpos[gid].copy(),
                               np.roll(quat_wxyz, -1), extent, np.array(rgba, dtype=float)))
    heights = np.empty(g.n_obstacles)
    colors = np.empty((g.n_obstacles, 4))
    for k, o in enumerate(g.obstacle_names):
        gid = model.geom(o).id
        heights[k] = 2.0 * model.geom_size[gid, 1]
        mat = int(model.geom_matid[gid])
        colors[k] = model.mat_rgba[mat] if mat >= 0 else model.geom_rgba[gid]
    return SceneShapes(tuple(body), heights, colors)


def yaw_quaternions(phi: np.ndarray) -> np.ndarray:
    """Quaternions (x, y, z, w) of rotations by ``phi`` [rad] about z, shape (..., 4)."""
    phi = np.asarray(phi, dtype=float)
    q = np.zeros((*phi.shape, 4))
    q[..., 2] = np.sin(0.5 * phi)
    q[..., 3] = np.cos(0.5 * phi)
    return q
