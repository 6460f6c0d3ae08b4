"""``formation-mj paper-report``: the claims of §5, the same numbers as ``formation-mj run``."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import SCENARIOS

from formation_mj.cli import main
from formation_mj.scenario import load_scenario
from formation_mj.tools.paper_report import CLAIMS, FIG6_AXES, measure, run_report
from formation_mj.tools.pipeline import run


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("report") / "r"
    return run_report(out)


def test_the_report_has_every_claim_for_every_run(report):
    out, numbers = report
    assert sorted(p.name for p in out.iterdir()) == [
        ".formation-mj.json", "paper-report.json", "paper-report.md", "paper-report.png"]
    md = (out / "paper-report.md").read_text()
    for c in CLAIMS:
        row = next(ln for ln in md.splitlines() if ln.startswith(f"| {c.key} |"))
        assert row.count("**agrees**") + row.count("**differs**") == 4, row
        assert c.statement in row
    assert json.loads((out / "paper-report.json").read_text()) == numbers


def test_its_numbers_are_those_of_formation_mj_run(report, tmp_path, capsys):
    _, numbers = report
    for variant, name in (("faithful", "paper-faithful"), ("library", "paper")):
        for plant in ("mujoco", "kinematic"):
            out = tmp_path / f"{variant}-{plant}"
            main(["run", str(SCENARIOS / f"{name}.toml"), "--plant", plant, "--out", str(out),
                  "--no-rrd", "--no-mcap", "--no-figures"])
            m = json.loads((out / "metrics.json").read_text())
            r = numbers["runs"][variant][plant]
            assert r["goal"]["goal_time_s"] == m["goal_time_s"]
            assert r["vehicles"]["min_robot_gap_m"] == m["min_robot_gap_m"]
            assert r["switching"]["switches"] == m["mode_switches"]
            for robot, w in r["wheels"]["robots"].items():
                mr = m["robots"][robot]
                assert min(w["left"]["min"], w["right"]["min"]) == pytest.approx(
                    mr["wheel_cmd_min_rad_s"], abs=1e-9)
                assert w["saturation_fraction"] == mr["saturation_fraction"]
    capsys.readouterr()


def test_what_the_runs_show(report):
    """The measured verdicts (docs/paper-reading.md, README): the faithful variant on
    MuJoCo misses the goal; every run switches to the convoy and back; no run keeps
    the leader's wheels inside Fig. 6's axes."""
    _, n = report
    runs = n["runs"]
    assert not runs["faithful"]["mujoco"]["goal"]["agrees"]
    assert runs["faithful"]["kinematic"]["goal"]["goal_time_s"] == pytest.approx(37.11)
    assert runs["faithful"]["kinematic"]["switching"]["convoys"] == 3
    assert runs["library"]["mujoco"]["switching"]["convoys"] == 1
    for v in ("faithful", "library"):
        for p in ("mujoco", "kinematic"):
            assert runs[v][p]["switching"]["agrees"] and runs[v][p]["vehicles"]["agrees"]
            assert not runs[v][p]["wheels"]["agrees"]


def test_the_touch_claim_agrees_for_a_graze_of_up_to_2_cm():
    """Move follower1's recorded path onto obstacle 2's surface: clearance -1 cm agrees,
    -3 cm is more than "slightly", +1 cm does not touch."""
    res = run(load_scenario(SCENARIOS / "paper.toml", plant="kinematic",
                            overrides={"duration": 2.0}))
    g = res.prepared.geometry
    f1, o2 = g.robot_names.index("follower1"), g.obstacle_names.index("obstacle2")
    s = res.record.series
    reach = g.obstacle_radii[o2] + g.footprint_radius[f1]
    for clearance, agrees in ((-0.01, True), (-0.03, False), (0.01, False)):
        s["x"][:, f1] = g.obstacle_centers[o2, 0] + reach + clearance + np.linspace(0, 1, len(
            s["x"]))
        s["y"][:, f1] = g.obstacle_centers[o2, 1]
        got = measure(res)["obstacle2"]
        assert got["min_clearance_m"] == pytest.approx(clearance, abs=1e-9)
        assert got["agrees"] is agrees


def test_fig6_axes_are_the_papers():
    assert FIG6_AXES["leader"] == {"left": (-10.0, 15.0), "right": (-10.0, 15.0)}
    assert FIG6_AXES["follower1"]["right"] == (-30.0, 30.0)


def test_the_command_writes_and_refuses_a_foreign_folder(tmp_path, capsys):
    (tmp_path / "mine.txt").write_text("x")
    assert main(["paper-report", "--out", str(tmp_path)]) == 2
    assert "holds files formation-mj did not write" in capsys.readouterr().err
    assert (tmp_path / "mine.txt").read_text() == "x"
