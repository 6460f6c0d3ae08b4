"""run.rrd read back with rerun.chunk.RrdReader: entities, rows, values, blueprint, determinism."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from conftest import SCENARIOS

from formation_mj.cli import main
from formation_mj.control.cosic2013.controller import Cosic2013
from formation_mj.sinks.rerun_log import group_path, signal_groups

DURATION = 3.0
ROW_ID = "rerun.controls.RowId"


def _run(out: Path) -> Path:
    assert main(["run", str(SCENARIOS / "paper.toml"), "--out", str(out), "--duration",
                 str(DURATION), "--no-mcap", "--no-figures"]) == 0
    return out


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    return _run(tmp_path_factory.mktemp("rrd") / "paper")


def _chunks(path: Path, blueprint: bool = False) -> list:
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    store = reader.blueprints()[0] if blueprint else reader.recordings()[0]
    return list(reader.stream(store=store))


def _content(path: Path, blueprint: bool = False) -> list[tuple[str, bool, pa.Table]]:
    """Every chunk as (entity, static, table) without row ids, chunk ids or wall-clock time."""
    drop = {ROW_ID, "log_time"}
    out = []
    for c in _chunks(path, blueprint):
        batch = c.to_record_batch()
        table = pa.Table.from_batches([batch]).select(
            [n for n in batch.schema.names if n not in drop]).replace_schema_metadata(None)
        out.append((c.entity_path, c.is_static, table))
    out.sort(key=lambda e: (e[0], e[1], tuple(e[2].column_names)))
    return out


def _temporal(path: Path) -> dict[str, pa.Table]:
    """Entity → its temporal rows (chunks concatenated, sorted by sim_time)."""
    parts: dict[str, list[pa.Table]] = {}
    for entity, static, table in _content(path):
        if not static:
            parts.setdefault(entity, []).append(table)
    return {e: pa.concat_tables(ts).sort_by("sim_time") for e, ts in parts.items()}


def _parquet(run_dir: Path) -> dict[str, np.ndarray]:
    t = pq.read_table(run_dir / "timeseries.parquet").to_pydict()
    return {k: np.asarray(v) for k, v in t.items()}


def test_recording_has_the_expected_entities_one_row_per_step(run_dir):
    from rerun.chunk import RrdReader

    metrics = json.loads((run_dir / "metrics.json").read_text())
    steps = metrics["control_steps"]
    assert steps == round(DURATION / 0.01)
    reader = RrdReader(run_dir / "run.rrd")
    (store,) = reader.recordings()
    assert store.application_id == "formation-mj"
    assert store.recording_id == "paper-mujoco-seed0"
    chunks = _chunks(run_dir / "run.rrd")
    # sim_time is the only timeline: no log_time / log_tick wall-clock data.
    assert {n for c in chunks for n in c.timeline_names} == {"sim_time"}
    static = {c.entity_path for c in chunks if c.is_static}
    temporal = _temporal(run_dir / "run.rrd")
    robots = ["leader", "follower1", "follower2"]
    assert sorted(metrics["robots"]) == sorted(robots)
    for entity in ("/world", "/world/floor", "/world/obstacles", "/world/obstacles/inflated",
                   "/world/goal", "/world/plan"):
        assert entity in static, entity
    per_step = ["/world/mode", "/plots/mode"]
    for name in robots:
        base = f"/world/robots/{name}/base"
        for geom in ("chassis", "heading", "bumper", "left_tyre", "right_tyre"):
            assert f"{base}/{geom}" in static
        per_step += [base, f"/world/robots/{name}/path", f"/world/robots/{name}/reference"]
        per_step += [f"/plots/{p}/{name}" for p in ("x", "y", "phi", "tracking_error", "wheels")]
        per_step += [f"/{group_path(g)}/{name}" for g in signal_groups(Cosic2013.signals)]
        if name != "leader":
            per_step.append(f"/world/robots/{name}/slot")
    t_ns = np.round(np.arange(steps) * 0.01 * 1e9).astype(np.int64)
    for entity in per_step:
        table = temporal[entity]
        assert table.num_rows == steps, entity
        times = table["sim_time"].cast(pa.int64()).to_numpy()
        np.testing.assert_array_equal(times, t_ns)
    # The transform of every robot carries translation and rotation.
    assert {"Transform3D:translation", "Transform3D:quaternion"} <= set(
        temporal["/world/robots/leader/base"].column_names)
    # Mode switches are logged as events (the paper run goes into convoy at ~4 s: not here).
    assert "/world/contacts" not in temporal or temporal["/world/contacts"].num_rows == len(
        metrics["contacts"])


def _flat(column: pa.ChunkedArray) -> np.ndarray:
    """List-of-values column (one list per row) → (rows, k) float array."""
    rows = column.to_pylist()
    return np.array([np.asarray(r, dtype=float).reshape(-1) for r in rows])


def test_logged_values_equal_the_parquet_values(run_dir):
    ts = _parquet(run_dir)
    temporal = _temporal(run_dir / "run.rrd")
    for name in ("leader", "follower1", "follower2"):
        mine = ts["robot"] == name
        tr = temporal[f"/world/robots/{name}/base"]
        xyz = _flat(tr["Transform3D:translation"])
        q = _flat(tr["Transform3D:quaternion"])
        # Rerun stores float32 components.
        np.testing.assert_allclose(xyz[:, 0], ts["x"][mine], atol=1e-5)
        np.testing.assert_allclose(xyz[:, 1], ts["y"][mine], atol=1e-5)
        yaw = 2.0 * np.arctan2(q[:, 2], q[:, 3])
        np.testing.assert_allclose(np.angle(np.exp(1j * (yaw - ts["phi"][mine]))), 0.0,
                                   atol=1e-5)
        x = _flat(temporal[f"/plots/x/{name}"]["Scalars:scalars"])
        np.testing.assert_array_equal(x, np.column_stack([ts["x"][mine], ts["ref_x"][mine]]))
        w = _flat(temporal[f"/plots/wheels/{name}"]["Scalars:scalars"])
        np.testing.assert_array_equal(w[:, :4], np.column_stack(
            [ts["cmd_left"][mine], ts["cmd_right"][mine], ts["wheel_left"][mine],
             ts["wheel_right"][mine]]))
        lim = json.loads((run_dir / "metrics.json").read_text())["wheel_speed_max_rad_s"][name]
        np.testing.assert_allclose(w[:, 4:], np.tile([lim, -lim], (len(w), 1)))
        for group, sigs in signal_groups(Cosic2013.signals).items():
            got = _flat(temporal[f"/{group_path(group)}/{name}"]["Scalars:scalars"])
            np.testing.assert_array_equal(got, np.column_stack(
                [ts[s.name][mine] for s in sigs]))
        assert [s.name for s in signal_groups(Cosic2013.signals)["CC weights K1 K2 K3 (eq. 9)"]] \
            == ["k1", "k2", "k3"]
        seg = _flat(temporal[f"/world/robots/{name}/path"]["LineStrips3D:strips"])
        # Each row: the segment from the previous step's position to this one's.
        np.testing.assert_allclose(seg[1:, [0, 1]], np.column_stack(
            [ts["x"][mine][:-1], ts["y"][mine][:-1]]), atol=1e-5)
        np.testing.assert_allclose(seg[:, [3, 4]], np.column_stack(
            [ts["x"][mine], ts["y"][mine]]), atol=1e-5)


@pytest.mark.parametrize("steps", [0, 1, 50])
def test_path_strips_are_what_rerun_makes_of_the_segments(steps):
    import rerun as rr

    from formation_mj.sinks.rerun_log import _segment_strips, _segments

    x, y = np.random.default_rng(steps).normal(size=(2, steps))
    ours = rr.components.LineStrip3DBatch(_segment_strips(x, y)).as_arrow_array()
    theirs = rr.components.LineStrip3DBatch(_segments(x, y)).as_arrow_array()
    assert ours.type == theirs.type
    assert ours.equals(theirs)


def test_mode_label_is_the_controllers_mode(tmp_path):
    from formation_mj.metrics import compute_metrics
    from formation_mj.scenario import load_scenario
    from formation_mj.simulation import prepare, simulate
    from formation_mj.sinks.rerun_log import write_rrd

    prep = prepare(load_scenario(SCENARIOS / "paper.toml", plant="kinematic",
                                 overrides={"duration": 0.5}))
    rec = simulate(prep)
    rec.mode[:] = np.arange(rec.steps) % 3
    write_rrd(tmp_path / "run.rrd", prep, rec, compute_metrics(prep, rec))
    temporal = _temporal(tmp_path / "run.rrd")
    labels = [row[0] for row in temporal["/world/mode"]["Points3D:labels"].to_pylist()]
    assert labels == [("formation", "ramp", "convoy")[k % 3] for k in range(rec.steps)]
    np.testing.assert_array_equal(_flat(temporal["/plots/mode"]["Scalars:scalars"]).ravel(),
                                  np.arange(rec.steps) % 3)


def test_obstacles_come_from_the_model(run_dir):
    metrics = json.loads((run_dir / "metrics.json").read_text())
    static = {e: t for e, s, t in _content(run_dir / "run.rrd") if s}
    cyl = static["/world/obstacles"]
    radii = _flat(cyl["Cylinders3D:radii"]).ravel()
    centers = _flat(cyl["Cylinders3D:centers"]).reshape(-1, 3)
    np.testing.assert_allclose(radii, [o["radius"] for o in metrics["obstacles"]], atol=1e-6)
    np.testing.assert_allclose(centers[:, :2], [o["center"] for o in metrics["obstacles"]],
                               atol=1e-6)
    lengths = _flat(cyl["Cylinders3D:lengths"]).ravel()
    np.testing.assert_allclose(centers[:, 2], 0.5 * lengths, atol=1e-6)
    bumper = static["/world/robots/leader/base/bumper"]
    assert _flat(bumper["Cylinders3D:radii"]).ravel()[0] == pytest.approx(
        metrics["footprint_radius_m"], abs=1e-6)


def test_blueprint_is_sent_with_the_recording(run_dir):
    from rerun.chunk import RrdReader

    reader = RrdReader(run_dir / "run.rrd")
    (bp,) = reader.blueprints()
    assert bp.application_id == "formation-mj"
    content = _content(run_dir / "run.rrd", blueprint=True)
    classes, names, ranges = [], [], []
    for entity, _static, table in content:
        if "ViewBlueprint:class_identifier" in table.column_names:
            classes += [v for row in table["ViewBlueprint:class_identifier"].to_pylist()
                        for v in row]
            names += [v for row in table["ViewBlueprint:display_name"].to_pylist() for v in row]
        if "VisibleTimeRanges:ranges" in table.column_names:
            ranges.append(entity)
    assert classes.count("3D") == 1
    # Fig. 5 (4), Fig. 6 (per robot), the controller's signal groups and the mode.
    assert classes.count("TimeSeries") == 4 + 3 + len(signal_groups(Cosic2013.signals)) + 1
    assert "TextLog" in classes
    assert any("Fig. 5" in n for n in names) and any("Fig. 6" in n for n in names)
    assert "paper on the mujoco plant" in names
    # The realised and reference paths accumulate up to the cursor.
    for name in ("leader", "follower1", "follower2"):
        for what in ("path", "reference"):
            assert any(e.endswith(f"/world/robots/{name}/{what}/visualizers") for e in ranges)


def test_same_run_same_content(run_dir, tmp_path):
    """Row and chunk ids are random TUIDs (not byte-identical); everything else is equal."""
    again = _run(tmp_path / "again")
    a, b = _content(run_dir / "run.rrd"), _content(again / "run.rrd")
    assert [(e, s) for e, s, _ in a] == [(e, s) for e, s, _ in b]
    for (entity, _, ta), (_, _, tb) in zip(a, b, strict=True):
        assert ta.equals(tb), entity
    a, b = (_content(run_dir / "run.rrd", blueprint=True),
            _content(again / "run.rrd", blueprint=True))
    assert [(e, s) for e, s, _ in a] == [(e, s) for e, s, _ in b]
    for (entity, _, ta), (_, _, tb) in zip(a, b, strict=True):
        assert ta.equals(tb), entity


def test_no_rrd_flag(tmp_path):
    out = tmp_path / "o"
    assert main(["run", str(SCENARIOS / "paper.toml"), "--out", str(out), "--duration", "0.5",
                 "--plant", "kinematic", "--no-rrd", "--no-mcap", "--no-figures"]) == 0
    assert sorted(p.name for p in out.iterdir()) == [".formation-mj.json", "metrics.json",
                                                     "timeseries.parquet"]


def test_view_opens_the_rrd_in_the_rerun_viewer(run_dir, monkeypatch):
    import subprocess
    import sys

    calls = []
    monkeypatch.setattr(subprocess, "call", lambda cmd: calls.append(cmd) or 0)
    assert main(["view", str(run_dir)]) == 0
    assert main(["view", str(run_dir), "--web"]) == 0
    assert calls == [[sys.executable, "-m", "rerun_cli", str(run_dir / "run.rrd")],
                     [sys.executable, "-m", "rerun_cli", str(run_dir / "run.rrd"),
                      "--serve-web"]]


def test_view_without_a_recording_is_a_usage_error(tmp_path, capsys):
    assert main(["view", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(tmp_path / "run.rrd") in err[0]
