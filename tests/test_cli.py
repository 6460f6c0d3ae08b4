"""The runner: exit codes, one-line errors, nothing written on bad input."""

from __future__ import annotations

import json

import pytest
from conftest import MINIMAL

from formation_mj.cli import main

RING = "".join(
    f"[[obstacles]]\ncenter = [{1.5 + 1.2 * c:.4f}, {1.2 * s:.4f}]\nradius = 0.3\n"
    for c, s in [(1, 0), (0.7071, 0.7071), (0, 1), (-0.7071, 0.7071), (-1, 0),
                 (-0.7071, -0.7071), (0, -1), (0.7071, -0.7071)]
)

SEMANTIC = [
    # (text, key in the message, words)
    (MINIMAL.replace("start = [0.0, 0.0, 0.0]", "start = [1.0, 1.4, 0.0]"),
     "leader.start", "starts inside obstacle1"),
    (MINIMAL.replace("start = [-0.8, -0.4, 0.0]", "start = [0.1, 0.1, 0.0]"),
     "followers[1].start", "overlaps 'leader' at the start"),
    (MINIMAL.replace("goal = [1.5, 0.0]", "goal = [1.0, 1.3]"), "path.goal",
     "inside obstacle1"),
    (MINIMAL.split("[[obstacles]]")[0].replace("goal = [1.5, 0.0]", "goal = [1.5, 0.05]")
     .replace("start = [0.0, 0.0]", "start = [-1.5, 0.0]")
     .replace("start = [0.0, 0.0, 0.0]", "start = [-1.5, 0.0, 0.0]")
     .replace("start = [-0.8, -0.4, 0.0]", "start = [-2.3, -0.4, 0.0]") + RING,
     "path", "no collision-free path"),
    (MINIMAL + '[path2]\nx = 1\n', "path2", "unknown key"),
    ("name = 'x'\nduration = [1.0\n", "", "TOML syntax error"),
]


@pytest.mark.parametrize(("text", "key", "words"), SEMANTIC)
def test_invalid_scenario_exits_2_with_one_message_and_writes_nothing(
        write_scenario, tmp_path, capsys, text, key, words):
    path = write_scenario(text)
    out = tmp_path / "out"
    code = main(["run", str(path), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert str(path) in lines[0] and words in lines[0], lines[0]
    if key:
        assert f": {key}: " in lines[0], lines[0]
    assert "Traceback" not in err
    assert not out.exists()
    assert not any(tmp_path.glob(".out.*")), "temporary output left behind"


def test_bad_override_exits_2(write_scenario, tmp_path, capsys):
    code = main(["run", str(write_scenario()), "--out", str(tmp_path / "o"),
                 "--set", "control.leader.kpp=3"])
    assert code == 2
    assert "control.leader.kpp: unknown key" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_bad_plant_is_a_usage_error(write_scenario, capsys):
    with pytest.raises(SystemExit) as info:
        main(["run", str(write_scenario()), "--plant", "ideal"])
    assert info.value.code == 2


def test_run_writes_metrics_and_timeseries(write_scenario, tmp_path, capsys):
    import pyarrow.parquet as pq

    out = tmp_path / "run"
    code = main(["run", str(write_scenario()), "--out", str(out), "--duration", "2",
                 "--plant", "kinematic"])
    assert code == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["plant"] == "kinematic" and m["control_steps"] == 200
    assert set(m["robots"]) == {"leader", "follower1"}
    table = pq.read_table(out / "timeseries.parquet")
    assert table.num_rows == 200 * 2
    for col in ("t", "robot", "x", "y", "phi", "ref_x", "ref_y", "ref_phi", "cmd_left",
                "cmd_right", "wheel_left", "wheel_right", "mode", "k1", "k2", "k3"):
        assert col in table.column_names
    assert "mini on the kinematic plant" in capsys.readouterr().out
    # A second run replaces the folder atomically.
    assert main(["run", str(write_scenario()), "--out", str(out), "--duration", "1",
                 "--plant", "kinematic"]) == 0
    assert json.loads((out / "metrics.json").read_text())["control_steps"] == 100
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run", "scenario.toml"]
