"""``run.mcap``: the run streamed in Foxglove's protobuf schemas while it happens.

:class:`McapSink` is a :class:`~formation_mj.simulation.StepObserver`. Every
topic gets one message per control step, with ``log_time = publish_time =``
the simulated time of the step [ns] and the sequence number = the step index.
Every ``chunk_period`` of simulated time (1 s by default) the sink serializes
the steps since the last chunk straight from the
:class:`~formation_mj.simulation.Record` (which ``simulate`` fills in place),
closes that zstd chunk and flushes it to the file, so a run killed part-way
leaves every complete chunk readable (see :func:`read_partial`). ``close``
(called by ``simulate`` however the loop ends: normal end, physics failure,
interrupt) writes the remaining steps, the summary and the footer.

Topics (``<name>`` is ``leader``, ``follower1`` ...), all with ``foxglove.*``
protobuf schemas:

``/tf`` (foxglove.FrameTransforms)
    ``world`` → ``<name>`` for every robot (x, y [m], yaw as a quaternion).
``/scene`` (foxglove.SceneUpdate)
    the obstacles (cylinders, from the model) and their borders enlarged by
    the footprint, the goal, the planned path (every 0.5 m), the robot bodies
    (locked to the robots' frames), the mode above the leader, the
    followers' formation slots, and this step's segment of every realised and
    reference path (entity ``paths/<step>``, kept for the rest of the run).
``/robots/<name>/pose`` (foxglove.PoseInFrame)
    the realised pose in ``world``.
``/robots/<name>/reference`` (foxglove.PoseInFrame)
    the reference pose in ``world``.
``/robots/<name>/wheels`` (foxglove.JointStates)
    joints ``left_wheel``, ``right_wheel`` (actual) and ``left_wheel_cmd``,
    ``right_wheel_cmd`` (commanded, after saturation): ``velocity`` [rad/s].
``/robots/<name>/controller`` (foxglove.JointStates)
    the controller signals of :data:`CONTROLLER_SIGNALS`, one "joint" each,
    the value in ``position``.

A metadata record ``formation-mj`` holds the scenario name, plant, seed,
control period, robots, wheel limits, footprint radius and obstacles.
Nothing in the file depends on the wall clock, so the same run gives the
same bytes.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from formation_mj.simulation import Prepared, Record
from formation_mj.sinks import recording_id, robot_color, scene_shapes

#: The ``/robots/<name>/controller`` "joints" (value in ``position``) and their units.
CONTROLLER_SIGNALS: tuple[tuple[str, str], ...] = (
    ("tracking_error", "m"), ("k1", "1"), ("k2", "1"), ("k3", "1"), ("kp", "1/s"),
    ("dw_oac", "rad/s"), ("dw_vac", "rad/s"), ("d_to", "m"), ("d_tv", "m"),
    ("saturated", "0/1"), ("convoy", "λ 0..1"),
)
_WHEEL_JOINTS: tuple[tuple[str, str], ...] = (
    ("left_wheel", "wheel_left"), ("right_wheel", "wheel_right"),
    ("left_wheel_cmd", "cmd_left"), ("right_wheel_cmd", "cmd_right"),
)
#: Spacing of the planned path's points in ``/scene`` [m].
_PLAN_SPACING = 0.5
_PATH_Z = 0.01
_PROFILE = ""
_LIBRARY = "formation-mj"


def topics(robot_names: tuple[str, ...]) -> dict[str, str]:
    """Topic name → schema name of a run with these robots."""
    out = {"/tf": "foxglove.FrameTransforms", "/scene": "foxglove.SceneUpdate"}
    for name in robot_names:
        out[f"/robots/{name}/pose"] = "foxglove.PoseInFrame"
        out[f"/robots/{name}/reference"] = "foxglove.PoseInFrame"
        out[f"/robots/{name}/wheels"] = "foxglove.JointStates"
        out[f"/robots/{name}/controller"] = "foxglove.JointStates"
    return out


def _color(msg: Any, rgba: Any) -> None:
    msg.r, msg.g, msg.b, msg.a = (float(v) for v in rgba)


def _robot_rgba(i: int, alpha: float = 1.0) -> tuple[float, float, float, float]:
    r, g, b = robot_color(i)
    return r / 255.0, g / 255.0, b / 255.0, alpha


def _static_scene(prep: Prepared) -> bytes:
    """Serialized SceneUpdate of everything that does not move in the world frame.

    Robot bodies are locked to the robots' frames, so they move with ``/tf``.
    """
    from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    g = prep.geometry
    shapes = scene_shapes(prep)
    fp = float(g.footprint_radius.max())
    up = SceneUpdate()
    obstacles = up.entities.add(frame_id="world", id="obstacles")
    borders = up.entities.add(frame_id="world", id="obstacles/footprint_border")
    for k in range(g.n_obstacles):
        cx, cy = (float(v) for v in g.obstacle_centers[k])
        r, h = float(g.obstacle_radii[k]), float(shapes.obstacle_height[k])
        cyl = obstacles.cylinders.add()
        cyl.pose.position.x, cyl.pose.position.y, cyl.pose.position.z = cx, cy, 0.5 * h
        cyl.pose.orientation.w = 1.0
        cyl.size.x = cyl.size.y = 2.0 * r
        cyl.size.z = h
        cyl.bottom_scale = cyl.top_scale = 1.0
        _color(cyl.color, shapes.obstacle_rgba[k])
        ring = borders.cylinders.add()
        ring.pose.position.x, ring.pose.position.y, ring.pose.position.z = cx, cy, 0.0025
        ring.pose.orientation.w = 1.0
        ring.size.x = ring.size.y = 2.0 * (r + fp)
        ring.size.z = 0.005
        ring.bottom_scale = ring.top_scale = 1.0
        _color(ring.color, (0.3, 0.3, 0.3, 0.25))
    goal = up.entities.add(frame_id="world", id="goal")
    sph = goal.spheres.add()
    sph.pose.position.x, sph.pose.position.y = (float(v) for v in prep.scenario.path.goal)
    sph.pose.position.z = _PATH_Z
    sph.pose.orientation.w = 1.0
    sph.size.x = sph.size.y = sph.size.z = 0.1
    _color(sph.color, (0.0, 0.0, 0.0, 1.0))
    plan = prep.trajectory.path.xy
    seg = np.hypot(*np.diff(plan, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    keep = np.unique(np.searchsorted(s, np.arange(0.0, s[-1], _PLAN_SPACING)))
    keep = np.append(keep[keep < len(plan) - 1], len(plan) - 1)
    line = up.entities.add(frame_id="world", id="plan").lines.add(
        type=LinePrimitive.LINE_STRIP, thickness=0.01)
    line.pose.orientation.w = 1.0
    _color(line.color, (0.5, 0.5, 0.5, 1.0))
    for x, y in plan[keep]:
        line.points.add(x=float(x), y=float(y), z=_PATH_Z)
    for i, name in enumerate(g.robot_names):
        body = up.entities.add(frame_id=name, id=f"{name}/body", frame_locked=True)
        for geom in shapes.body:
            rgba = _robot_rgba(i) if geom.name == "chassis" else geom.rgba
            prim = body.cylinders.add() if geom.kind == "cylinder" else body.cubes.add()
            p, q = prim.pose.position, prim.pose.orientation
            p.x, p.y, p.z = (float(v) for v in geom.center)
            q.x, q.y, q.z, q.w = (float(v) for v in geom.quat_xyzw)
            if geom.kind == "cylinder":
                prim.size.x = prim.size.y = 2.0 * float(geom.size[0])
                prim.size.z = float(geom.size[1])
                prim.bottom_scale = prim.top_scale = 1.0
            else:
                prim.size.x, prim.size.y, prim.size.z = (float(v) for v in geom.size)
            _color(prim.color, rgba)
    return up.SerializeToString()


def _mode_scene(leader: str, mode: str) -> bytes:
    """Serialized SceneUpdate with the mode label above the leader."""
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    up = SceneUpdate()
    ent = up.entities.add(frame_id=leader, id="mode", frame_locked=True)
    text = ent.texts.add(billboard=True, font_size=14.0, scale_invariant=True, text=mode)
    text.pose.position.z = 0.45
    text.pose.orientation.w = 1.0
    _color(text.color, (0.0, 0.0, 0.0, 1.0))
    return up.SerializeToString()


class McapSink:
    """Stream a run into an MCAP file; a :class:`~formation_mj.simulation.StepObserver`.

    The messages are protobuf objects built once and reused: a step only
    assigns numbers and serializes (the cost that remains is mcap's
    ``Writer.add_message``, about 3 µs per message).

    Parameters
    ----------
    path : the ``.mcap`` file to write (created or truncated at once).
    prep : the prepared scenario (geometry, plan, model).
    chunk_period : simulated time per chunk [s]; a chunk is flushed to the
        file when it closes, so a killed run loses at most this much.
    """

    def __init__(self, path: Path, prep: Prepared, chunk_period: float = 1.0) -> None:
        from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
        from foxglove_schemas_protobuf.JointStates_pb2 import JointStates
        from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
        from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
        from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
        from mcap.writer import CompressionType, Writer
        from mcap_protobuf.schema import register_schema

        sc = prep.scenario
        g = prep.geometry
        self._names = g.robot_names
        self._period_steps = max(1, round(chunk_period / sc.control.control_period))
        self._file = open(path, "wb")  # closed in close()
        # Chunks are closed by flush() every chunk_period, never by size.
        self._writer = Writer(self._file, chunk_size=1 << 40,
                              compression=CompressionType.ZSTD)
        self._writer.start(profile=_PROFILE, library=_LIBRARY)
        self._closed = False
        w = self._writer
        schema: dict[str, int] = {}
        for cls in (FrameTransforms, SceneUpdate, PoseInFrame, JointStates):
            schema[cls.DESCRIPTOR.full_name] = register_schema(w, cls)

        def channel(topic: str, cls: Any) -> int:
            return w.register_channel(topic=topic, message_encoding="protobuf",
                                      schema_id=schema[cls.DESCRIPTOR.full_name])

        w.add_metadata("formation-mj", {
            "recording_id": recording_id(sc), "scenario": sc.name, "plant": sc.plant,
            "seed": str(sc.seed), "control_period_s": repr(sc.control.control_period),
            "robots": json.dumps(list(g.robot_names)),
            "wheel_speed_max_rad_s": json.dumps([float(v) for v in g.wheel_speed_max]),
            "footprint_radius_m": json.dumps([float(v) for v in g.footprint_radius]),
            "obstacles": json.dumps([
                {"name": n, "center": [float(c[0]), float(c[1])], "radius": float(r)}
                for n, c, r in zip(g.obstacle_names, g.obstacle_centers, g.obstacle_radii,
                                   strict=True)]),
            "controller_signals": json.dumps(dict(CONTROLLER_SIGNALS)),
        })
        # Channels and reusable messages; references to the sub-messages that
        # change, so a step only assigns numbers and serializes.
        self._ch_tf = channel("/tf", FrameTransforms)
        self._ch_scene = channel("/scene", SceneUpdate)
        self._tf = FrameTransforms()
        self._tf_parts = []
        for name in self._names:
            tr = self._tf.transforms.add(parent_frame_id="world", child_frame_id=name)
            self._tf_parts.append((tr.timestamp, tr.translation, tr.rotation))
        self._robot: list[tuple[int, int, int, int]] = []
        self._poses: list[tuple[Any, ...]] = []
        self._wheels: list[tuple[Any, Any, list[Any]]] = []
        self._ctrl: list[tuple[Any, Any, list[Any]]] = []
        for name in self._names:
            self._robot.append((channel(f"/robots/{name}/pose", PoseInFrame),
                                channel(f"/robots/{name}/reference", PoseInFrame),
                                channel(f"/robots/{name}/wheels", JointStates),
                                channel(f"/robots/{name}/controller", JointStates)))
            pair = []
            for _ in range(2):
                msg = PoseInFrame(frame_id="world")
                pair.append((msg, msg.timestamp, msg.pose.position, msg.pose.orientation))
            self._poses.append(tuple(pair))
            wheels = JointStates()
            wj = [wheels.joints.add(name=j, velocity=0.0) for j, _ in _WHEEL_JOINTS]
            self._wheels.append((wheels, wheels.timestamp, wj))
            ctrl = JointStates()
            cj = [ctrl.joints.add(name=j, position=0.0) for j, _ in CONTROLLER_SIGNALS]
            self._ctrl.append((ctrl, ctrl.timestamp, cj))
        # /scene = static part + mode part + this step's part, concatenated:
        # serialized protobuf messages merge, repeated fields append.
        self._scene_static = _static_scene(prep)
        self._scene_mode = {m: _mode_scene(self._names[0], m)
                            for m in ("formation", "ramp", "convoy")}
        self._dyn = SceneUpdate()
        paths = self._dyn.entities.add(frame_id="world")
        self._dyn_paths = paths
        self._seg_points: list[tuple[Any, Any]] = []
        for i in range(len(self._names)):
            for kind in ("path", "reference"):
                line = paths.lines.add(type=LinePrimitive.LINE_STRIP,
                                       thickness=0.03 if kind == "path" else 0.015)
                line.pose.orientation.w = 1.0
                _color(line.color, _robot_rgba(i, 1.0 if kind == "path" else 0.5))
                self._seg_points.append((line.points.add(z=_PATH_Z), line.points.add(z=_PATH_Z)))
        self._slots: list[Any] = []
        if len(self._names) > 1:
            slots = self._dyn.entities.add(frame_id="world", id="slots")
            for i in range(1, len(self._names)):
                sph = slots.spheres.add()
                sph.pose.orientation.w = 1.0
                sph.size.x = sph.size.y = sph.size.z = 0.08
                _color(sph.color, _robot_rgba(i, 0.8))
                self._slots.append(sph.pose.position)
        self._done = 0

    def on_step(self, k: int, rec: Record) -> None:
        """Called after step ``k``; writes and flushes a chunk every ``chunk_period``."""
        if (k + 1) % self._period_steps == 0:
            self._write(self._done, k + 1, rec)
            self._writer.flush()

    def _write(self, a: int, b: int, rec: Record) -> None:
        """Write steps ``a`` to ``b - 1`` of ``rec`` on every topic, in step order.

        Values are taken out of the record as Python lists once per block, so
        per message only the reused protobuf objects are assigned and serialized.
        """
        if b <= a:
            return
        s = rec.series
        n = len(self._names)
        t_ns = np.round(rec.t[a:b] * 1e9).astype(np.int64)
        t_list = t_ns.tolist()
        sec_l = (t_ns // 1_000_000_000).tolist()
        nsec_l = (t_ns % 1_000_000_000).tolist()

        def cols(name: str) -> list[list[float]]:
            return s[name][a:b].T.tolist()

        x, y = cols("x"), cols("y")
        qz, qw = np.sin(0.5 * s["phi"][a:b]).T.tolist(), np.cos(0.5 * s["phi"][a:b]).T.tolist()
        rx, ry = cols("ref_x"), cols("ref_y")
        rqz = np.sin(0.5 * s["ref_phi"][a:b]).T.tolist()
        rqw = np.cos(0.5 * s["ref_phi"][a:b]).T.tolist()
        wheels = [cols(col) for _, col in _WHEEL_JOINTS]
        lam = rec.convoy[a:b]
        ctrl = []
        for name, _ in CONTROLLER_SIGNALS:
            if name == "saturated":
                ctrl.append(rec.saturated[a:b].T.astype(float).tolist())
            elif name == "convoy":
                ctrl.append([lam.tolist()] * n)
            else:
                ctrl.append(cols(name))
        fx, fy = cols("formation_x"), cols("formation_y")
        mode = np.where(lam <= 0.0, "formation", np.where(lam >= 1.0, "convoy", "ramp")).tolist()
        # Previous point of each path segment: the step before a (the start for step 0).
        pa = a - 1 if a > 0 else 0
        px = [[float(s["x"][pa, i]), *x[i][:-1]] for i in range(n)]
        py = [[float(s["y"][pa, i]), *y[i][:-1]] for i in range(n)]
        prx = [[float(s["ref_x"][pa, i]), *rx[i][:-1]] for i in range(n)]
        pry = [[float(s["ref_y"][pa, i]), *ry[i][:-1]] for i in range(n)]

        add = self._writer.add_message
        tf, tf_parts = self._tf, self._tf_parts
        for j in range(b - a):
            k = a + j
            t, sec, nsec = t_list[j], sec_l[j], nsec_l[j]
            for i, (ts, tr, rot) in enumerate(tf_parts):
                ts.seconds, ts.nanos = sec, nsec
                tr.x, tr.y = x[i][j], y[i][j]
                rot.z, rot.w = qz[i][j], qw[i][j]
            add(self._ch_tf, t, tf.SerializeToString(), t, k)
            for i in range(n):
                ch_pose, ch_ref, ch_wheels, ch_ctrl = self._robot[i]
                (pose, ts, pos, ori), (ref, rts, rpos, rori) = self._poses[i]
                ts.seconds, ts.nanos = sec, nsec
                pos.x, pos.y, ori.z, ori.w = x[i][j], y[i][j], qz[i][j], qw[i][j]
                add(ch_pose, t, pose.SerializeToString(), t, k)
                rts.seconds, rts.nanos = sec, nsec
                rpos.x, rpos.y, rori.z, rori.w = rx[i][j], ry[i][j], rqz[i][j], rqw[i][j]
                add(ch_ref, t, ref.SerializeToString(), t, k)
                msg, ts, joints = self._wheels[i]
                ts.seconds, ts.nanos = sec, nsec
                for joint, vals in zip(joints, wheels, strict=True):
                    joint.velocity = vals[i][j]
                add(ch_wheels, t, msg.SerializeToString(), t, k)
                msg, ts, joints = self._ctrl[i]
                ts.seconds, ts.nanos = sec, nsec
                for joint, vals in zip(joints, ctrl, strict=True):
                    joint.position = vals[i][j]
                add(ch_ctrl, t, msg.SerializeToString(), t, k)
            self._dyn_paths.id = f"paths/{k}"
            for i in range(n):
                p0, p1 = self._seg_points[2 * i]
                p0.x, p0.y, p1.x, p1.y = px[i][j], py[i][j], x[i][j], y[i][j]
                p0, p1 = self._seg_points[2 * i + 1]
                p0.x, p0.y, p1.x, p1.y = prx[i][j], pry[i][j], rx[i][j], ry[i][j]
            for i, pos in enumerate(self._slots, start=1):
                pos.x, pos.y = fx[i][j], fy[i][j]
            add(self._ch_scene, t, self._scene_static + self._scene_mode[mode[j]]
                + self._dyn.SerializeToString(), t, k)
        self._done = b

    def close(self, rec: Record) -> None:
        """Write the remaining steps, the summary and the footer; close the file.

        Idempotent; called by :func:`~formation_mj.simulation.simulate` however
        the run ends.
        """
        if self._closed:
            return
        self._closed = True
        try:
            self._write(self._done, rec.steps, rec)
            self._writer.finish()
        finally:
            self._file.close()


def read_partial(path: Path) -> tuple[dict[str, str], dict[str, list[tuple[int, bytes]]]]:
    """Read an MCAP file front to back, also one whose writer was killed.

    A run killed part-way (SIGKILL) leaves a file without summary and footer
    whose last chunk may be cut; every complete chunk before it is returned.

    Returns
    -------
    schemas : topic → schema name.
    messages : topic → [(log_time [ns], serialized message), ...] in file order.
    """
    import struct

    from mcap.exceptions import McapError
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader
    from zstandard import ZstdError

    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, int]] = {}
    out: dict[str, list[tuple[int, bytes]]] = {}
    with open(path, "rb") as f:
        reader = StreamReader(f, skip_magic=False, emit_chunks=False)
        try:
            for record in reader.records:
                if isinstance(record, Schema):
                    schemas[record.id] = record.name
                elif isinstance(record, Channel):
                    channels[record.id] = (record.topic, record.schema_id)
                    out.setdefault(record.topic, [])
                elif isinstance(record, Message):
                    out[channels[record.channel_id][0]].append((record.log_time, record.data))
        except (McapError, struct.error, ZstdError, EOFError, ValueError):
            pass  # the cut end of a killed run
    return {t: schemas[sid] for t, sid in channels.values()}, out

