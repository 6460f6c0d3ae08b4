"""What the CBF filter promises over the whole library (docs/safety.md, "Measured").

With ``[safety] filter = "cbf"`` and its default settings: no robot–robot and
no robot–obstacle contact event, on both plants, for every library scenario
with ``cosic2013`` and with ``orca`` (but ``paper-sensing``, whose scan and
radio ``orca`` does not read), and for ``paper-noise`` (5 mm of pose
noise) over seeds 0–4; the goal is still reached. The one exception to the
goal, measured and documented: ORCA misses it on ``paper-noise`` with or
without the filter (its followers' slots wander under the noisy leader path
once the leader stops), and ``cosic2013`` with the paper's own bang-bang gains
(``paper-faithful``) misses it on the MuJoCo plant with or without the
filter (its wheels sit on their limits; without the filter a follower sticks
to an obstacle), so these are asserted as they are.

Run through ``formation-mj leaderboard``'s machinery on two workers.
"""

from __future__ import annotations

from pathlib import Path

import pyarrow.parquet as pq
import pytest
from conftest import SCENARIOS

from formation_mj.tools.leaderboard import load_leaderboard, run_leaderboard

LIBRARY = sorted(p.stem for p in SCENARIOS.glob("*.toml"))


def board(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / f"{name}.toml"
    p.write_text(text)
    return p


@pytest.fixture(scope="module")
def rows(tmp_path_factory) -> list[dict]:
    tmp = tmp_path_factory.mktemp("safety-library")
    lib = board(tmp, "library", f"""\
controllers = ["cosic2013", "orca"]
safety = ["cbf"]
scenarios = ["{SCENARIOS}"]
plants = ["mujoco", "kinematic"]
""")
    noisy = board(tmp, "noisy", f"""\
controllers = ["cosic2013"]
safety = ["cbf"]
scenarios = ["{SCENARIOS / 'paper-noise.toml'}"]
plants = ["mujoco", "kinematic"]
seeds = 5
""")
    out: list[dict] = []
    for f in (lib, noisy):
        res = run_leaderboard(load_leaderboard(f), tmp / f"out-{f.stem}", workers=2)
        assert res.counts["ok"] == len(res.runs), res.counts
        out += pq.read_table(tmp / f"out-{f.stem}" / "results.parquet").to_pylist()
    return out


def test_every_run_is_covered(rows):
    lib = {(r["controller"], r["scenario"], r["plant"]) for r in rows if r["seed"] == 0}
    # orca reads neither the scan nor the radio of paper-sensing: not applicable
    assert lib == {(c, s, p) for c in ("cosic2013", "orca") for s in LIBRARY
                   for p in ("mujoco", "kinematic")
                   if (c, s) != ("orca", "paper-sensing")}
    noisy = {(r["plant"], r["seed"]) for r in rows
             if r["scenario"] == "paper-noise" and r["controller"] == "cosic2013"}
    assert noisy == {(p, s) for p in ("mujoco", "kinematic") for s in range(5)}


def test_no_contact_event_anywhere(rows):
    touched = [(r["run_id"], r["robot_robot_contacts"], r["robot_obstacle_contacts"])
               for r in rows if r["robot_robot_contacts"] or r["robot_obstacle_contacts"]]
    assert touched == []
    assert min(r["min_robot_gap_m"] for r in rows) > 0.05


def test_the_goal_is_reached(rows):
    missed = sorted({(r["controller"], r["scenario"], r["plant"]) for r in rows
                     if not r["reached_goal"]})
    assert missed == [("cosic2013", "paper-faithful", "mujoco"),
                      ("orca", "paper-noise", "kinematic"), ("orca", "paper-noise", "mujoco")]
    assert all(r["success"] for r in rows if r["controller"] == "cosic2013"
               and (r["scenario"], r["plant"]) != ("paper-faithful", "mujoco"))


def test_the_filter_rarely_needs_its_slack(rows):
    """Measured: 0 infeasible steps everywhere but paper-noise (0-3 per run) and the
    paper's bang-bang gains on the ideal plant (paper-faithful: 36)."""
    assert max(r["safety_infeasible_steps"] for r in rows) <= 50
    assert all(r["safety_infeasible_steps"] <= 10 for r in rows
               if r["scenario"] != "paper-faithful")
    assert all(r["safety_infeasible_steps"] == 0 for r in rows
               if r["scenario"] not in ("paper-noise", "paper-faithful"))
