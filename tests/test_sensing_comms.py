"""The radio: rate, latency and seeded loss; the VAC and eq. (2) on what was received."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import MINIMAL, SCENARIOS

from formation_mj.control.neighbours import nearest_robots_into, nearest_robots_seen_into
from formation_mj.scenario import ScenarioError, load_scenario
from formation_mj.sensing.comms import Radio, wheel_velocity
from formation_mj.simulation import prepare
from formation_mj.testing import run_scenario

PAPER = SCENARIOS / "paper.toml"
RADIO = {"sensing.neighbours": "comms", "comms.rate_hz": 20, "comms.latency_s": 0.05,
         "comms.loss": 0.1}


def test_broadcasts_at_their_rate_arrive_after_their_latency():
    start = np.zeros((3, 3))
    radio = Radio(start, period_steps=5, latency_steps=3, loss=0.0,
                  rng=np.random.default_rng(0))
    held = []
    for k in range(40):
        pose = np.full((3, 3), float(k))
        radio.broadcast(k, pose, np.full((3, 2), 0.1 * k))
        radio.deliver(k)
        held.append((radio.stamp.copy(), radio.pose[:, 0].copy(), radio.age_s(k, 0.01)))
    stamps = np.array([h[0][0] for h in held])
    # the start state until the first message (taken at 0) arrives at 3, ...
    np.testing.assert_array_equal(stamps[:8], [0, 0, 0, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(stamps[8:14], [5, 5, 5, 5, 5, 10])
    assert held[8][1][0] == 5.0 and held[13][1][0] == 10.0
    ages = np.array([h[2][0] for h in held[3:]])
    assert ages.min() == pytest.approx(0.03) and ages.max() == pytest.approx(0.07)
    np.testing.assert_allclose(radio.velocity[:, 0], 0.1 * 35)
    assert radio.sent == 8 * 3 and radio.lost == 0 and radio.drops == []


def test_losses_are_seeded_and_at_their_rate():
    def run(seed):
        radio = Radio(np.zeros((4, 3)), 1, 0, 0.1, np.random.default_rng(seed))
        for k in range(5000):
            radio.broadcast(k, np.zeros((4, 3)), np.zeros((4, 2)))
            radio.deliver(k)
        return radio
    a, b, c = run(1), run(1), run(2)
    assert a.lost == b.lost and [d[0] for d in a.drops] == [d[0] for d in b.drops]
    assert a.lost != c.lost
    assert a.sent == 20000 and a.lost / a.sent == pytest.approx(0.1, abs=0.01)
    # a lost message leaves the older state held: the stamp does not advance
    radio = Radio(np.zeros((2, 3)), 1, 0, 1.0, np.random.default_rng(0))
    radio.broadcast(3, np.ones((2, 3)), np.ones((2, 2)))
    radio.deliver(3)
    assert (radio.stamp == 0).all() and (radio.pose == 0).all() and radio.lost == 2


def test_radio_rejects_bad_settings():
    for args in ((0, 0, 0.0), (1, -1, 0.0), (1, 0, 1.5)):
        with pytest.raises(ValueError):
            Radio(np.zeros((2, 3)), *args, rng=np.random.default_rng(0))


def test_wheel_velocity_is_eq_1():
    v = wheel_velocity(np.array([[0.0, 0.0, np.pi / 2]]), np.array([[5.0, 7.0]]),
                       np.array([0.06]))
    np.testing.assert_allclose(v, [[0.0, 0.36]], atol=1e-15)


def test_neighbours_as_received_are_eq_7_on_the_received_states():
    rng = np.random.default_rng(4)
    own = np.column_stack([rng.uniform(-3, 3, (40, 2)), rng.uniform(-np.pi, np.pi, 40)])
    vel = rng.normal(0, 0.3, (40, 2))
    fp = np.full(40, 0.18)
    a = [np.empty(40), np.empty(40), np.empty(40, np.int64), np.empty(40)]
    b = [np.empty(40), np.empty(40), np.empty(40, np.int64), np.empty(40)]
    nearest_robots_into(own, vel, fp, *a)
    nearest_robots_seen_into(own, vel, own, vel, fp, *b)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    # What robot i holds of the others is shifted: the gaps are to the held states.
    held = own.copy()
    held[:, :2] += rng.normal(0, 0.05, (40, 2))
    held_vel = rng.normal(0, 0.3, (40, 2))
    nearest_robots_seen_into(own, vel, held, held_vel, fp, *b)
    for i in range(40):
        d = np.hypot(held[:, 0] - own[i, 0], held[:, 1] - own[i, 1]) - 2 * 0.18
        d[i] = np.inf
        j = int(np.argmin(d))
        assert b[2][i] == j and b[0][i] == pytest.approx(d[j], abs=1e-12)
        u = (held[j, :2] - own[i, :2]) / np.hypot(*(held[j, :2] - own[i, :2]))
        assert b[3][i] == pytest.approx(-u @ (held_vel[j] - vel[i]), abs=1e-12)


def test_an_ideal_radio_is_nearly_the_truth():
    """A message every step, no latency, no loss: the others' poses are the truth;
    only the received velocities (from the wheels, eq. 1) differ from the pose
    differences the truth run uses for eq. (7)."""
    truth = run_scenario(PAPER)
    ideal = run_scenario(PAPER, overrides={"sensing.neighbours": "comms"})
    assert ideal.metrics["reached_goal"] and ideal.events == []
    assert ideal.metrics["sensing"]["messages_lost"] == 0
    for name in ("follower1", "follower2"):
        a = truth.metrics["robots"][name]["rms_formation_error_m"]
        b = ideal.metrics["robots"][name]["rms_formation_error_m"]
        assert b == pytest.approx(a, rel=0.05), name
        assert ideal.metrics["robots"][name]["max_state_age_s"] == 0.0


def test_paper_reaches_the_goal_over_a_lossy_radio():
    """20 Hz, 50 ms, 10 % loss on the MuJoCo plant (README: what it costs)."""
    res = run_scenario(PAPER, overrides={"plant": "mujoco", **RADIO})
    m = res.metrics
    assert m["reached_goal"] and res.events == []
    s = m["sensing"]
    assert s["messages_sent"] == 3 * 900
    assert s["messages_lost"] / s["messages_sent"] == pytest.approx(0.1, abs=0.02)
    ages = [m["robots"][r]["max_state_age_s"] for r in ("leader", "follower1", "follower2")]
    assert min(ages) >= 0.09  # latency + one period less a step, at least
    assert len(res.record.drops) > 0
    age = res.record.trimmed().series["state_age"]
    assert age[5:].min() == pytest.approx(0.05)  # from the first arrival: >= the latency


def test_a_controller_without_comms_is_refused(write_scenario):
    path = write_scenario(MINIMAL + "[control]\ncontroller = \"orca\"\n"
                          "[sensing]\nneighbours = \"comms\"\n")
    with pytest.raises(ScenarioError) as info:
        prepare(load_scenario(path))
    assert info.value.key == "sensing.neighbours"
