"""The ``orca`` baseline controller: NH-ORCA conversion, obstacle polygons, config, runs.

Numbers are computed by hand from the equations in
:mod:`formation_mj.control.orca` (Alonso-Mora et al., DARS 2010, for the
differential-drive tracking).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from conftest import SCENARIOS

from formation_mj.cli import main
from formation_mj.control.orca import (
    Orca,
    OrcaConfig,
    circle_polygon,
    nh_orca_one,
    obstacle_pad,
    parse_config,
)
from formation_mj.scenario import load_scenario
from formation_mj.scenario.registry import load
from formation_mj.scenario.validation import Invalid
from formation_mj.testing import run_scenario

R, B, WMAX = 0.06, 0.15, 15.0  # the paper's leader: wheel radius, half track [m], limit [rad/s]


def wheels(ux, uy, phi=0.0, k=1.0, eps=10.0, stop=0.0, wmax=WMAX):
    return nh_orca_one(ux, uy, phi, k, eps, stop, R, B, wmax)


# -- velocity -> wheels ------------------------------------------------------------------

def test_pure_forward_is_v_over_r_on_both_wheels():
    w_l, w_r, v, w, theta, kept, sat = wheels(0.3, 0.0)
    assert (w_l, w_r) == pytest.approx((5.0, 5.0))  # 0.3 / 0.06
    assert (v, w, theta, kept, sat) == (pytest.approx(0.3), 0.0, 0.0, 1.0, False)
    # Heading π/4 and u along it: the same.
    c = 0.3 / math.sqrt(2.0)
    assert wheels(c, c, phi=math.pi / 4)[:2] == pytest.approx((5.0, 5.0))


def test_u_behind_the_robot_is_a_pure_turn():
    # θ = π: v = |u| π sin π / (2 (1 - cos π)) = 0, ω = k π = π rad/s,
    # ω_R = b ω / r = 0.15 π / 0.06 = 7.853982 rad/s, ω_L = -ω_R.
    w_l, w_r, v, w, theta, _, sat = wheels(-0.3, 0.0)
    assert v == pytest.approx(0.0, abs=1e-15)
    assert w == pytest.approx(math.pi) and abs(theta) == pytest.approx(math.pi)
    assert (w_l, w_r) == pytest.approx((-7.853982, 7.853982))
    assert not sat


def test_u_to_the_left_drives_an_arc_at_nh_orca_speed():
    # θ = π/2, k = 1: v = 0.3 · (π/2) · 1 / 2 = 0.235619 m/s, ω = π/2 rad/s;
    # ω_R = (0.235619 + 0.15 · 1.570796) / 0.06 = 7.853982, ω_L = 0.
    w_l, w_r, v, w, theta, kept, sat = wheels(0.0, 0.3)
    assert v == pytest.approx(0.235619, abs=1e-6)
    assert w == pytest.approx(math.pi / 2) and theta == pytest.approx(math.pi / 2)
    assert (w_l, w_r) == pytest.approx((0.0, 7.853982), abs=1e-6)
    assert kept == 1.0 and not sat


def test_wheel_limit_scales_both_wheels_and_keeps_the_curvature():
    # θ = -π/2, k = 10: v = 0.235619, ω = -15.707963; ω_L = (v + b·15.708) / r
    # = 43.196899, ω_R = -35.342917; scaled by 15 / 43.196899 = 0.347248:
    # ω_L = 15, ω_R = -12.272727 (the ratio -0.818182 is kept).
    w_l, w_r, v, w, _, _, sat = wheels(0.0, -0.3, k=10.0)
    assert sat
    assert (w_l, w_r) == pytest.approx((15.0, -12.272727), abs=1e-6)
    f = 15.0 / 43.196899
    assert (v, w) == pytest.approx((0.235619 * f, -15.707963 * f), rel=1e-5)
    assert v / w == pytest.approx(-0.3 * (math.pi / 4) / (10 * math.pi / 2))  # same turn radius


def test_tracking_bound_shrinks_u_to_epsilon():
    # θ = π/2, k = 2 (T = 0.5 s), ε = 0.04 m: the bound is
    # ε / (T sin(π/4)) = 0.04 / (0.5 · 0.707107) = 0.113137 m/s, kept 0.377124;
    # v = 0.113137 · π/4 = 0.088858 m/s.
    _, _, v, w, _, kept, _ = wheels(0.0, 0.3, k=2.0, eps=0.04)
    assert kept == pytest.approx(0.377124, abs=1e-6)
    assert v == pytest.approx(0.088858, abs=1e-6)
    assert w == pytest.approx(math.pi)


@pytest.mark.parametrize("theta", [0.05, 0.5, 1.0, 2.0, 3.0])
def test_arc_error_is_largest_at_T_and_is_the_closed_form(theta):
    """NH-ORCA's arc (ω = θ/T, v from nh_orca_one) against p + u t: max error |u| T |sin(θ/2)|."""
    speed, k = 0.4, 2.0
    _, _, v, w, th, _, sat = wheels(speed * math.cos(theta), speed * math.sin(theta), k=k,
                                    wmax=100.0)
    assert not sat
    assert th == pytest.approx(theta)
    t_turn = 1.0 / k
    t = np.linspace(0.0, t_turn, 20001)
    arc = np.stack([v / w * np.sin(w * t), v / w * (1.0 - np.cos(w * t))], axis=-1)
    line = speed * t[:, None] * np.array([math.cos(theta), math.sin(theta)])
    err = np.linalg.norm(arc - line, axis=1)
    assert err.argmax() == t.size - 1
    assert err.max() == pytest.approx(speed * t_turn * abs(math.sin(theta / 2)), rel=1e-9)


def test_below_stop_speed_the_robot_stops():
    assert wheels(0.004, 0.003, stop=0.01)[:2] == (0.0, 0.0)
    assert wheels(0.006, 0.008, stop=0.005)[0] != 0.0


# -- obstacle polygons -------------------------------------------------------------------

@pytest.mark.parametrize(("center", "radius", "sides"),
                         [((1.5, 2.4), 0.5, 16), ((-7.0, 3.0), 0.2, 3), ((50.0, -40.0), 0.3, 8),
                          ((0.0, 0.0), 1.0, 64)])
def test_polygon_is_ccw_and_encloses_the_circle(center, radius, sides):
    c = np.array(center)
    for poly in (circle_polygon(c, radius, sides),
                 circle_polygon(c, radius, sides).astype(np.float32).astype(float)):
        assert poly.shape == (sides, 2)
        nxt = np.roll(poly, -1, axis=0)
        area = 0.5 * np.sum(poly[:, 0] * nxt[:, 1] - nxt[:, 0] * poly[:, 1])
        assert area > 0  # counter-clockwise
        # Every edge's line is at least R from the centre, the centre on its left:
        # the whole disc is inside the (convex) polygon.
        edge = nxt - poly
        to_c = c - poly
        cross = edge[:, 0] * to_c[:, 1] - edge[:, 1] * to_c[:, 0]
        dist = cross / np.linalg.norm(edge, axis=1)
        assert dist.min() >= radius
        # ... and so is every sampled boundary point of the circle.
        a = np.linspace(0.0, 2.0 * np.pi, 7200, endpoint=False)
        pts = c + radius * np.stack([np.cos(a), np.sin(a)], axis=-1)
        e0 = poly[None, :, :]
        rel = pts[:, None, :] - e0
        side = edge[None, :, 0] * rel[..., 1] - edge[None, :, 1] * rel[..., 0]
        assert (side >= 0).all()
    # Tangent, not loose: the apothem is R plus the float32 pad only.
    poly = circle_polygon(c, radius, sides)
    mid = 0.5 * (poly + np.roll(poly, -1, axis=0))
    assert np.linalg.norm(mid - c, axis=1) == pytest.approx(radius + obstacle_pad(c, radius))


# -- config ------------------------------------------------------------------------------

@pytest.mark.parametrize(("table", "message"), [
    ({"time_horizon": -1}, "control.orca.time_horizon: must be > 0, got -1"),
    ({"time_horizon_obst": 0}, "control.orca.time_horizon_obst: must be > 0, got 0"),
    ({"neighbor_dist": "far"}, "control.orca.neighbor_dist: expected a number"),
    ({"max_neighbors": 0}, "control.orca.max_neighbors: must be >= 1, got 0"),
    ({"max_neighbors": 2.5}, "control.orca.max_neighbors: expected an integer"),
    ({"obstacle_sides": 2}, "control.orca.obstacle_sides: must be >= 3, got 2"),
    ({"max_speed_factor": 0.0}, "control.orca.max_speed_factor: must be in (0, 1], got 0.0"),
    ({"max_speed_factor": 1.5}, "control.orca.max_speed_factor: must be in [0, 1], got 1.5"),
    ({"safety_margin": -0.1}, "control.orca.safety_margin: must be >= 0, got -0.1"),
    ({"tracking_error": 0}, "control.orca.tracking_error: must be > 0, got 0"),
    ({"heading_gain": -2}, "control.orca.heading_gain: must be > 0, got -2"),
    ({"switching": "yes"}, "control.orca.switching: expected true or false"),
    ({"horizon": 1.0}, "control.orca.horizon: unknown key"),
])
def test_config_errors_name_the_key(table, message):
    with pytest.raises(Invalid) as bad:
        parse_config(table, "control.orca")
    assert str(bad.value).startswith(message), str(bad.value)


def test_config_defaults_and_values():
    assert parse_config({}, "control.orca") == OrcaConfig()
    cfg = parse_config({"time_horizon": 3, "switching": False, "obstacle_sides": 8},
                       "control.orca")
    assert (cfg.time_horizon, cfg.switching, cfg.obstacle_sides) == (3.0, False, 8)


def test_bad_orca_override_exits_2_naming_the_key(tmp_path, capsys):
    code = main(["run", str(SCENARIOS / "paper.toml"), "--out", str(tmp_path / "o"),
                 "--set", "control.controller=orca", "--set", "control.orca.time_horizon=-1"])
    assert code == 2
    assert "control.orca.time_horizon: must be > 0, got -1" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_registered_and_does_not_import_mujoco_or_pyrvo_on_load():
    assert load("orca") is Orca
    code = ("import sys\nimport formation_mj.control.orca\n"
            "print('mujoco' in sys.modules, 'pyrvo' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.split() == ["False", "False"]


@pytest.mark.parametrize("path", sorted(SCENARIOS.glob("*.toml")), ids=lambda p: p.stem)
def test_every_library_scenario_takes_orca(path):
    sc = load_scenario(path, overrides={"control.controller": "orca"})
    assert sc.control.controller == "orca" and sc.control.config == OrcaConfig()


# -- closed loop -------------------------------------------------------------------------

def head_on(avoidance: bool) -> dict:
    """Leader along +x; the follower starts 3 m ahead of it facing it, its slot
    0.8 m behind the leader: its way to the slot runs through the leader."""
    return {
        "name": "head_on", "duration": 14.0,
        "path": {"start": [0.0, 0.0], "goal": [3.0, 0.0]},
        "leader": {"start": [0.0, 0.0, 0.0]},
        "followers": [{"start": [3.0, 0.05, math.pi], "p": 0.8, "q": 0.0}],
        "control": {"controller": "orca", "orca": {"avoidance": avoidance}},
    }


def test_head_on_orca_keeps_them_apart_where_straight_driving_collides():
    apart = run_scenario(head_on(True), plant="kinematic")
    straight = run_scenario(head_on(False), plant="kinematic")
    assert straight.metrics["min_robot_gap_m"] < -0.2  # they drive into each other
    assert straight.overlaps
    assert apart.metrics["min_robot_gap_m"] > 0.05
    assert not apart.overlaps and not apart.events
    assert apart.metrics["completed"] and apart.metrics["reached_goal"]
    # ORCA had to act: the follower's velocity was changed a lot.
    assert apart.metrics["robots"]["follower1"]["max_orca_change_m_s"] > 0.3


def test_paper_with_orca_on_the_kinematic_plant(tmp_path, capsys):
    out = tmp_path / "paper"
    code = main(["run", str(SCENARIOS / "paper.toml"), "--set", "control.controller=orca",
                 "--plant", "kinematic", "--no-rrd", "--no-mcap", "--no-figures",
                 "--out", str(out)])
    text = capsys.readouterr().out
    m = json.loads((out / "metrics.json").read_text())
    assert code == 0, text
    assert m["controller"] == "orca" and m["completed"]
    assert m["reached_goal"], f"did not reach the goal: {text}"
    assert m["goal_time_s"] < 42.0
    assert m["contacts"] == [] and m["geometric_overlaps"] == []
    assert m["min_robot_gap_m"] > 0.1
    assert [s["to"] for s in m["mode_switches"]] == ["convoy", "formation"]


@pytest.mark.parametrize("plant", ["kinematic", "mujoco"])
def test_same_inputs_same_bytes(plant):
    """RVO2 keeps no state between steps that the inputs do not set (built without OpenMP)."""
    a, b = (run_scenario(SCENARIOS / "paper.toml", plant=plant, duration=8.0,
                         control__controller="orca") for _ in range(2))
    assert a.record.steps == b.record.steps == 800
    assert a.record.table.tobytes() == b.record.table.tobytes()


def test_an_rvo2_failure_ends_the_run_with_exit_1(tmp_path, capsys, monkeypatch):
    """A non-finite velocity from RVO2 part-way is a failed run, outputs written."""
    import pyrvo

    real = pyrvo.RVOSimulator

    class Failing:
        def __init__(self) -> None:
            self._sim, self._steps = real(), 0

        def do_step(self) -> None:
            self._sim.do_step()
            self._steps += 1

        def get_agent_velocity(self, i: int):
            if self._steps >= 50:
                return pyrvo.Vector2(float("nan"), 0.0)
            return self._sim.get_agent_velocity(i)

        def __getattr__(self, name: str):
            return getattr(self._sim, name)

    monkeypatch.setattr(pyrvo, "RVOSimulator", Failing)
    out = tmp_path / "fail"
    code = main(["run", str(SCENARIOS / "paper.toml"), "--set", "control.controller=orca",
                 "--plant", "kinematic", "--duration", "2", "--no-rrd", "--no-mcap",
                 "--no-figures", "--out", str(out)])
    m = json.loads((out / "metrics.json").read_text())
    assert code == 1
    assert not m["completed"] and m["control_steps"] == 49
    assert "RVO2 gave a non-finite velocity" in m["failure"]
    assert "control step 49" in m["failure"]
    capsys.readouterr()

