"""``formation-mj leaderboard``: the file, the runs on dask, the table, resume, failures."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from conftest import REPO, SCENARIOS

from formation_mj.cli import main
from formation_mj.scenario import ScenarioError
from formation_mj.tools.leaderboard import load_leaderboard, markdown, run_leaderboard, summarise
from formation_mj.tools.sweep import WALL_COLUMNS, dask_client

SIMPLE = """\
controllers = ["cosic2013", "orca"]
safety = ["none", "cbf"]
scenarios = ["scen"]
plants = ["kinematic"]
seeds = 2

[set]
duration = 3.0
"""


@pytest.fixture
def board_dir(tmp_path: Path) -> Path:
    """A folder with two library scenarios and the issue's simplest board."""
    scen = tmp_path / "scen"
    scen.mkdir()
    for name in ("crossing-mirror", "corridor"):
        shutil.copy(SCENARIOS / f"{name}.toml", scen)
    (tmp_path / "bench.toml").write_text(SIMPLE)
    return tmp_path


@pytest.fixture(scope="module")
def client():
    with dask_client(workers=2) as c:
        yield c


def rows_of(out: Path) -> list[dict]:
    return pq.read_table(out / "results.parquet").to_pylist()


def test_the_simplest_form_runs_as_written(board_dir, capsys):
    out = board_dir / "out"
    code = main(["leaderboard", str(board_dir / "bench.toml"), "--out", str(out),
                 "--workers", "2"])
    printed = capsys.readouterr().out
    assert code == 0, printed
    assert sorted(p.name for p in out.iterdir()) == [
        ".formation-mj.json", "leaderboard.json", "leaderboard.md", "parts",
        "results.parquet", "tradeoff.png"]
    rows = rows_of(out)
    assert len(rows) == 4 * 2 * 1 * 2  # configurations x scenarios x plants x seeds
    assert len({r["run_id"] for r in rows}) == len(rows)
    assert {r["label"] for r in rows} == {"cosic2013", "cosic2013 + cbf", "orca", "orca + cbf"}
    for r in rows:
        assert r["status"] == "ok" and r["sim_time_s"] == 3.0
        assert r["metrics.controller"] == r["controller"]
        assert (r["safety.filter"] == "cbf") == (r["safety"] == "cbf")
        # success is what the row's own metrics say
        want = (r["completed"] and r["reached_goal"] and r["robot_robot_contacts"] == 0
                and r["robot_obstacle_contacts"] == 0)
        assert r["success"] == want
    table = (out / "leaderboard.md").read_text()
    for label in ("| cosic2013 | kinematic | 4 |", "| cosic2013 + cbf | kinematic | 4 |",
                  "| orca | kinematic | 4 |", "| orca + cbf | kinematic | 4 |"):
        assert label in table
    assert "| configuration | plant | runs | success |" in printed


def test_the_table_is_the_rows_summarised(board_dir, client):
    board = load_leaderboard(board_dir / "bench.toml")
    res = run_leaderboard(board, board_dir / "out", client=client)
    rows = rows_of(board_dir / "out")
    entries = {e["label"]: e for e in summarise(board, rows)}
    for label, e in entries.items():
        mine = [r for r in rows if r["label"] == label]
        assert e["runs"] == len(mine) == 4
        assert e["success_rate"] == sum(r["success"] for r in mine) / 4
        contacts = sum(r["robot_robot_contacts"] + r["robot_obstacle_contacts"] for r in mine)
        assert e["contacts_per_run"] == pytest.approx(contacts / 4)
        assert e["min_robot_gap_m"] == min(r["min_robot_gap_m"] for r in mine)
        assert e["rms_formation_error_m"] == pytest.approx(
            sum(r["worst.rms_formation_error_m"] for r in mine) / 4)
    # Within 3 s the unfiltered paper controllers overlap in the mirror crossing
    # on the ideal plant; the filter keeps them apart.
    assert entries["cosic2013"]["min_robot_gap_m"] < 0.0
    assert entries["cosic2013 + cbf"]["min_robot_gap_m"] > 0.05
    assert entries["cosic2013 + cbf"]["safety_infeasible_steps"] == 0
    assert entries["cosic2013"]["safety_infeasible_steps"] is None
    assert res.counts == {"ok": 16, "failed": 0, "invalid": 0}


def test_one_worker_or_two_same_results_and_resume(board_dir, client):
    board = load_leaderboard(board_dir / "bench.toml")
    a, b = board_dir / "a", board_dir / "b"
    run_leaderboard(board, a, client=client)
    run_leaderboard(board, b, workers=1)
    ta = pq.read_table(a / "results.parquet").drop_columns(list(WALL_COLUMNS))
    tb = pq.read_table(b / "results.parquet").drop_columns(list(WALL_COLUMNS))
    assert ta.equals(tb)
    assert (a / "leaderboard.json").read_bytes() == (b / "leaderboard.json").read_bytes()
    again = run_leaderboard(board, a, client=client)
    assert again.executed == [] and len(again.skipped) == 16
    part = sorted((a / "parts").glob("*.json"))[3]
    part.unlink()
    again = run_leaderboard(board, a, client=client)
    assert len(again.executed) == 1 and len(again.skipped) == 15


def test_a_failing_configuration_is_a_row_not_the_end(board_dir, monkeypatch):
    """A controller that raises part-way in one configuration: that configuration's
    runs are failed rows with the error, the others complete (in-process workers,
    so that the failure can be injected)."""
    from distributed import Client

    from formation_mj.control.cosic2013.combined import SATURATION_POLICIES
    from formation_mj.control.cosic2013.controller import Cosic2013

    real = Cosic2013.step

    def step(self, obs, out):
        if self._policy == SATURATION_POLICIES["scale"] and obs.k == 20:
            raise RuntimeError("injected at step 20")
        return real(self, obs, out)

    monkeypatch.setattr(Cosic2013, "step", step)
    (board_dir / "bench.toml").write_text(
        'controllers = ["cosic2013", {name = "cosic2013", label = "broken", '
        'set = {"control.cosic2013.saturation" = "scale"}}]\n'
        'scenarios = ["scen/corridor.toml"]\nplants = ["kinematic"]\n[set]\nduration = 1.0\n')
    board = load_leaderboard(board_dir / "bench.toml")
    with Client(processes=False, n_workers=1, threads_per_worker=1,
                dashboard_address=None) as client:
        res = run_leaderboard(board, board_dir / "out", client=client)
    rows = {r["label"]: r for r in rows_of(board_dir / "out")}
    assert res.counts == {"ok": 1, "failed": 1, "invalid": 0}
    assert rows["cosic2013"]["status"] == "ok"
    assert rows["broken"]["status"] == "failed" and not rows["broken"]["success"]
    assert "injected at step 20" in rows["broken"]["error"]
    assert rows["broken"]["control_steps"] == 20  # the steps done are kept in the row
    assert "## Runs that did not complete" in (board_dir / "out" / "leaderboard.md").read_text()


@pytest.mark.parametrize(("text", "key", "problem"), [
    ('controllers = ["cosic2013"]\nscenarios = ["scen"]\nbogus = 1\n', "bogus", "unknown key"),
    ('scenarios = ["scen"]\n', "controllers", "required key is missing"),
    ('controllers = ["nope"]\nscenarios = ["scen"]\n', "controllers[1]",
     "unknown controller 'nope'"),
    ('controllers = ["cosic2013"]\nsafety = ["cbf", "shield"]\nscenarios = ["scen"]\n',
     "safety[2]", "unknown safety filter 'shield'"),
    ('controllers = [{name = "orca", set = {"control.orca.time_horizon" = -1}}]\n'
     'scenarios = ["scen"]\n', "controllers[1]", "control.orca.time_horizon: must be > 0"),
    ('controllers = [{name = "cosic2013", colour = "red"}]\nscenarios = ["scen"]\n',
     "controllers[1].colour", "unknown key"),
    ('controllers = ["cosic2013"]\nscenarios = ["scen"]\n[set]\nseed = 3\n', "set.seed",
     "set by the leaderboard itself"),
    ('controllers = [{name = "cosic2013", set = {"safety.filter" = "cbf"}}]\n'
     'scenarios = ["scen"]\n', "controllers[1].set.safety.filter",
     "set by the leaderboard itself"),
    ('controllers = ["cosic2013"]\nscenarios = ["missing.toml"]\n', "scenarios[1]",
     "no such file or folder"),
    ('controllers = ["cosic2013"]\nscenarios = ["scen"]\nseeds = 0\n', "seeds", "must be in"),
    ('controllers = ["cosic2013"]\nscenarios = ["scen"]\nplants = ["gazebo"]\n', "plants",
     "unknown plant 'gazebo'"),
    ('controllers = ["cosic2013"]\nscenarios = ["scen"]\n[set]\n"path.speed" = -1\n',
     "set.path.speed", "rejected by"),
])
def test_bad_boards_exit_2_naming_the_key(board_dir, capsys, text, key, problem):
    (board_dir / "bench.toml").write_text(text)
    with pytest.raises(ScenarioError) as bad:
        load_leaderboard(board_dir / "bench.toml")
    assert bad.value.key == key and problem in bad.value.problem, str(bad.value)
    out = board_dir / "out"
    assert main(["leaderboard", str(board_dir / "bench.toml"), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"{key}: " in err and "Traceback" not in err
    assert not out.exists()


def test_an_optional_entry_that_is_not_installed_is_left_out_and_said(board_dir):
    (board_dir / "bench.toml").write_text(
        'controllers = ["cosic2013", {name = "not_here", optional = true}]\n'
        'scenarios = ["scen/corridor.toml"]\n')
    board = load_leaderboard(board_dir / "bench.toml")
    assert [c.label for c in board.configs] == ["cosic2013"]
    assert board.left_out == (("controllers not_here", "not registered here (see "
                               "`formation-mj controllers`)"),)


def test_a_folder_it_did_not_write_is_refused(board_dir, capsys):
    out = board_dir / "scen"  # holds the scenarios
    assert main(["leaderboard", str(board_dir / "bench.toml"), "--out", str(out)]) == 2
    assert "contains the input file" in capsys.readouterr().err
    other = board_dir / "notes"
    other.mkdir()
    (other / "mine.txt").write_text("keep")
    assert main(["leaderboard", str(board_dir / "bench.toml"), "--out", str(other)]) == 2
    assert "holds files formation-mj did not write" in capsys.readouterr().err
    assert (other / "mine.txt").read_text() == "keep"
    assert sorted(p.name for p in out.iterdir()) == ["corridor.toml", "crossing-mirror.toml"]


def test_the_shipped_leaderboard_loads():
    board = load_leaderboard(REPO / "sweeps" / "leaderboard.toml")
    labels = [c.label for c in board.configs]
    assert labels[:6] == ["cosic2013", "cosic2013 + cbf", "cosic2013 (scale)",
                          "cosic2013 (scale) + cbf", "orca", "orca + cbf"]
    assert {s.name for s in board.scenarios} == {p.stem for p in SCENARIOS.glob("*.toml")}
    assert board.plants == ("mujoco", "kinematic") and board.seeds == (0, 1)
    doc = board.to_json()
    na = {(board.configs[c].label, board.scenarios[s].name) for c, s, _ in board.not_applicable}
    # orca (and go_to_slot, when installed) read neither the scan nor the radio
    assert {("orca", "paper-sensing"), ("orca + cbf", "paper-sensing")} <= na
    assert {s for _, s in na} == {"paper-sensing"}
    assert not [c for c, _ in na if c.startswith("cosic2013")]
    assert len(doc["runs"]) == (len(board.configs) * len(board.scenarios) - len(na)) * 2 * 2
    json.dumps(doc)


def test_a_perception_the_controller_does_not_read_is_not_applicable(board_dir, capsys):
    """ORCA reads neither the scan nor the radio: on a scenario that gives them it is not
    run, and the report says so instead of counting failed runs."""
    shutil.copy(SCENARIOS / "paper-sensing.toml", board_dir / "scen")
    (board_dir / "bench.toml").write_text(SIMPLE.replace("duration = 3.0", "duration = 0.5"))
    board = load_leaderboard(board_dir / "bench.toml")
    names = [s.name for s in board.scenarios]
    orca = [c.index for c in board.configs if c.controller.name == "orca"]
    assert {(c, names[s]) for c, s, _ in board.not_applicable} == {
        (c, "paper-sensing") for c in orca}
    assert all("sensing.obstacles" in why for _, _, why in board.not_applicable)
    runs = board.runs()
    per = len(board.plants) * len(board.seeds)
    assert len(runs) == (len(board.configs) * len(names) - len(orca)) * per
    assert not [r for r in runs if r.config in orca and names[r.scenario] == "paper-sensing"]
    text = markdown(board, [])
    assert "## Not applicable (not run)" in text and "orca on paper-sensing" in text
    assert f"less {len(orca) * per} not applicable" in text
