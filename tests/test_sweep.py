"""``formation-mj sweep``: Dask execution, failure isolation, resume, determinism."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from conftest import SCENARIOS

from formation_mj.cli import main
from formation_mj.tools.sweep import (
    flatten_metrics,
    load_sweep,
    read_results,
    run_sweep,
)

# 3 x 2 grid points x 2 seeds = 12 short runs on the MuJoCo plant. The leader's
# wheel limit is lifted for every run, so kp = 1e30 makes MuJoCo reject the
# controls at t = 0 (a physics failure); k_oac = -1 is an invalid gain. Pose
# noise makes the two seeds differ.
SWEEP = """\
scenario = "paper.toml"
plants = ["mujoco"]
seeds = 2

[set]
duration = 3.0
"control.leader.wheel_speed_max" = 1e30
"noise.position_std" = 0.005

[grid]
"control.followers.k_oac" = [14.0, 28.0, -1.0]
"control.leader.kp" = [3.0, 1e30]
"""
N_RUNS = 12


def _write(folder: Path, text: str = SWEEP, name: str = "sweep.toml") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    shutil.copy(SCENARIOS / "paper.toml", folder / "paper.toml")
    path = folder / name
    path.write_text(text)
    return path


def _same(a: Path, b: Path) -> None:
    ta = read_results(a / "results.parquet", drop_wall=True)
    tb = read_results(b / "results.parquet", drop_wall=True)
    assert ta.column_names == tb.column_names
    assert ta.schema == tb.schema
    assert ta.to_pylist() == tb.to_pylist()


@pytest.fixture(scope="module")
def sweep_dir(tmp_path_factory) -> Path:
    """The test sweep run once by the CLI on a LocalCluster with 2 workers."""
    root = tmp_path_factory.mktemp("sweep")
    path = _write(root)
    t0 = time.perf_counter()
    code = main(["sweep", str(path), "--out", str(root / "out2"), "--workers", "2"])
    print(f"2 workers: {time.perf_counter() - t0:.1f} s")
    assert code == 1  # some runs failed / were invalid, as designed
    return root


def test_results_one_row_per_run_with_the_columns(sweep_dir):
    t = pq.read_table(sweep_dir / "out2" / "results.parquet")
    assert t.num_rows == N_RUNS
    cols = t.column_names
    assert cols[:5] == ["run_id", "run_key", "grid_point", "control.followers.k_oac",
                        "control.leader.kp"]
    for c in ("seed", "plant", "status", "error", "wall_time_s", "n_contacts",
              "n_mode_switches", "follower1.rms_tracking_error_m",
              "leader.min_obstacle_clearance_m", "follower2.saturation_fraction",
              "follower1.rms_formation_error_m", "min_robot_gap_m",
              "worst.rms_tracking_error_m", "worst.min_obstacle_clearance_m"):
        assert c in cols, c
    rows = t.to_pylist()
    assert [r["run_id"] for r in rows] == sorted(r["run_id"] for r in rows)
    assert {(r["control.followers.k_oac"], r["control.leader.kp"], r["seed"]) for r in rows} \
        == {(k, kp, s) for k in (14.0, 28.0, -1.0) for kp in (3.0, 1e30) for s in (0, 1)}
    assert {r["plant"] for r in rows} == {"mujoco"}
    sweep = json.loads((sweep_dir / "out2" / "sweep.json").read_text())
    assert [r["run_id"] for r in sweep["runs"]] == [r["run_id"] for r in rows]


def test_failure_isolation_invalid_failed_and_ok(sweep_dir):
    rows = pq.read_table(sweep_dir / "out2" / "results.parquet").to_pylist()
    for r in rows:
        if r["control.followers.k_oac"] < 0:
            assert r["status"] == "invalid", r
            assert "control.followers.k_oac: must be >= 0" in r["error"]
            assert r["follower1.rms_tracking_error_m"] is None
        elif r["control.leader.kp"] > 1e20:
            assert r["status"] == "failed", r
            assert "MuJoCo warning" in r["error"] and r["completed"] is False
        else:
            assert r["status"] == "ok" and r["error"] is None and r["completed"] is True
            assert r["sim_time_s"] == pytest.approx(3.0)
            assert r["worst.rms_tracking_error_m"] == max(
                r[f"{n}.rms_tracking_error_m"] for n in ("leader", "follower1", "follower2"))
    ok = [r for r in rows if r["status"] == "ok"]
    assert len(ok) == 4
    # The seed reaches the scenario: pose noise differs between seeds 0 and 1.
    by_seed = {r["seed"]: r for r in ok if r["control.followers.k_oac"] == 14.0}
    assert by_seed[0]["leader.rms_tracking_error_m"] != by_seed[1]["leader.rms_tracking_error_m"]


def test_pareto_and_summary_written(sweep_dir):
    out = sweep_dir / "out2"
    png = (out / "pareto.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    md = (out / "summary.md").read_text()
    assert "## Best settings per criterion (mujoco)" in md
    assert "## Pareto front (mujoco)" in md
    assert "g4-mujoco-s0 | invalid" in md and "g1-mujoco-s0 | failed" in md
    assert "ok 4, failed 4, invalid 4" in md


def test_determinism_one_worker_equals_two(sweep_dir):
    path = sweep_dir / "sweep.toml"
    t0 = time.perf_counter()
    assert main(["sweep", str(path), "--out", str(sweep_dir / "out1"), "--workers", "1"]) == 1
    print(f"1 worker: {time.perf_counter() - t0:.1f} s")
    _same(sweep_dir / "out1", sweep_dir / "out2")
    assert (sweep_dir / "out1" / "summary.md").read_text() == \
        (sweep_dir / "out2" / "summary.md").read_text()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _dask_cli() -> list[str]:
    exe = Path(sys.executable).with_name("dask")
    return [str(exe)] if exe.exists() else [shutil.which("dask") or "dask"]


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=15)


@pytest.fixture
def dask_cluster(tmp_path):
    """``dask scheduler`` and one ``dask worker`` as separate processes on localhost."""
    from distributed import Client

    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    logs = tmp_path / "dask-logs"
    logs.mkdir()
    procs: list[subprocess.Popen] = []
    try:
        procs.append(subprocess.Popen(
            [*_dask_cli(), "scheduler", "--host", "127.0.0.1", "--port", str(port),
             "--no-dashboard"], stdout=open(logs / "scheduler.log", "w"),
            stderr=subprocess.STDOUT, start_new_session=True))
        procs.append(subprocess.Popen(
            [*_dask_cli(), "worker", address, "--nthreads", "1", "--nworkers", "1",
             "--host", "127.0.0.1", "--no-dashboard", "--local-directory", str(tmp_path)],
            stdout=open(logs / "worker.log", "w"), stderr=subprocess.STDOUT,
            start_new_session=True))
        deadline = time.monotonic() + 60
        while True:
            try:
                with Client(address, timeout="2s") as c:
                    c.wait_for_workers(1, timeout=60)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.3)
        yield address
    finally:
        for p in reversed(procs):
            _stop(p)


def test_external_scheduler_and_worker_give_the_same_results(sweep_dir, dask_cluster):
    path = sweep_dir / "sweep.toml"
    out = sweep_dir / "out-ext"
    assert main(["sweep", str(path), "--out", str(out), "--scheduler", dask_cluster]) == 1
    _same(out, sweep_dir / "out2")


def test_resume_runs_only_the_missing_runs(sweep_dir):
    out = sweep_dir / "out-resume"
    shutil.copytree(sweep_dir / "out2", out)
    sweep = load_sweep(sweep_dir / "sweep.toml")
    runs = {r.run_id: r for r in sweep.runs()}
    missing = ["g0-mujoco-s1", "g3-mujoco-s0", "g5-mujoco-s1"]  # ok, failed, invalid
    for rid in missing:
        (out / "parts" / f"{runs[rid].key}.json").unlink()
    (out / "results.parquet").unlink()
    res = run_sweep(sweep, out, workers=1)
    assert sorted(res.executed) == missing
    assert sorted(res.skipped) == sorted(set(runs) - set(missing))
    _same(out, sweep_dir / "out2")
    # Once more: nothing left to run, no cluster needed.
    res = run_sweep(sweep, out, workers=1)
    assert res.executed == [] and len(res.skipped) == N_RUNS


INTERRUPTED = """\
scenario = "paper.toml"
seeds = 2

[set]
duration = 10.0

[grid]
"control.followers.k_oac" = [14.0, 21.0, 28.0]
"""


def test_interrupted_sweep_keeps_finished_rows_and_resumes(tmp_path):
    path = _write(tmp_path, INTERRUPTED)
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "formation_mj", "sweep", str(path), "--out", str(out),
         "--workers", "1"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not list((out / "parts").glob("*.json")):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no run finished"
            time.sleep(0.02)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 128 + signal.SIGINT, err
    assert "interrupted by SIGINT" in err and "resume" in err
    parts = {p.stem for p in (out / "parts").glob("*.json")}
    assert 1 <= len(parts) < 6
    rows = pq.read_table(out / "results.parquet").to_pylist()
    assert {r["run_key"] for r in rows} == parts
    assert all(r["status"] == "ok" for r in rows)
    assert not (out / "summary.md").exists()

    sweep = load_sweep(path)
    res = run_sweep(sweep, out, workers=1)
    assert res.interrupted is None
    done = {r.run_id for r in sweep.runs() if r.key in parts}
    assert set(res.skipped) == done
    assert set(res.executed) == {r.run_id for r in sweep.runs()} - done
    assert pq.read_table(out / "results.parquet").num_rows == 6
    assert (out / "summary.md").exists()


# --------------------------------------------------------------------------
# The sweep file: bad input exits 2, names the file and key, writes nothing.

BAD = [
    ("extra = 1\n" + SWEEP, "extra", "unknown key"),
    (SWEEP.replace('scenario = "paper.toml"\n', ""), "scenario", "required key is missing"),
    (SWEEP.replace('"paper.toml"', '"nope.toml"'), "scenario", "cannot read"),
    (SWEEP.replace('["mujoco"]', '["ideal"]'), "plants", "unknown plant 'ideal'"),
    (SWEEP.replace("seeds = 2", "seeds = 0"), "seeds", "must be >= 1"),
    (SWEEP.replace("seeds = 2", "seeds = [1, 1]"), "seeds", "duplicate seed"),
    (SWEEP.replace("[14.0, 28.0, -1.0]", "14.0"), "grid.control.followers.k_oac",
     "expected a non-empty array"),
    (SWEEP.replace("[14.0, 28.0, -1.0]", "[]"), "grid.control.followers.k_oac",
     "expected a non-empty array"),
    (SWEEP + "seed = [1, 2]\n", "grid.seed", "set by the sweep's 'seeds' key"),
    (SWEEP.replace("k_oac", "k_oacc"), "grid.control.followers.k_oacc",
     "every value is rejected by the scenario"),
    (SWEEP.replace("[14.0, 28.0, -1.0]", "[-1.0, -2.0]"), "grid.control.followers.k_oac",
     "must be >= 0"),
    (SWEEP.replace("duration = 3.0", "duration = -3.0"), "set.duration",
     "rejected by the scenario"),
    (SWEEP.replace("seeds = 2", "seeds = 2\n[grid2]"), "grid2", "unknown key"),
    ("scenario = 'paper.toml'\nseeds = [\n", "", "TOML syntax error"),
]


@pytest.mark.parametrize(("text", "key", "words"), BAD)
def test_bad_sweep_file_exits_2_and_writes_nothing(tmp_path, capsys, text, key, words):
    path = _write(tmp_path, text)
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert str(path) in err[0] and words in err[0], err[0]
    if key:
        assert f": {key}: " in err[0], err[0]
    assert not out.exists()


def test_bare_dotted_keys_equal_quoted_ones(tmp_path):
    a = load_sweep(_write(tmp_path / "a", SWEEP))
    bare = SWEEP.replace('"control.followers.k_oac"', "control.followers.k_oac")
    b = load_sweep(_write(tmp_path / "b", bare.replace('"control.leader.kp"',
                                                       "control.leader.kp")))
    assert a.grid == b.grid
    assert [r.key for r in a.runs()] == [r.key for r in b.runs()]


def test_flatten_metrics_is_generic():
    m = {"scenario": "x", "seed": 3, "plant": "mujoco", "completed": True, "goal": [1.0, 2.0],
         "contacts": [{"a": "leader", "b": "obstacle1"}], "mode_switches": [],
         "future_key": 1.5, "nested": {"a": {"b": 2}},
         "robots": {"leader": {"rms_tracking_error_m": 0.1, "min_obstacle_clearance_m": 0.3,
                               "closest_robot": {"name": "f", "gap_m": 0.2}},
                    "f": {"rms_tracking_error_m": 0.2, "min_obstacle_clearance_m": 0.1}}}
    flat = flatten_metrics(m)
    assert "seed" not in flat and "plant" not in flat and "goal" not in flat
    assert flat["n_contacts"] == 1 and flat["n_mode_switches"] == 0
    assert flat["future_key"] == 1.5 and flat["nested.a.b"] == 2
    assert flat["leader.rms_tracking_error_m"] == 0.1 and flat["f.rms_tracking_error_m"] == 0.2
    assert flat["leader.closest_robot.gap_m"] == 0.2
    assert flat["worst.rms_tracking_error_m"] == 0.2
    assert flat["worst.min_obstacle_clearance_m"] == 0.1


def test_pareto_front_and_best_from_rows():
    from formation_mj.tools.sweep_report import best, pareto_front, summarise

    def row(point, seed, track, clear, contacts, status="ok"):
        return {"run_id": f"g{point}-mujoco-s{seed}", "grid_point": point, "plant": "mujoco",
                "k": float(point), "status": status, "worst.rms_tracking_error_m": track,
                "worst.min_obstacle_clearance_m": clear, "n_contacts": contacts}

    rows = [
        row(0, 0, 0.10, 0.20, 0), row(0, 1, 0.12, 0.22, 0),   # front: best tracking
        row(1, 0, 0.30, 0.40, 0), row(1, 1, 0.30, 0.40, 0),   # front: best clearance
        row(2, 0, 0.31, 0.30, 1), row(2, 1, 0.31, 0.30, 1),   # dominated by g1
        row(3, 0, 0.01, 0.90, 0), row(3, 1, None, None, None, "failed"),  # not ranked
    ]
    points = summarise(rows, ["k"])
    assert [p.index for p in points] == [0, 1, 2, 3]
    assert points[0].stats["worst.rms_tracking_error_m"] == pytest.approx((0.11, 0.10, 0.12))
    assert [p.index for p in pareto_front(points)] == [0, 1]
    assert best(points, "worst.rms_tracking_error_m").index == 0
    assert best(points, "worst.min_obstacle_clearance_m").index == 1
    assert best(points, "n_contacts").index == 0  # tie 0 = 0: first in grid order
    assert not points[3].all_ok and points[3].counts == {"ok": 1, "failed": 1, "invalid": 0}
