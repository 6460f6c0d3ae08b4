"""run.mcap read back with the mcap readers: topics, schemas, counts, values, kills."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from conftest import REPO, SCENARIOS

from formation_mj.cli import main

DURATION = 3.0
ROBOTS = ("leader", "follower1", "follower2")


def _run(out: Path, *extra: str) -> Path:
    assert main(["run", str(SCENARIOS / "paper.toml"), "--out", str(out), "--duration",
                 str(DURATION), "--no-rrd", "--no-figures", *extra]) == 0
    return out


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    return _run(tmp_path_factory.mktemp("mcap") / "paper")


def _reader(f):
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    return make_reader(f, decoder_factories=[DecoderFactory()])


def _decoded(path: Path, topic: str) -> list:
    with open(path, "rb") as f:
        return [(msg.log_time, msg.sequence, dec)
                for _, _, msg, dec in _reader(f).iter_decoded_messages(topics=[topic])]


def _parquet(run_dir: Path, name: str) -> dict[str, np.ndarray]:
    t = pq.read_table(run_dir / "timeseries.parquet").to_pydict()
    mine = np.asarray(t["robot"]) == name
    return {k: np.asarray(v)[mine] for k, v in t.items()}


def test_summary_lists_foxglove_topics_with_one_message_per_step(run_dir):
    from formation_mj.sinks.mcap_log import topics

    steps = json.loads((run_dir / "metrics.json").read_text())["control_steps"]
    assert steps == round(DURATION / 0.01)
    with open(run_dir / "run.mcap", "rb") as f:
        reader = _reader(f)
        summary = reader.get_summary()
        header = reader.get_header()
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    got = {ch.topic: summary.schemas[ch.schema_id].name for ch in summary.channels.values()}
    assert got == topics(ROBOTS)
    assert all(name.startswith("foxglove.") for name in got.values())
    assert {ch.message_encoding for ch in summary.channels.values()} == {"protobuf"}
    assert {s.encoding for s in summary.schemas.values()} == {"protobuf"}
    counts = summary.statistics.channel_message_counts
    assert {summary.channels[cid].topic: n for cid, n in counts.items()} == {
        t: steps for t in got}
    assert summary.statistics.message_start_time == 0
    assert summary.statistics.message_end_time == round((steps - 1) * 0.01 * 1e9)
    # One zstd chunk per simulated second.
    assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
    assert len(summary.chunk_indexes) == math.ceil(steps / 100)
    assert header.library == "formation-mj"
    meta = metadata["formation-mj"]
    assert meta["scenario"] == "paper" and meta["plant"] == "mujoco" and meta["seed"] == "0"
    assert json.loads(meta["robots"]) == list(ROBOTS)


def _yaw(q) -> float:
    return 2.0 * math.atan2(q.z, q.w)


def _wrap(a: np.ndarray) -> np.ndarray:
    return np.angle(np.exp(1j * a))


def test_decoded_poses_equal_the_parquet_values(run_dir):
    mcap = run_dir / "run.mcap"
    tf = _decoded(mcap, "/tf")
    for i, name in enumerate(ROBOTS):
        ts = _parquet(run_dir, name)
        t_ns = np.round(ts["t"] * 1e9).astype(np.int64)
        for topic, (cx, cy, cphi) in ((f"/robots/{name}/pose", ("x", "y", "phi")),
                                      (f"/robots/{name}/reference",
                                       ("ref_x", "ref_y", "ref_phi"))):
            msgs = _decoded(mcap, topic)
            assert [m[0] for m in msgs] == t_ns.tolist()
            assert [m[1] for m in msgs] == list(range(len(t_ns)))
            assert {m[2].frame_id for m in msgs} == {"world"}
            stamp = [m[2].timestamp.seconds * 10**9 + m[2].timestamp.nanos for m in msgs]
            assert stamp == t_ns.tolist()
            pos = np.array([[m[2].pose.position.x, m[2].pose.position.y] for m in msgs])
            np.testing.assert_array_equal(pos, np.column_stack([ts[cx], ts[cy]]))
            yaw = np.array([_yaw(m[2].pose.orientation) for m in msgs])
            np.testing.assert_allclose(_wrap(yaw - ts[cphi]), 0.0, atol=1e-12)
        tr = [m[2].transforms[i] for m in tf]
        assert {(x.parent_frame_id, x.child_frame_id) for x in tr} == {("world", name)}
        np.testing.assert_array_equal([x.translation.x for x in tr], ts["x"])
        np.testing.assert_array_equal([x.translation.y for x in tr], ts["y"])
        np.testing.assert_allclose(_wrap(np.array([_yaw(x.rotation) for x in tr]) - ts["phi"]),
                                   0.0, atol=1e-12)


def test_controller_signals_equal_the_parquet_values(run_dir):
    from formation_mj.control.cosic2013.controller import Cosic2013
    from formation_mj.sinks.mcap_log import controller_channels

    mcap = run_dir / "run.mcap"
    for name in ROBOTS:
        ts = _parquet(run_dir, name)
        wheels = _decoded(mcap, f"/robots/{name}/wheels")
        joints = {j.name: [] for j in wheels[0][2].joints}
        for _, _, msg in wheels:
            for j in msg.joints:
                joints[j.name].append(j.velocity)
        assert list(joints) == ["left_wheel", "right_wheel", "left_wheel_cmd", "right_wheel_cmd"]
        for joint, col in (("left_wheel", "wheel_left"), ("right_wheel", "wheel_right"),
                           ("left_wheel_cmd", "cmd_left"), ("right_wheel_cmd", "cmd_right")):
            np.testing.assert_array_equal(joints[joint], ts[col])
        ctrl = _decoded(mcap, f"/robots/{name}/controller")
        values = {j.name: [] for j in ctrl[0][2].joints}
        for _, _, msg in ctrl:
            for j in msg.joints:
                values[j.name].append(j.position)
        # The controller's declared signals, between the testbed's common ones.
        names = [s for s, _ in controller_channels(Cosic2013.signals)]
        assert list(values) == names
        assert names[1:-4] == [s.name for s in Cosic2013.signals]
        for col in ("tracking_error", *names[1:-4], "d_to", "d_tv"):
            np.testing.assert_array_equal(values[col], ts[col])
        np.testing.assert_array_equal(values["saturated"], ts["saturated"].astype(float))
        labels = np.array(Cosic2013.modes)[np.array(values["mode"], dtype=int)]
        np.testing.assert_array_equal(labels, ts["mode"])


def test_scene_shows_obstacles_bodies_and_paths(run_dir):
    metrics = json.loads((run_dir / "metrics.json").read_text())
    fp = metrics["footprint_radius_m"]
    scenes = _decoded(run_dir / "run.mcap", "/scene")
    leader = _parquet(run_dir, "leader")
    for k in (0, len(scenes) - 1):
        ents = {e.id: e for e in scenes[k][2].entities}
        assert {"obstacles", "obstacles/footprint_border", "goal", "plan", "mode", "slots",
                f"paths/{k}", *(f"{n}/body" for n in ROBOTS)} == set(ents)
        cyl = ents["obstacles"].cylinders
        assert [(c.pose.position.x, c.pose.position.y, c.size.x / 2) for c in cyl] == [
            pytest.approx((*o["center"], o["radius"])) for o in metrics["obstacles"]]
        assert [c.size.x / 2 for c in ents["obstacles/footprint_border"].cylinders] == [
            pytest.approx(o["radius"] + fp) for o in metrics["obstacles"]]
        for n in ROBOTS:
            body = ents[f"{n}/body"]
            assert body.frame_id == n and body.frame_locked
            assert len(body.cylinders) == 4 and len(body.cubes) == 1
        seg = ents[f"paths/{k}"].lines[0].points  # the leader's realised path
        assert (seg[1].x, seg[1].y) == (leader["x"][k], leader["y"][k])
        assert ents["mode"].texts[0].text == "formation"


def _file_order(path: Path) -> tuple[list, list, list]:
    """Schemas, channels and messages of an MCAP file's data section, in file order."""
    from mcap.records import Channel, DataEnd, Message, Schema
    from mcap.stream_reader import StreamReader

    schemas, channels, messages = [], [], []
    with open(path, "rb") as f:
        for record in StreamReader(f, skip_magic=False, emit_chunks=False).records:
            if isinstance(record, DataEnd):  # the summary repeats schemas and channels
                break
            if isinstance(record, Schema):
                schemas.append(record)
            elif isinstance(record, Channel):
                channels.append(record)
            elif isinstance(record, Message):
                messages.append(record)
    return schemas, channels, messages


def _assert_protobuf_and_mcap_bytes(path: Path, chunk_steps: int, out: Path) -> None:
    """Every message is what protobuf serializes, the file what ``mcap.writer.Writer`` writes.

    The messages are decoded and serialized again by protobuf; the same
    header, schemas, metadata, channels and messages written again with
    mcap's own writer (a chunk closed by ``flush()`` every ``chunk_steps``
    steps) give the same bytes (written to ``out``).
    """
    import importlib

    from mcap.reader import make_reader
    from mcap.writer import CompressionType, Writer
    from mcap_protobuf.schema import register_schema

    schemas, channels, messages = _file_order(path)
    cls = {s.id: getattr(importlib.import_module(
        f"foxglove_schemas_protobuf.{s.name.split('.')[-1]}_pb2"), s.name.split(".")[-1])
        for s in schemas}
    schema_of = {c.id: c.schema_id for c in channels}
    for m in messages:
        assert cls[schema_of[m.channel_id]].FromString(m.data).SerializeToString() == m.data
    with open(path, "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        metadata = [(md.name, md.metadata) for md in reader.iter_metadata()]
    with open(out, "wb") as f:
        w = Writer(f, chunk_size=1 << 40, compression=CompressionType.ZSTD)
        w.start(profile=header.profile, library=header.library)
        assert [register_schema(w, cls[s.id]) for s in schemas] == [s.id for s in schemas]
        for name, data in metadata:
            w.add_metadata(name, data)
        for c in channels:
            assert w.register_channel(topic=c.topic, message_encoding=c.message_encoding,
                                      schema_id=c.schema_id, metadata=c.metadata) == c.id
        per_chunk = chunk_steps * len(channels)
        for i, m in enumerate(messages):
            w.add_message(m.channel_id, m.log_time, m.data, m.publish_time, m.sequence)
            if (i + 1) % per_chunk == 0:
                w.flush()
        w.finish()
    assert out.read_bytes() == path.read_bytes()


def test_the_bytes_are_those_of_protobuf_and_the_mcap_writer(run_dir, tmp_path):
    _assert_protobuf_and_mcap_bytes(run_dir / "run.mcap", 100, tmp_path / "rewritten.mcap")


def test_zeros_and_non_finite_values_are_written_as_protobuf_does(tmp_path):
    """Proto3 leaves out +0.0 of plain doubles, keeps -0.0, NaN, inf and set optionals."""
    from formation_mj.scenario import load_scenario
    from formation_mj.simulation import prepare, simulate
    from formation_mj.sinks.mcap_log import McapLog

    sc = load_scenario(SCENARIOS / "paper.toml", plant="kinematic",
                       overrides={"duration": 1.5})
    prep = prepare(sc)
    rec = simulate(prep)
    rng = np.random.default_rng(0)
    special = np.array([0.0, -0.0, np.nan, np.inf, -np.inf, 5e-324])
    for arr in rec.series.values():
        hit = rng.random(arr.shape) < 0.05
        arr[hit] = rng.choice(special, int(hit.sum()))
    rec.mode[rng.random(rec.steps) < 0.1] = 1
    rec.saturated[rng.random(rec.saturated.shape) < 0.3] = True
    steps = rec.steps
    sink = McapLog(tmp_path / "special.mcap", prep, chunk_period=0.37)
    with np.errstate(invalid="ignore"):  # sin/cos of an infinite heading
        for k in range(steps):
            rec.steps = k + 1
            sink.on_step(k, rec)
        sink.close(rec)
    _assert_protobuf_and_mcap_bytes(tmp_path / "special.mcap", 37, tmp_path / "rewritten.mcap")


def test_same_run_same_bytes(run_dir, tmp_path):
    again = _run(tmp_path / "again")
    assert (again / "run.mcap").read_bytes() == (run_dir / "run.mcap").read_bytes()


def test_no_mcap_flag(tmp_path):
    out = tmp_path / "o"
    assert main(["run", str(SCENARIOS / "paper.toml"), "--out", str(out), "--duration", "0.5",
                 "--plant", "kinematic", "--no-mcap", "--no-figures"]) == 0
    assert not (out / "run.mcap").exists() and (out / "run.rrd").exists()


def _start(out: Path) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.Popen(
        [sys.executable, "-m", "formation_mj", "run", str(SCENARIOS / "paper.toml"), "--out",
         str(out), "--no-rrd", "--no-figures", "--duration", "600"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)


def _wait_for_chunks(out: Path, proc: subprocess.Popen, size: int = 200_000) -> Path:
    """The MCAP being streamed into the temporary folder, once it holds some chunks."""
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.stderr.read().decode()
        for p in out.parent.glob(f".{out.name}.*/run.mcap"):
            if p.stat().st_size > size:
                return p
        time.sleep(0.05)
    proc.kill()
    raise AssertionError("the run wrote no MCAP chunks within 60 s")


def test_a_killed_run_leaves_a_readable_mcap(tmp_path):
    from mcap.exceptions import McapError

    from formation_mj.sinks.mcap_log import read_partial, topics

    out = tmp_path / "killed"
    proc = _start(out)
    partial = _wait_for_chunks(out, proc)
    proc.kill()  # SIGKILL: no handler, no cleanup
    proc.wait(timeout=30)
    assert not out.exists()  # never moved into place
    schemas, messages = read_partial(partial)
    assert schemas == topics(ROBOTS)
    counts = {len(v) for v in messages.values()}
    assert len(counts) == 1
    (n,) = counts
    assert n > 0 and n % 100 == 0  # whole chunks of one simulated second
    times = [t for t, _ in messages["/tf"]]
    assert times == [round(k * 0.01 * 1e9) for k in range(n)]
    from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame

    last = PoseInFrame.FromString(messages["/robots/leader/pose"][-1][1])
    assert last.frame_id == "world" and math.isfinite(last.pose.position.x)
    # No summary or footer: the seeking reader cannot use it; the streaming read can.
    with open(partial, "rb") as f, pytest.raises(McapError):
        _reader(f).get_summary()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_an_interrupted_run_is_finished_and_moved_into_place(tmp_path, sig):
    out = tmp_path / "stopped"
    proc = _start(out)
    _wait_for_chunks(out, proc)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + sig, err.decode()
    assert f"interrupted by {signal.Signals(sig).name}" in err.decode()
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["completed"] is False
    assert metrics["failure"].startswith(f"interrupted by {signal.Signals(sig).name}")
    steps = metrics["control_steps"]
    assert pq.read_metadata(out / "timeseries.parquet").num_rows == steps * len(ROBOTS)
    with open(out / "run.mcap", "rb") as f:
        summary = _reader(f).get_summary()
    assert set(summary.statistics.channel_message_counts.values()) == {steps}
    assert not list(tmp_path.glob(".stopped.*"))
