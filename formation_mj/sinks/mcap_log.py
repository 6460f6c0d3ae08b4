"""``run.mcap``: the run streamed in Foxglove's protobuf schemas while it happens.

:class:`McapLog` streams a run (``McapSink`` is its sink). Every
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
    one "joint" per signal of :func:`controller_channels`, the value in
    ``position``: the tracking error, the controller's declared signals, the
    gaps d_TO and d_TV, saturated (0/1) and the mode index.

A metadata record ``formation-mj`` holds the scenario name, plant, seed,
control period, robots, wheel limits, footprint radius and obstacles.
Nothing in the file depends on the wall clock, so the same run gives the
same bytes.
"""

from __future__ import annotations

import itertools
import json
from pathlib import Path
from typing import Any

import numpy as np

from formation_mj.simulation import Prepared, Record
from formation_mj.sinks import FileSink
from formation_mj.sinks.mcap_writer import (
    _F64,
    _MAX_LAYOUTS,
    _MESSAGE_HEAD,
    _OP_MESSAGE,
    _STEP_HEAD,
    _Alt,
    _depends,
    _encode,
    _McapWriter,
    _positions,
    _StepLayout,
    _string,
    _Sub,
    _Var,
    _varint_columns,
    _varint_lengths,
)
from formation_mj.sinks.shapes import recording_id, robot_color, scene_shapes
from formation_mj.world.diffdrive import CHASSIS


def controller_channels(signals: Any) -> tuple[tuple[str, str], ...]:
    """The ``/robots/<name>/controller`` "joints" (value in ``position``) and their units.

    ``signals`` are the controller's declared signals
    (:class:`formation_mj.control.interface.Signal`).
    """
    return (("tracking_error", "m"), *((sig.name, sig.unit) for sig in signals),
            ("d_to", "m"), ("d_tv", "m"), ("saturated", "0/1"), ("mode", "index"))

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
            rgba = _robot_rgba(i) if geom.name == CHASSIS else geom.rgba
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


def value_blocks(channels: tuple[tuple[str, str], ...]) -> tuple[str, ...]:
    """Columns of the per-step values every message's doubles are taken from.

    Each is ``n_robots`` wide: pose, quaternion z/w of phi, the reference, the
    wheels, the controller channels, the previous point of each path segment
    and the formation slot (and the quaternion of the pose the controllers
    saw, when the sensing layer records it).
    """
    seen = ("seen_qz", "seen_qw") if any(name == "seen_phi" for name, _ in channels) else ()
    return ("x", "y", "qz", "qw", "ref_x", "ref_y", "ref_qz", "ref_qw",
            *(col for _, col in _WHEEL_JOINTS), *(name for name, _ in channels),
            "prev_x", "prev_y", "prev_ref_x", "prev_ref_y", "formation_x", "formation_y",
            *seen)


class McapLog:
    """Stream a run into an MCAP file; a :class:`~formation_mj.simulation.loop.StepObserver`.

    Every message is a template (its constant fields serialized by protobuf,
    holes for the numbers), laid out once per pattern of left-out zero
    fields, field lengths and mode label. A chunk is written with a few array
    operations per run of steps with the same layout: the steps' values are
    copied into the holes of all their message records at once, with no
    protobuf object or Python call per message. The bytes are those protobuf
    and ``mcap.writer.Writer`` would write (the tests check it).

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
        from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
        from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
        from mcap_protobuf.schema import build_file_descriptor_set

        sc = prep.scenario
        g = prep.geometry
        self._names = g.robot_names
        signals, modes, _ = prep.declared()
        self.channels = controller_channels(signals)
        self._blocks = value_blocks(self.channels)
        self._period_steps = max(1, round(chunk_period / sc.control.control_period))
        self._h = sc.control.control_period
        self._file = open(path, "wb")  # closed in close()
        self._closed = False
        w = self._writer = _McapWriter(self._file, _PROFILE, _LIBRARY)
        schema: dict[str, int] = {}

        def register(cls: Any) -> None:
            name = cls.DESCRIPTOR.full_name
            schema[name] = w.register_schema(
                name, "protobuf", build_file_descriptor_set(cls).SerializeToString())

        for cls in (FrameTransforms, SceneUpdate, PoseInFrame, JointStates):
            register(cls)

        def channel(topic: str, cls: Any) -> int:
            return w.register_channel(topic, "protobuf", schema[cls.DESCRIPTOR.full_name])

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
            "controller": sc.control.controller,
            "safety_filter": sc.safety.filter,
            "controller_signals": json.dumps(dict(self.channels)),
        })
        ch_tf = channel("/tf", FrameTransforms)
        ch_scene = channel("/scene", SceneUpdate)
        estimate = "seen_qz" in self._blocks
        robot_channels = [(channel(f"/robots/{name}/pose", PoseInFrame),
                           channel(f"/robots/{name}/reference", PoseInFrame),
                           channel(f"/robots/{name}/wheels", JointStates),
                           channel(f"/robots/{name}/controller", JointStates),
                           *([channel(f"/robots/{name}/estimate", PoseInFrame)]
                             if estimate else []))
                          for name in self._names]
        # The messages of a step in file order, as (channel, template).
        tf, robots, scene = _templates(prep, self._blocks, self.channels, modes)
        self._messages: list[tuple[int, tuple[Any, ...]]] = [(ch_tf, tf)]
        for chans, parts in zip(robot_channels, robots, strict=True):
            self._messages += list(zip(chans, parts, strict=True))
        self._messages.append((ch_scene, scene))
        self._channels = [ch for ch, _ in self._messages]
        # What each message's layout depends on: its implicit-presence
        # columns, the variable fields it has, the mode label.
        self._depends = [_depends(parts) for _, parts in self._messages]
        self._implicit = np.unique(np.concatenate([d[0] for d in self._depends]))
        self._encodings: dict[tuple[Any, ...], tuple[bytearray, list, list]] = {}
        self._layouts: dict[bytes, _StepLayout] = {}
        self._done = 0
        # The sparse topics (scans every 0.1 s, lost broadcasts): chunks of their own.
        self._scan_channels: list[int] = []
        self._drop_channel: int | None = None
        self._scan_done = self._drop_done = 0
        if sc.sensing.obstacles == "lidar":
            from foxglove_schemas_protobuf.LaserScan_pb2 import LaserScan

            register(LaserScan)
            self._scan_channels = [channel(f"/robots/{name}/scan", LaserScan)
                                   for name in self._names]
            rays = sc.sensing.lidar.rays
            self._scan_angles = (-np.pi, -np.pi + 2.0 * np.pi * (rays - 1) / rays)
        if sc.sensing.neighbours == "comms":
            from foxglove_schemas_protobuf.Log_pb2 import Log

            register(Log)
            self._drop_channel = channel("/comms/drops", Log)

    def on_step(self, k: int, rec: Record) -> None:
        """Called after step ``k``; writes and flushes a chunk every ``chunk_period``."""
        if (k + 1) % self._period_steps == 0:
            self._write(self._done, k + 1, rec)

    def _values(self, a: int, b: int, rec: Record) -> np.ndarray:
        """(b - a, len(blocks) * n) values of steps ``a`` to ``b - 1``, block by block."""
        s = rec.series
        n = len(self._names)
        pa = a - 1 if a > 0 else 0  # previous point of step a's path segment (the start for 0)

        def prev(name: str) -> np.ndarray:
            return np.concatenate([s[name][pa:pa + 1], s[name][a:b - 1]])

        phi, ref_phi = 0.5 * s["phi"][a:b], 0.5 * s["ref_phi"][a:b]
        block: dict[str, np.ndarray] = {}
        if "seen_qz" in self._blocks:
            seen = 0.5 * s["seen_phi"][a:b]
            block["seen_qz"], block["seen_qw"] = np.sin(seen), np.cos(seen)
        block |= {
            "qz": np.sin(phi), "qw": np.cos(phi), "ref_qz": np.sin(ref_phi),
            "ref_qw": np.cos(ref_phi),
            "saturated": rec.saturated[a:b].astype(float),
            "mode": np.repeat(rec.mode[a:b, None].astype(float), n, axis=1),
            "prev_x": prev("x"), "prev_y": prev("y"),
            "prev_ref_x": prev("ref_x"), "prev_ref_y": prev("ref_y"),
        }
        return np.concatenate([block[name] if name in block else s[name][a:b]
                               for name in self._blocks], axis=1, dtype=np.float64)

    def _layout(self, key: np.ndarray) -> _StepLayout:
        raw = key.tobytes()
        layout = self._layouts.get(raw)
        if layout is None:
            if len(self._layouts) >= _MAX_LAYOUTS:
                self._layouts.clear()
                self._encodings.clear()
            layout = self._layouts[raw] = self._compile(key)
        return layout

    def _compile(self, key: np.ndarray) -> _StepLayout:
        """The step layout for one key (see :meth:`_write`)."""
        m = len(self._implicit)
        present = np.ones(len(self._blocks) * len(self._names), dtype=bool)
        present[self._implicit] = key[:m].astype(bool)
        sec_len, nsec_len, id_len, mode = (int(v) for v in key[m:])
        var_len = {"ts": (1 + sec_len if sec_len else 0) + (1 + nsec_len if nsec_len else 0),
                   "id": id_len}
        out = bytearray()
        f64: list[tuple[int, int]] = []
        cols: list[int] = []
        head: list[tuple[int, int]] = []
        var: dict[str, list[tuple[int, int]]] = {"ts": [], "id": []}
        record_offset = []
        for j, (channel, parts) in enumerate(self._messages):
            # Messages whose own fields did not change keep their encoding.
            own, keys, alt = self._depends[j]
            enc_key = (j, present[own].tobytes(), *(var_len[k] for k in keys),
                       mode if alt else -1)
            enc = self._encodings.get(enc_key)
            if enc is None:
                enc = self._encodings[enc_key] = _encode(parts, present, var_len, mode)
            data, data_f64, data_var = enc
            start = len(out)
            record_offset.append(start)
            out += _MESSAGE_HEAD.pack(_OP_MESSAGE, 22 + len(data), channel, 0, 0, 0)
            head.append((start + 11, 20))
            base = start + _MESSAGE_HEAD.size
            f64 += [(base + o, 8) for o, _ in data_f64]
            cols += [c for _, c in data_f64]
            for o, k in data_var:
                var[k].append((base + o, var_len[k]))
            out += data
        return _StepLayout(np.frombuffer(bytes(out), dtype=np.uint8), _positions(f64),
                           np.array(cols, dtype=np.intp), _positions(head),
                           _positions(var["ts"]), _positions(var["id"]),
                           np.array(record_offset, dtype=np.int64))

    def _write(self, a: int, b: int, rec: Record) -> None:
        """Write steps ``a`` to ``b - 1`` of ``rec`` as one chunk, in step order, and flush.

        The steps are cut into runs with the same layout: the same absent
        (zero) implicit-presence doubles, timestamp and id lengths and mode
        label; each run is filled with a few array operations.
        """
        if b <= a:
            return
        steps = b - a
        t_ns = np.round(rec.t[a:b] * 1e9).astype(np.int64)
        sec, nsec = t_ns // 1_000_000_000, t_ns % 1_000_000_000
        sec_len, nsec_len = _varint_lengths(sec), _varint_lengths(nsec)
        ids = [b"paths/%d" % k for k in range(a, b)]
        mode = rec.mode[a:b]
        values = self._values(a, b, rec)
        present = values.view(np.uint64)[:, self._implicit] != 0
        keys = np.column_stack([present, sec_len, nsec_len, [len(i) for i in ids],
                                mode]).astype(np.uint8)
        cuts = [0, *(np.flatnonzero(np.any(keys[1:] != keys[:-1], axis=1)) + 1).tolist(),
                steps]
        runs = [(s0, s1, self._layout(keys[s0])) for s0, s1 in itertools.pairwise(cuts)]
        prefix = self._writer.chunk_prefix
        buf = np.empty(len(prefix) + sum((s1 - s0) * len(lay.template) for s0, s1, lay in runs),
                       dtype=np.uint8)
        buf[:len(prefix)] = np.frombuffer(prefix, dtype=np.uint8)
        head = np.empty(steps, dtype=_STEP_HEAD)
        head["sequence"] = np.arange(a, b)
        head["log_time"] = t_ns
        head["publish_time"] = t_ns
        head_bytes = head.view(np.uint8).reshape(steps, _STEP_HEAD.itemsize)
        topics = len(self._messages)
        offsets = np.empty((steps, topics), dtype=np.int64)
        o = len(prefix)
        for s0, s1, lay in runs:
            r, size = s1 - s0, len(lay.template)
            view = buf[o:o + r * size].reshape(r, size)
            view[:] = lay.template
            view[:, lay.f64_pos] = np.take(values[s0:s1], lay.f64_col, axis=1).astype(
                "<f8", copy=False).view(np.uint8)
            view[:, lay.head_pos] = np.tile(head_bytes[s0:s1], topics)
            if len(lay.ts_pos):
                ts = []
                if sec_len[s0]:
                    ts += [np.full((r, 1), 0x08, dtype=np.uint8),
                           _varint_columns(sec[s0:s1], int(sec_len[s0]))]
                if nsec_len[s0]:
                    ts += [np.full((r, 1), 0x10, dtype=np.uint8),
                           _varint_columns(nsec[s0:s1], int(nsec_len[s0]))]
                body = np.concatenate(ts, axis=1)
                view[:, lay.ts_pos] = np.tile(body, len(lay.ts_pos) // body.shape[1])
            view[:, lay.id_pos] = np.frombuffer(b"".join(ids[s0:s1]),
                                                dtype=np.uint8).reshape(r, -1)
            offsets[s0:s1] = o + np.arange(r)[:, None] * size + lay.record_offset
            o += r * size
        self._writer.write_chunk(buf, self._channels, t_ns, offsets)
        self._done = b
        self._write_sparse(b, rec)

    def _write_sparse(self, b: int, rec: Record) -> None:
        """The scans (``/robots/<name>/scan``) and lost broadcasts (``/comms/drops``)
        taken before step ``b`` and not yet written: a chunk for each topic group."""
        h = self._h
        if self._scan_channels:
            from foxglove_schemas_protobuf.LaserScan_pb2 import LaserScan

            batch = [sc for sc in rec.scans[self._scan_done:] if sc[0] < b]
            self._scan_done += len(batch)
            rows = []
            for k, ranges in batch:
                msgs = []
                for i, name in enumerate(self._names):
                    m = LaserScan(frame_id=name, start_angle=self._scan_angles[0],
                                  end_angle=self._scan_angles[1])
                    m.pose.orientation.w = 1.0
                    m.ranges.extend(ranges[i].astype(float).tolist())
                    msgs.append(m)
                rows.append((k, msgs))
            self._sparse_chunk(rows, self._scan_channels, h)
        if self._drop_channel is not None:
            from foxglove_schemas_protobuf.Log_pb2 import Log

            batch = [d for d in rec.drops[self._drop_done:] if d[0] < b]
            self._drop_done += len(batch)
            rows = [(k, [Log(level=Log.WARNING, name="comms", message="broadcast lost: "
                             + ", ".join(self._names[j] for j in lost))])
                    for k, lost in batch]
            self._sparse_chunk(rows, [self._drop_channel], h)

    def _sparse_chunk(self, rows: list[tuple[int, list[Any]]], channels: list[int],
                      h: float) -> None:
        """One chunk of protobuf messages: per row (step k, one message per channel)."""
        if not rows:
            return
        buf = bytearray(self._writer.chunk_prefix)
        t_ns = np.array([round(k * h * 1e9) for k, _ in rows], dtype=np.int64)
        offsets = np.empty((len(rows), len(channels)), dtype=np.int64)
        for r, ((k, msgs), t) in enumerate(zip(rows, t_ns, strict=True)):
            for c, (channel, msg) in enumerate(zip(channels, msgs, strict=True)):
                msg.timestamp.FromNanoseconds(int(t))
                data = msg.SerializeToString()
                offsets[r, c] = len(buf)
                buf += _MESSAGE_HEAD.pack(_OP_MESSAGE, 22 + len(data), channel, k, int(t),
                                          int(t)) + data
        self._writer.write_chunk(bytes(buf), channels, t_ns, offsets)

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


def _templates(prep: Prepared, blocks: tuple[str, ...], channels: tuple[tuple[str, str], ...],
               modes: tuple[str, ...]) -> tuple[tuple[Any, ...],
                                                list[tuple[tuple[Any, ...], ...]],
                                                tuple[Any, ...]]:
    """Message templates: ``/tf``; per robot pose, reference, wheels, controller; ``/scene``.

    The same messages as the protobuf objects would give: the constant
    sub-messages are serialized by protobuf itself, the numbers are holes
    (columns of ``blocks``, :func:`value_blocks`); the mode label is one of ``modes``.
    """
    from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
    from foxglove_schemas_protobuf.Point3_pb2 import Point3
    from foxglove_schemas_protobuf.Pose_pb2 import Pose
    from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
    from foxglove_schemas_protobuf.SpherePrimitive_pb2 import SpherePrimitive

    names = prep.geometry.robot_names
    n = len(names)

    def col(block: str, i: int) -> int:
        return blocks.index(block) * n + i

    def point(x: int, y: int) -> _Sub:  # LinePrimitive.points: a Point3 at the paths' height
        return _Sub(5, (_F64(1, x), _F64(2, y), Point3(z=_PATH_Z).SerializeToString()))

    def pose(i: int, prefix: str) -> _Sub:  # foxglove.Pose from x, y and the yaw quaternion
        return _Sub(3, (_Sub(1, (_F64(1, col(f"{prefix}x", i)), _F64(2, col(f"{prefix}y", i)))),
                        _Sub(2, (_F64(3, col(f"{prefix}qz", i)),
                                 _F64(4, col(f"{prefix}qw", i))))))

    ts = _Var(1, "ts")  # the timestamp (field 1 of all three message types)
    tf = tuple(_Sub(1, (ts, _string(2, "world"), _string(3, name),
                        _Sub(4, (_F64(1, col("x", i)), _F64(2, col("y", i)))),
                        _Sub(5, (_F64(3, col("qz", i)), _F64(4, col("qw", i))))))
               for i, name in enumerate(names))
    robots = []
    for i in range(n):
        wheels = tuple(_Sub(2, (_string(1, joint), _F64(3, col(c, i), implicit=False)))
                       for joint, c in _WHEEL_JOINTS)
        ctrl = tuple(_Sub(2, (_string(1, s), _F64(2, col(s, i), implicit=False)))
                     for s, _ in channels)
        parts = [(ts, _string(2, "world"), pose(i, "")),
                 (ts, _string(2, "world"), pose(i, "ref_")), (ts, *wheels), (ts, *ctrl)]
        if "seen_qz" in blocks:  # the pose the controllers saw
            parts.append((ts, _string(2, "world"), pose(i, "seen_")))
        robots.append(tuple(parts))
    # /scene: static part + mode part + this step's part (see _static_scene).
    lines = []
    for i in range(n):
        for kind, (px, py, x, y) in (("path", ("prev_x", "prev_y", "x", "y")),
                                     ("reference", ("prev_ref_x", "prev_ref_y",
                                                    "ref_x", "ref_y"))):
            head = LinePrimitive(type=LinePrimitive.LINE_STRIP,
                                 thickness=0.03 if kind == "path" else 0.015)
            head.pose.orientation.w = 1.0
            tail = LinePrimitive()
            _color(tail.color, _robot_rgba(i, 1.0 if kind == "path" else 0.5))
            lines.append(_Sub(11, (head.SerializeToString(),
                                   point(col(px, i), col(py, i)),
                                   point(col(x, i), col(y, i)),
                                   tail.SerializeToString())))
    dynamic: list[Any] = [_Sub(2, (SceneEntity(frame_id="world").SerializeToString(),
                                   _Var(3, "id"), *lines))]
    if n > 1:
        orientation = Pose()
        orientation.orientation.w = 1.0
        spheres = []
        for i in range(1, n):
            sph = SpherePrimitive()
            sph.size.x = sph.size.y = sph.size.z = 0.08
            _color(sph.color, _robot_rgba(i, 0.8))
            spheres.append(_Sub(9, (
                _Sub(1, (_Sub(1, (_F64(1, col("formation_x", i)), _F64(2, col("formation_y", i)))),
                         orientation.SerializeToString())),
                sph.SerializeToString())))
        dynamic.append(_Sub(2, (SceneEntity(frame_id="world", id="slots").SerializeToString(),
                                *spheres)))
    scene = (_static_scene(prep), _Alt(tuple(_mode_scene(names[0], m) for m in modes)),
             *dynamic)
    return tf, robots, scene


class McapSink(FileSink):
    """``run.mcap``, streamed while the run happens (:class:`McapLog`)."""

    name = "mcap"
    streams = True

    def open(self, folder: Path, prep: Prepared) -> None:
        super().open(folder, prep)
        self.log = McapLog(self.folder / "run.mcap", prep)

    def on_step(self, k: int, rec: Record) -> None:
        self.log.on_step(k, rec)

    def close(self, rec: Record) -> None:
        self.log.close(rec)

    def write(self, rec: Record, metrics: dict[str, Any]) -> None:
        return None  # written during the run; closed by close()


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

