"""Formation switching with look-ahead, ramp and hysteresis on a hand-built case.

Leader drives straight along +x. Obstacle (5, -0.6), r = 0.3. Followers
(p, q) = (0.8, +0.4) and (0.8, -0.4), footprint 0.18 m, margin 0.05 m: the
right slot (y = -0.4) collides while |x - 5| < sqrt(0.53^2 - 0.2^2) = 0.4908,
the left slot and the leader never do.
"""

import numpy as np
import pytest

from formation_mj.control.switching import FormationSwitch

HALF = np.sqrt(0.53**2 - 0.2**2)


def make(enabled=True, lookahead=1.0, hold=0.5, ramp=1.0):
    s = np.linspace(0.0, 12.0, 1201)
    return FormationSwitch(
        np.array([0.8, 0.8]), np.array([0.4, -0.4]), np.array([0.18, 0.18]),
        np.array([[5.0, -0.6]]), np.array([0.3]), convoy_spacing=0.8, ramp_distance=ramp,
        margin=0.05, lookahead=lookahead, hold_distance=hold, plan_s=s,
        plan_xy=np.stack([s, np.zeros_like(s)], 1), plan_heading=np.zeros_like(s),
        enabled=enabled)


def drive(sw, ds=0.01, until=11.0):
    log = []
    for k in range(round(until / ds) + 1):
        s = k * ds
        st = sw.update(np.array([s, 0.0]), 0.0, s, s)
        log.append((s, st))
    return log


def test_convoy_shape_and_ranks():
    sw = make()
    np.testing.assert_allclose(sw.p_convoy, [0.8, 1.6])


def test_switches_ahead_ramps_and_returns_with_hysteresis():
    log = drive(make())
    switches = [(s, st.mode) for s, st in log if st.switched]
    assert [m for _, m in switches] == ["convoy", "formation"]
    # Look-ahead 1 m: convoy once s + 1 reaches the blocked stretch 5 - 0.4908.
    assert switches[0][0] == pytest.approx(5.0 - HALF - 1.0, abs=0.011)
    # Back once follower1 (reach max(0.8, 0.8)) is 0.5 m past the last
    # collision at 5 + 0.4908, and follower2 (reach 1.6) never collided.
    assert switches[1][0] == pytest.approx(5.0 + HALF + 0.8 + 0.5, abs=0.011)
    lam = {round(s, 2): st.lam for s, st in log}
    s_on = round(switches[0][0], 2)
    # Ramp over 1 m of leader travel, starting with the switching step itself.
    assert lam[s_on] == pytest.approx(0.01, abs=1e-9)
    assert lam[round(s_on + 0.49, 2)] == pytest.approx(0.5, abs=1e-9)
    assert lam[round(s_on + 0.99, 2)] == pytest.approx(1.0)
    full = next(st for s, st in log if st.lam == 1.0)
    np.testing.assert_allclose(full.p, [0.8, 1.6])
    np.testing.assert_allclose(full.q, [0.0, 0.0])
    assert log[-1][1].lam == 0.0


def test_without_lookahead_the_realised_window_still_switches():
    log = drive(make(lookahead=0.0))
    first = next(s for s, st in log if st.switched)
    assert first == pytest.approx(5.0 - HALF, abs=0.011)


def test_no_chatter_while_passing():
    log = drive(make(hold=0.5))
    assert sum(st.switched for _, st in log) == 2


def test_disabled_keeps_formation():
    log = drive(make(enabled=False))
    assert not any(st.switched for _, st in log)
    np.testing.assert_allclose(log[-1][1].q, [0.4, -0.4])


def test_leader_clearance_shortcut_gives_the_same_switching():
    # Passing the leader's clearance (centre to nearest obstacle surface) only
    # skips slot checks that cannot hit; the switching must be identical.
    a, b = make(), make()
    for k in range(1101):
        s = k * 0.01
        clearance = float(np.hypot(s - 5.0, 0.6)) - 0.3
        sa = a.update(np.array([s, 0.0]), 0.0, s, s)
        sb = b.update(np.array([s, 0.0]), 0.0, s, s, leader_clearance=clearance)
        assert (sa.mode, sa.switched, sa.lam) == (sb.mode, sb.switched, sb.lam), s
