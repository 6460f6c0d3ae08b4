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

import itertools
import json
import struct
import zlib
from pathlib import Path
from typing import IO, Any, NamedTuple

import numpy as np

from formation_mj.simulation import Prepared, Record
from formation_mj.sinks.shapes import recording_id, robot_color, scene_shapes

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
#: The mode label above the leader, by index: λ = 0, between, λ = 1.
_MODES: tuple[str, ...] = ("formation", "ramp", "convoy")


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


# Protobuf wire format: only what the streamed messages need.


def _varint(value: int) -> bytes:
    """Base-128 varint of an integer (negative: its 64-bit two's complement)."""
    value &= (1 << 64) - 1
    out = bytearray()
    while value > 0x7F:
        out.append(value & 0x7F | 0x80)
        value >>= 7
    out.append(value)
    return bytes(out)


def _key(field: int, wire_type: int) -> bytes:
    return _varint(field << 3 | wire_type)


def _string(field: int, value: str) -> bytes:
    """An encoded string field."""
    data = value.encode()
    return _key(field, 2) + _varint(len(data)) + data


def _varint_lengths(values: np.ndarray) -> np.ndarray:
    """Encoded length of each non-negative integer, 0 for 0 (the field is not written)."""
    smallest = np.array([1 << (7 * k) for k in range(10)], dtype=np.uint64)  # of length k + 1
    return np.searchsorted(smallest, values.astype(np.uint64), side="right")


def _varint_columns(values: np.ndarray, width: int) -> np.ndarray:
    """(rows, width) varint bytes of integers whose encoded length is ``width``."""
    shifts = np.arange(width, dtype=np.uint64) * np.uint64(7)
    out = ((values.astype(np.uint64)[:, None] >> shifts) & np.uint64(0x7F)).astype(np.uint8)
    out[:, :-1] |= 0x80
    return out


class _F64(NamedTuple):
    """A double field holding column ``col`` of the step's values.

    ``implicit``: proto3 implicit presence, not written when the value is +0.0
    (all bits zero), as protobuf does; otherwise (an ``optional`` field that
    was set) always written.
    """

    field: int
    col: int
    implicit: bool = True


class _Sub(NamedTuple):
    """An embedded message field (written also when empty: it was set)."""

    field: int
    parts: tuple[Any, ...]


class _Var(NamedTuple):
    """A length-delimited field whose content changes every step and is the same
    in every message of the step: ``"ts"`` (a Timestamp's fields) or ``"id"``
    (the path segments' entity id)."""

    field: int
    key: str


class _Alt(NamedTuple):
    """One of several constant encodings, chosen per step (the mode label)."""

    options: tuple[bytes, ...]


# A message template is a tuple of parts in field-number order (the order
# protobuf serializes them in): bytes (encoded fields that never change),
# _F64, _Sub, _Var and _Alt.


def _encode(parts: tuple[Any, ...], present: np.ndarray, var_len: dict[str, int],
            alt: int) -> tuple[bytearray, list[tuple[int, int]], list[tuple[int, str]]]:
    """Encode a template for one pattern of absent fields, with zeros in the holes.

    Returns the bytes, (offset, column) of every double and (offset, key) of
    every :class:`_Var` content.
    """
    out = bytearray()
    f64: list[tuple[int, int]] = []
    var: list[tuple[int, str]] = []
    for p in parts:
        if isinstance(p, bytes):
            out += p
        elif isinstance(p, _F64):
            if p.implicit and not present[p.col]:
                continue
            out += _key(p.field, 1)
            f64.append((len(out), p.col))
            out += bytes(8)
        elif isinstance(p, _Sub):
            body, body_f64, body_var = _encode(p.parts, present, var_len, alt)
            out += _key(p.field, 2) + _varint(len(body))
            base = len(out)
            f64 += [(base + o, c) for o, c in body_f64]
            var += [(base + o, k) for o, k in body_var]
            out += body
        elif isinstance(p, _Var):
            out += _key(p.field, 2) + _varint(var_len[p.key])
            var.append((len(out), p.key))
            out += bytes(var_len[p.key])
        else:
            out += p.options[alt]
    return out, f64, var


#: Columns of the per-step values every message's doubles are taken from
#: (each ``n_robots`` wide): pose, quaternion z/w of phi, the reference, the
#: wheels, the controller signals, the previous point of each path segment
#: and the formation slot.
_BLOCKS: tuple[str, ...] = (
    "x", "y", "qz", "qw", "ref_x", "ref_y", "ref_qz", "ref_qw",
    *(col for _, col in _WHEEL_JOINTS), *(name for name, _ in CONTROLLER_SIGNALS),
    "prev_x", "prev_y", "prev_ref_x", "prev_ref_y", "formation_x", "formation_y",
)
#: MCAP opcodes (mcap.opcode.Opcode) of the records written in bulk.
_OP_MESSAGE, _OP_MESSAGE_INDEX = 0x05, 0x07
#: Message record header: opcode, record length, channel, then the
#: per-step sequence, log time and publish time (20 bytes from offset 11).
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")
_STEP_HEAD = np.dtype([("sequence", "<u4"), ("log_time", "<u8"), ("publish_time", "<u8")])
#: Message index record header: opcode, record length, channel, entries' length.
_MESSAGE_INDEX_HEAD = struct.Struct("<BQHI")
#: At most this many step layouts are kept per sink (one per pattern of
#: absent fields, field lengths and mode; the paper run has about 20).
_MAX_LAYOUTS = 256


def _positions(spans: list[tuple[int, int]]) -> np.ndarray:
    """Byte positions of the (start, length) spans, in order."""
    if not spans:
        return np.zeros(0, dtype=np.intp)
    start, length = np.array(spans, dtype=np.intp).T
    before = np.cumsum(length) - length  # positions of earlier spans
    return np.repeat(start - before, length) + np.arange(int(length.sum()), dtype=np.intp)


class _StepLayout(NamedTuple):
    """The message records of one step for one key (see :meth:`McapSink._write`).

    Attributes
    ----------
    template : (size,) uint8, the records with zeros in the holes.
    f64_pos : byte positions of the doubles, 8 per double.
    f64_col : (doubles,) their value columns (:data:`_BLOCKS`).
    head_pos : byte positions of (sequence, log time, publish time), 20 per record.
    ts_pos : byte positions of the timestamp contents, one after the other.
    id_pos : byte positions of the path segments' entity id.
    record_offset : (messages,) offset of each record in the step.
    """

    template: np.ndarray
    f64_pos: np.ndarray
    f64_col: np.ndarray
    head_pos: np.ndarray
    ts_pos: np.ndarray
    id_pos: np.ndarray
    record_offset: np.ndarray


class _McapWriter:
    """The bytes ``mcap.writer.Writer(compression=ZSTD)`` writes when its chunks
    are closed by ``flush()`` only, with every message of a chunk handed over
    at once as encoded message records.

    Records are written with :mod:`mcap.records`; schemas and channels go into
    the first chunk (as the chunk builder does) and are repeated in the
    summary, with statistics, chunk, attachment and metadata indexes, summary
    offsets and the footer's summary CRC.
    """

    def __init__(self, stream: IO[bytes], profile: str, library: str) -> None:
        import zstandard
        from mcap.records import Header
        from mcap.writer import MCAP0_MAGIC

        self._stream = stream
        # What zstandard.compress(data) uses, made once (the same frames).
        self._compressor = zstandard.ZstdCompressor(level=3)
        self._magic = MCAP0_MAGIC
        stream.write(MCAP0_MAGIC)
        stream.write(self._encoded(Header(profile, library)))
        self._prefix = bytearray()  # schema and channel records: the next chunk's start
        self._schemas: list[Any] = []
        self._channels: list[Any] = []
        self._chunk_indexes: list[Any] = []
        self._metadata_indexes: list[Any] = []
        self._counts: dict[int, int] = {}
        self._message_count = 0
        self._start_time = 0
        self._end_time = 0

    @staticmethod
    def _encoded(record: Any) -> bytes:
        from mcap.data_stream import RecordBuilder

        builder = RecordBuilder()
        record.write(builder)
        return builder.end()

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        from mcap.records import Schema

        schema = Schema(id=len(self._schemas) + 1, data=data, encoding=encoding, name=name)
        self._schemas.append(schema)
        self._prefix += self._encoded(schema)
        return schema.id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int) -> int:
        from mcap.records import Channel

        channel = Channel(id=len(self._channels) + 1, topic=topic,
                          message_encoding=message_encoding, metadata={},
                          schema_id=schema_id)
        self._channels.append(channel)
        self._prefix += self._encoded(channel)
        return channel.id

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        from mcap.records import Metadata, MetadataIndex

        offset = self._stream.tell()
        record = self._encoded(Metadata(name=name, metadata=data))
        self._stream.write(record)
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=len(record), name=name))

    @property
    def chunk_prefix(self) -> bytes:
        """What the next chunk's data must start with (schemas and channels, once)."""
        return bytes(self._prefix)

    def write_chunk(self, data: Any, channels: list[int], log_time: np.ndarray,
                    offsets: np.ndarray) -> None:
        """Write one chunk, its message indexes, and flush the stream.

        Parameters
        ----------
        data : bytes-like, the chunk's uncompressed records, :attr:`chunk_prefix` first.
        channels : the channel of each message of a step, in record order
            (every channel once per step).
        log_time : (steps,) log time of the messages of each step [ns].
        offsets : (steps, len(channels)) offset of each message record in ``data``.
        """
        from mcap.records import Chunk, ChunkIndex

        start, end = int(log_time.min()), max(int(log_time.max()), 0)
        compressed = self._compressor.compress(data)
        chunk_start = self._stream.tell()
        record = self._encoded(Chunk(
            compression="zstd", data=compressed, message_start_time=start,
            message_end_time=end, uncompressed_crc=zlib.crc32(data),
            uncompressed_size=len(data)))
        self._stream.write(record)
        # One message index per channel, in the order of the channels' first
        # message in the chunk: (log time, offset) of each of its messages.
        index_start = chunk_start + len(record)
        entries = np.empty((len(log_time), 2), dtype="<u8")
        entries[:, 0] = log_time
        parts: list[bytes] = []
        index_offsets: dict[int, int] = {}
        length = 0
        for j, channel in enumerate(channels):
            entries[:, 1] = offsets[:, j]
            body = entries.tobytes()
            index_offsets[channel] = index_start + length
            parts += [_MESSAGE_INDEX_HEAD.pack(_OP_MESSAGE_INDEX, 6 + len(body), channel,
                                               len(body)), body]
            length += 15 + len(body)
        self._stream.write(b"".join(parts))
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=start, message_end_time=end, chunk_start_offset=chunk_start,
            chunk_length=len(record), message_index_offsets=index_offsets,
            message_index_length=length, compression="zstd", compressed_size=len(compressed),
            uncompressed_size=len(data)))
        self._start_time = start if self._message_count == 0 else min(start, self._start_time)
        self._end_time = max(end, self._end_time)
        for channel in channels:
            self._counts[channel] = self._counts.get(channel, 0) + len(log_time)
        self._message_count += len(log_time) * len(channels)
        self._prefix.clear()
        self._stream.flush()

    def finish(self) -> None:
        """Write the data end, the summary and the footer."""
        from mcap.data_stream import RecordBuilder
        from mcap.opcode import Opcode
        from mcap.records import DataEnd, Footer, Statistics, SummaryOffset

        stream = self._stream
        stream.write(self._encoded(DataEnd(0)))
        summary_start = stream.tell()
        summary = RecordBuilder()
        offsets = []
        statistics = Statistics(
            attachment_count=0, channel_count=len(self._channels),
            channel_message_counts=self._counts, chunk_count=len(self._chunk_indexes),
            message_count=self._message_count, message_end_time=self._end_time,
            message_start_time=self._start_time, metadata_count=len(self._metadata_indexes),
            schema_count=len(self._schemas))
        for opcode, records in ((Opcode.SCHEMA, self._schemas),
                                (Opcode.CHANNEL, self._channels),
                                (Opcode.STATISTICS, [statistics]),
                                (Opcode.CHUNK_INDEX, self._chunk_indexes),
                                (Opcode.ATTACHMENT_INDEX, []),
                                (Opcode.METADATA_INDEX, self._metadata_indexes)):
            group_start = summary.count
            for record in records:
                record.write(summary)
            offsets.append(SummaryOffset(group_opcode=opcode,
                                         group_start=summary_start + group_start,
                                         group_length=summary.count - group_start))
        summary_offset_start = summary_start + summary.count
        for offset in offsets:
            offset.write(summary)
        data = summary.end()
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4,
                                     summary_start if data else 0, summary_offset_start),
                         zlib.crc32(data))
        stream.write(data)
        stream.write(self._encoded(Footer(summary_start=summary_start if data else 0,
                                          summary_offset_start=summary_offset_start,
                                          summary_crc=crc)))
        stream.write(self._magic)


class McapSink:
    """Stream a run into an MCAP file; a :class:`~formation_mj.simulation.StepObserver`.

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
        self._period_steps = max(1, round(chunk_period / sc.control.control_period))
        self._file = open(path, "wb")  # closed in close()
        self._closed = False
        w = self._writer = _McapWriter(self._file, _PROFILE, _LIBRARY)
        schema: dict[str, int] = {}
        for cls in (FrameTransforms, SceneUpdate, PoseInFrame, JointStates):
            name = cls.DESCRIPTOR.full_name
            schema[name] = w.register_schema(
                name, "protobuf", build_file_descriptor_set(cls).SerializeToString())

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
            "controller_signals": json.dumps(dict(CONTROLLER_SIGNALS)),
        })
        ch_tf = channel("/tf", FrameTransforms)
        ch_scene = channel("/scene", SceneUpdate)
        robot_channels = [(channel(f"/robots/{name}/pose", PoseInFrame),
                           channel(f"/robots/{name}/reference", PoseInFrame),
                           channel(f"/robots/{name}/wheels", JointStates),
                           channel(f"/robots/{name}/controller", JointStates))
                          for name in self._names]
        # The messages of a step in file order, as (channel, template).
        tf, robots, scene = _templates(prep)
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

    def on_step(self, k: int, rec: Record) -> None:
        """Called after step ``k``; writes and flushes a chunk every ``chunk_period``."""
        if (k + 1) % self._period_steps == 0:
            self._write(self._done, k + 1, rec)

    def _values(self, a: int, b: int, rec: Record) -> np.ndarray:
        """(b - a, len(_BLOCKS) * n) values of steps ``a`` to ``b - 1``, block by block."""
        s = rec.series
        n = len(self._names)
        pa = a - 1 if a > 0 else 0  # previous point of step a's path segment (the start for 0)

        def prev(name: str) -> np.ndarray:
            return np.concatenate([s[name][pa:pa + 1], s[name][a:b - 1]])

        phi, ref_phi = 0.5 * s["phi"][a:b], 0.5 * s["ref_phi"][a:b]
        block: dict[str, np.ndarray] = {
            "qz": np.sin(phi), "qw": np.cos(phi), "ref_qz": np.sin(ref_phi),
            "ref_qw": np.cos(ref_phi),
            "saturated": rec.saturated[a:b].astype(float),
            "convoy": np.repeat(rec.convoy[a:b, None], n, axis=1),
            "prev_x": prev("x"), "prev_y": prev("y"),
            "prev_ref_x": prev("ref_x"), "prev_ref_y": prev("ref_y"),
        }
        return np.concatenate([block[name] if name in block else s[name][a:b]
                               for name in _BLOCKS], axis=1, dtype=np.float64)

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
        present = np.ones(len(_BLOCKS) * len(self._names), dtype=bool)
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
        lam = rec.convoy[a:b]
        mode = np.where(lam <= 0.0, 0, np.where(lam >= 1.0, 2, 1))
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


def _depends(parts: tuple[Any, ...]) -> tuple[np.ndarray, tuple[str, ...], bool]:
    """What a template's encoding depends on besides the values in its holes.

    Returns the columns of its implicit-presence doubles, the keys of its
    :class:`_Var` fields and whether it has an :class:`_Alt`.
    """
    cols: list[int] = []
    keys: set[str] = set()
    alt = False

    def walk(ps: tuple[Any, ...]) -> None:
        nonlocal alt
        for p in ps:
            if isinstance(p, _F64) and p.implicit:
                cols.append(p.col)
            elif isinstance(p, _Sub):
                walk(p.parts)
            elif isinstance(p, _Var):
                keys.add(p.key)
            elif isinstance(p, _Alt):
                alt = True

    walk(parts)
    return np.array(sorted(set(cols)), dtype=np.intp), tuple(sorted(keys)), alt


def _templates(prep: Prepared) -> tuple[tuple[Any, ...], list[tuple[tuple[Any, ...], ...]],
                                        tuple[Any, ...]]:
    """Message templates: ``/tf``; per robot pose, reference, wheels, controller; ``/scene``.

    The same messages as the protobuf objects would give: the constant
    sub-messages are serialized by protobuf itself, the numbers are holes
    (columns of :data:`_BLOCKS`).
    """
    from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
    from foxglove_schemas_protobuf.Point3_pb2 import Point3
    from foxglove_schemas_protobuf.Pose_pb2 import Pose
    from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
    from foxglove_schemas_protobuf.SpherePrimitive_pb2 import SpherePrimitive

    names = prep.geometry.robot_names
    n = len(names)

    def col(block: str, i: int) -> int:
        return _BLOCKS.index(block) * n + i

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
                     for s, _ in CONTROLLER_SIGNALS)
        robots.append(((ts, _string(2, "world"), pose(i, "")),
                       (ts, _string(2, "world"), pose(i, "ref_")),
                       (ts, *wheels), (ts, *ctrl)))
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
    scene = (_static_scene(prep), _Alt(tuple(_mode_scene(names[0], m) for m in _MODES)),
             *dynamic)
    return tf, robots, scene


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

