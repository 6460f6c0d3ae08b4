"""The paper scenario end to end on both plants, and determinism.

Limits carry headroom over the values measured when they were written
(2-core x86_64, MuJoCo 4.0.1; README "Results"): they catch a regression,
they are not tuned to pass.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest
from conftest import SCENARIOS

from formation_mj.cli import main
from formation_mj.metrics import TIMING_KEYS

PAPER = SCENARIOS / "paper.toml"


def run(out: Path, *args: str) -> dict:
    assert main(["run", str(PAPER), "--out", str(out), *args]) == 0
    return json.loads((out / "metrics.json").read_text())


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("paper")
    out = {}
    for plant in ("mujoco", "kinematic"):
        out[plant] = base / plant
        run(out[plant], "--plant", plant)
    return out


def metrics(path: Path) -> dict:
    return json.loads((path / "metrics.json").read_text())


@pytest.mark.parametrize("plant", ["mujoco", "kinematic"])
def test_paper_scenario_reaches_the_goal_without_robot_contact(runs, plant):
    m = metrics(runs[plant])
    assert m["completed"] and m["reached_goal"], m
    assert m["goal_time_s"] < 42.0  # planned arrival 37.1 s
    robot_pairs = [c for c in m["contacts"] if not c["b"].startswith("obstacle")]
    assert robot_pairs == [], robot_pairs
    assert m["min_robot_gap_m"] > 0.05
    # switches to convoy (gates between obstacles 1-2 and 3-4) and back
    modes = [s["to"] for s in m["mode_switches"]]
    assert modes[:1] == ["convoy"] and modes[-1] == "formation", modes
    r = m["robots"]
    assert r["leader"]["rms_tracking_error_m"] < 0.06
    assert r["follower1"]["rms_tracking_error_m"] < 0.15
    assert r["follower2"]["rms_tracking_error_m"] < 0.3
    for name in r:
        assert r[name]["min_obstacle_clearance_m"] > 0.1, name
        assert r[name]["saturation_fraction"] < 0.15, name
    # the leader drives about the planned 12.38 m
    assert r["leader"]["path_length_m"] == pytest.approx(m["planned_path_length_m"], rel=0.05)


def test_kinematic_plant_has_no_physics_contacts(runs):
    assert metrics(runs["kinematic"])["physics_steps"] == 0
    assert metrics(runs["kinematic"])["contacts"] == []


def sha(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


@pytest.mark.parametrize("plant", ["mujoco", "kinematic"])
def test_same_scenario_same_bytes(runs, tmp_path, plant):
    again = tmp_path / "again"
    run(again, "--plant", plant)
    assert sha(again / "timeseries.parquet") == sha(runs[plant] / "timeseries.parquet")
    a, b = metrics(again), metrics(runs[plant])
    for k in TIMING_KEYS:
        a.pop(k), b.pop(k)
    assert a == b


@pytest.mark.parametrize("plant", ["mujoco", "kinematic"])
def test_papers_own_gains_saturate_the_wheels(tmp_path, plant):
    # The paper's a_v = 66.68 is 4x the kinematic 1/r: bang-bang on the limits.
    m = run(tmp_path / "p", "--plant", plant, "--set", "control.preset=paper")
    assert m["completed"]
    for name, r in m["robots"].items():
        assert r["saturation_fraction"] > 0.9, (name, r)
    if plant == "kinematic":
        # "tracking error around 4-5 cm" on the ideal plant
        assert 0.03 < m["robots"]["leader"]["rms_tracking_error_m"] < 0.07
