"""What a reviewer sees of the sensing layer: the MCAP and the rrd, read back by their own
readers, against the run's record."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from conftest import SCENARIOS

from formation_mj.cli import main

SETTINGS = ["sensing.estimator=ekf", "sensing.pose.std_m=0.005", "sensing.pose.rate_hz=100",
            "sensing.obstacles=lidar", "sensing.lidar.rays=90", "sensing.neighbours=comms",
            "comms.rate_hz=20", "comms.latency_s=0.05", "comms.loss=0.2"]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("review") / "run"
    args = ["run", str(SCENARIOS / "paper.toml"), "--out", str(out), "--duration", "3"]
    for s in SETTINGS:
        args += ["--set", s]
    assert main(args) == 0
    return out


def test_mcap_has_the_estimate_the_scans_and_the_drops(run_dir):
    import pyarrow.compute as pc
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    table = pq.read_table(run_dir / "timeseries.parquet")
    rows = table.filter(pc.equal(table["robot"], "follower1"))
    lead = {name: rows[name].to_numpy() for name in ("seen_x", "seen_phi")}
    with open(run_dir / "run.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        topics = {c.topic: c for c in summary.channels.values()}
        schemas = {topics[t].topic: summary.schemas[topics[t].schema_id].name for t in topics}
        assert schemas["/robots/follower1/estimate"] == "foxglove.PoseInFrame"
        assert schemas["/robots/follower1/scan"] == "foxglove.LaserScan"
        assert schemas["/comms/drops"] == "foxglove.Log"
        counts = {summary.channels[c].topic: n
                  for c, n in summary.statistics.channel_message_counts.items()}
        assert counts["/robots/follower1/estimate"] == 300
        assert counts["/robots/follower1/scan"] == 30  # every 0.1 s
        estimates = [(m.log_time, d) for _, _, m, d in reader.iter_decoded_messages(
            topics=["/robots/follower1/estimate"])]
        scans = [(m.log_time, d) for _, _, m, d in reader.iter_decoded_messages(
            topics=["/robots/follower1/scan"])]
        drops = [d.message for _, _, _, d in reader.iter_decoded_messages(
            topics=["/comms/drops"])]
    metrics = json.loads((run_dir / "metrics.json").read_text())
    # the estimate is the recorded pose the controllers saw
    k = 150
    assert estimates[k][0] == 1_500_000_000
    assert estimates[k][1].pose.position.x == pytest.approx(lead["seen_x"][k], abs=1e-12)
    assert 2 * np.arctan2(estimates[k][1].pose.orientation.z,
                          estimates[k][1].pose.orientation.w) == pytest.approx(
        lead["seen_phi"][k], abs=1e-9)
    # a scan per robot every 0.1 s, 90 rays from -π, ranges within the range or inf/nan
    t, scan = scans[10]
    assert t == 1_000_000_000 and scan.frame_id == "follower1" and len(scan.ranges) == 90
    assert scan.start_angle == -np.pi
    assert scan.end_angle == pytest.approx(np.pi - 2 * np.pi / 90)
    r = np.array(scan.ranges)
    assert (r[np.isfinite(r)] <= 6.0).all()
    # one Log per lossy broadcast, naming the senders
    assert len(drops) > 0 and all(d.startswith("broadcast lost: ") for d in drops)
    named = sum(len(d.split(": ")[1].split(", ")) for d in drops)
    assert named == metrics["sensing"]["messages_lost"]


def test_rrd_has_the_estimate_the_scan_points_and_the_drops(run_dir):
    from rerun.chunk import RrdReader

    reader = RrdReader(run_dir / "run.rrd")
    entities = {c.entity_path for c in reader.stream(store=reader.recordings()[0])}
    for name in ("leader", "follower1", "follower2"):
        assert f"/world/robots/{name}/estimate" in entities
        assert f"/world/robots/{name}/scan" in entities
    text = []
    for c in reader.stream(store=reader.recordings()[0]):
        if c.entity_path == "/comms/drops":
            batch = c.to_record_batch()
            col = next(n for n in batch.schema.names if n.endswith(":text"))
            text += [v[0] for v in batch.column(col).to_pylist() if v]
    assert any(t.startswith("broadcast lost") for t in text)


def test_figures_gain_an_estimation_error_panel(run_dir, tmp_path):
    from formation_mj.sinks.figures import draw_states, figure_data_from_dir

    d = figure_data_from_dir(run_dir)
    assert d.series["pose_error"].shape == d.series["x"].shape
    assert len(draw_states(d).axes) == 5
    assert d.series["pose_error"].max() < 0.01  # the EKF's, not the raw 5 mm fixes
    plain = tmp_path / "plain"
    assert main(["run", str(SCENARIOS / "paper.toml"), "--out", str(plain), "--duration",
                 "0.5", "--no-mcap", "--no-rrd"]) == 0
    assert len(draw_states(figure_data_from_dir(plain)).axes) == 4
