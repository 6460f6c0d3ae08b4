"""The options that select the paper's printed reading, each pinned by hand-computed values.

``[control.cosic2013] footprint``, ``derivative`` / ``derivative_tau``,
``heading_ts`` and ``[switching] trigger`` (docs/paper-choices.md). Their
defaults keep the library runs bit for bit (tests/test_golden.py).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import SCENARIOS

from formation_mj.control.interface import Observation, StepOutput
from formation_mj.scenario import load_scenario, parse_scenario
from formation_mj.simulation import prepare
from formation_mj.simulation.loop import setup_of
from formation_mj.testing import run_scenario

H = 0.01  # the control period [s]


def doc(**extra) -> dict:
    """Leader along +x from the origin; one follower 0.8 m behind, 0.4 m to the right."""
    raw = {
        "name": "options", "duration": 0.05,
        "path": {"start": [0.0, 0.0], "goal": [4.0, 0.0]},
        "leader": {"start": [0.0, 0.0, 0.0]},
        "followers": [{"start": [-0.8, -0.4, 0.0], "p": 0.8, "q": 0.4}],
    }
    for key, value in extra.items():
        raw[key] = value
    return raw


def controller(raw: dict, plant: str = "kinematic"):
    prep = prepare(parse_scenario(raw, "<test>", plant=plant))
    c = prep.controller()
    c.reset(setup_of(prep))
    return c, prep


# -- footprint -----------------------------------------------------------------------------

@pytest.mark.parametrize(("footprint", "gap", "k2"), [
    # Obstacle centre 1.07 m from the leader, radius 0.3 m: the gap is
    # 1.07 - 0.3 - 0.18 = 0.59 m with the bumper, 1.07 - 0.3 - 0.15 = 0.62 m with b.
    # Eq. (9), leader: K2 = K2_max (1 - d/d_kO) = 0.7 (1 - 0.59/0.6) inside d_kO = 0.6 m.
    ("bumper", 0.59, 0.7 * (1.0 - 0.59 / 0.6)),
    ("b", 0.62, 0.0),
])
def test_the_footprint_is_what_the_controllers_subtract(footprint, gap, k2):
    raw = doc(obstacles=[{"center": [0.0, 1.07], "radius": 0.3}],
              control={"cosic2013": {"footprint": footprint}})
    c, prep = controller(raw)
    g = prep.geometry
    want = g.footprint_radius if footprint == "bumper" else g.half_track
    np.testing.assert_array_equal(c._gains.footprint, want)
    assert c._switch.clear[0] == pytest.approx(want[1] + 0.05)
    n = g.n_robots
    out = StepOutput.allocate(n, len(c.signals))
    pose = prep.plant.poses()
    c.step(Observation(0, 0.0, pose, np.zeros((n, 2))), out)
    names = [s.name for s in c.signals]
    assert out.signals[names.index("k2"), 0] == pytest.approx(k2, abs=1e-12)
    assert 1.07 - 0.3 - want[0] == pytest.approx(gap)
    # The bumper stays the collider: the model's footprint is unchanged.
    assert g.footprint_radius[0] == 0.18


# -- derivative ----------------------------------------------------------------------------

def test_the_filtered_derivative_is_a_first_order_low_pass():
    """v ← v + α (v_raw − v), α = h / (τ + h), for v* (eq. 2) and eq. (7)'s velocities."""
    tau = 0.09
    alpha = H / (tau + H)
    raw = doc(control={"cosic2013": {"derivative": "filtered", "derivative_tau": tau}})
    c, prep = controller(raw)
    ref = doc()
    c0, _ = controller(ref)
    n = prep.geometry.n_robots
    assert c._gains.deriv_alpha == pytest.approx([alpha] * n)
    assert np.all(c0._gains.deriv_alpha == 1.0)
    out, out0 = (StepOutput.allocate(n, len(c.signals)) for _ in range(2))
    start = prep.plant.poses()
    poses = [start + np.array([[0.01 * k, 0.002 * k * k, 0.0]] * n) for k in range(4)]
    filt_vel, filt_ref = np.zeros((n, 2)), np.zeros(2)
    prev_ref = None
    for k, pose in enumerate(poses):
        obs = Observation(k, k * H, pose, np.zeros((n, 2)))
        c.step(obs, out)
        c0.step(Observation(k, k * H, pose.copy(), np.zeros((n, 2))), out0)
        raw_vel = (pose[:, :2] - (poses[k - 1] if k else start)[:, :2]) / H
        np.testing.assert_allclose(c0._state.vel, raw_vel, atol=1e-12)  # the paper's
        filt_vel = filt_vel + alpha * (raw_vel - filt_vel)
        np.testing.assert_allclose(c._state.vel, filt_vel, atol=1e-12)
        # v* of follower 1: the backward difference of its eq. (2) slot, filtered.
        slot = out.reference[1, :2].copy()
        if prev_ref is not None:
            raw_ref = (slot - prev_ref) / H
            np.testing.assert_allclose(c0._state.v_ref[1], raw_ref, atol=1e-9)
            filt_ref = filt_ref + alpha * (raw_ref - filt_ref)
        np.testing.assert_allclose(c._state.v_ref[1], filt_ref, atol=1e-9)
        prev_ref = slot


def test_the_derivative_options_are_validated():
    for bad, key in (({"derivative": "smooth"}, "derivative"),
                     ({"derivative_tau": -1}, "derivative_tau"),
                     ({"footprint": "wheel"}, "footprint")):
        with pytest.raises(Exception) as err:
            parse_scenario(doc(control={"cosic2013": bad}), "<test>")
        assert f"control.cosic2013.{key}" in str(err.value)


def test_the_older_spelling_reaches_the_options():
    sc = load_scenario(SCENARIOS / "paper.toml", overrides={
        "control.footprint": "b", "control.derivative": "filtered",
        "control.heading_ts": 0.0373, "switching.trigger": "paper"})
    cfg = sc.control.config
    assert (cfg.footprint, cfg.derivative, cfg.heading_ts) == ("b", "filtered", 0.0373)
    assert sc.switching.trigger == "paper"


# -- heading_ts ----------------------------------------------------------------------------

def test_heading_ts_divides_the_heading_error_of_eq_5():
    """Eq. (5): Δφ_z = (φ* − φ) / T_s; with a_φ the wheels differ by 2 a_φ Δφ_z."""
    c, _ = controller(doc(control={"cosic2013": {"heading_ts": 0.05}}))
    c1, _ = controller(doc())
    assert np.all(c._gains.ts == 0.05) and np.all(c1._gains.ts == H)


# -- the switching trigger -----------------------------------------------------------------

def test_the_paper_trigger_fires_when_the_virtual_follower_first_overlaps():
    """The follower's slot runs along y = -0.4 (q = 0.4 to the right of the leader's
    path along +x). An obstacle of radius 0.3 m centred at (3.0, -0.8): the slot's
    disc of radius b + margin = 0.15 m first overlaps it when the slot is
    sqrt(0.45² − 0.4²) = 0.206 m before x = 3.0. The recorded formation slot
    (eq. 2 on the leader's realised path) tells the step that happens; the
    convoy must form on that very step."""
    raw = doc(duration=24.0, obstacles=[{"center": [3.0, -0.8], "radius": 0.3}],
              switching={"trigger": "paper", "margin": 0.0},
              control={"cosic2013": {"footprint": "b", "preset": "smooth"}})
    raw["path"]["goal"] = [7.0, 0.0]
    res = run_scenario(raw, plant="kinematic")
    s = res.record.series
    gap = np.hypot(s["formation_x"][:, 1] - 3.0, s["formation_y"][:, 1] + 0.8) - 0.3 - 0.15
    first = int(np.flatnonzero(gap < 0.0)[0])
    assert s["formation_x"][first, 1] == pytest.approx(3.0 - math.sqrt(0.45**2 - 0.4**2),
                                                       abs=0.01)
    switches = res.metrics["mode_switches"]
    assert switches[0] == {"t": pytest.approx(first * H, abs=1e-9), "to": "convoy"}
    # And back once every slot has been clear for hold_distance (0.5 m) of leader travel.
    clear_again = int(np.flatnonzero(gap[first:] >= 0.0)[0]) + first
    assert switches[1]["to"] == "formation" and switches[1]["t"] > clear_again * H


def test_the_lookahead_trigger_forms_the_convoy_earlier():
    raw = doc(duration=16.0, obstacles=[{"center": [3.0, -0.8], "radius": 0.3}],
              switching={"margin": 0.0}, control={"cosic2013": {"footprint": "b",
                                                                "preset": "smooth"}})
    paper = dict(raw, switching={"margin": 0.0, "trigger": "paper"})
    early = run_scenario(raw, plant="kinematic").metrics["mode_switches"][0]["t"]
    late = run_scenario(paper, plant="kinematic").metrics["mode_switches"][0]["t"]
    # The look-ahead sees the obstacle 1 m of plan ahead and along the slot's way.
    assert early < late - 1.0


def test_an_unknown_trigger_is_refused_naming_the_key():
    with pytest.raises(Exception) as err:
        parse_scenario(doc(switching={"trigger": "sometimes"}), "<test>")
    assert "switching.trigger: must be one of 'lookahead', 'paper'" in str(err.value)
