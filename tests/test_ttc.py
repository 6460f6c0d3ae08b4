"""TTC (eqs. 3-5) and the Kp schedule (eq. 11) against values computed by hand."""

import numpy as np
import pytest

from formation_mj.control.cosic2013.params import FollowerGains, LeaderGains
from formation_mj.control.cosic2013.ttc import dead_zone, integrate_error, scheduled_kp, ttc
from formation_mj.world.geometry import wrap_angle as wrap

G = LeaderGains()


def run(pose, ref_xy, ref_phi, v_ref, e_int=(0.0, 0.0), kp=G.kp, ts=0.01):
    one = np.ones(1)
    return ttc(np.array([pose], float), np.array([ref_xy], float), np.array([ref_phi], float),
               np.array([v_ref], float), np.array([e_int], float), kp * one, G.ti * one,
               G.k * one, G.d0 * one, G.a_v * one, G.a_phi * one, ts)


def test_wrap_maps_to_half_open_interval():
    a = wrap(np.array([np.pi, -np.pi, 3 * np.pi, 0.5, -0.5 - 2 * np.pi]))
    np.testing.assert_allclose(a, [np.pi, np.pi, np.pi, 0.5, -0.5], atol=1e-12)


def test_dead_zone_shrinks_with_speed():
    # d = min(d0, d0/(k|v*|)): v* = 0.5 m/s -> 0.05/(10*0.5) = 0.01 m; at rest d0.
    d = dead_zone(np.array([[0.3, 0.4], [0.0, 0.0], [0.05, 0.0]]), np.full(3, 0.05),
                  np.full(3, 10.0))
    np.testing.assert_allclose(d, [0.01, 0.05, 0.05])


def test_ahead_error_speeds_up_straight():
    # e = (0.1, 0), d = 0.01: dv = 5 (1 - 0.1) 0.1 = 0.45 -> |v_z| = 0.95, no turn.
    out = run((0, 0, 0), (0.1, 0), 0.0, (0.5, 0))
    assert out.active[0]
    np.testing.assert_allclose(out.v_z, [[0.95, 0.0]])
    np.testing.assert_allclose(out.w_left, [66.68 * 0.95])
    np.testing.assert_allclose(out.w_right, [66.68 * 0.95])


def test_lateral_error_with_integral_turns_left():
    # e = (0, 0.2), e_zi = (0, 0.1), v* = 0, d = d0 = 0.05:
    # dv = 5 (1 - 0.25) (0.2 + 0.1/0.5) = 1.5 in y -> phi_z = pi/2,
    # dphi = (pi/2)/0.01, wL = 66.68*1.5 - 9.33*dphi.
    out = run((0, 0, 0), (0, 0.2), 0.0, (0, 0), e_int=(0, 0.1))
    dphi = (np.pi / 2) / 0.01
    np.testing.assert_allclose(out.v_z, [[0.0, 1.5]], atol=1e-12)
    np.testing.assert_allclose(out.dphi, [dphi])
    np.testing.assert_allclose(out.w_left, [66.68 * 1.5 - 9.33 * dphi])
    np.testing.assert_allclose(out.w_right, [66.68 * 1.5 + 9.33 * dphi])


def test_inside_dead_zone_aligns_with_virtual_robot():
    # |e| = 0.02 <= d0: no correction, v_z = v* = 0; dphi = (0.3 - 0.1)/Ts = 20 rad/s.
    out = run((0, 0, 0.1), (0.02, 0), 0.3, (0, 0))
    assert not out.active[0]
    np.testing.assert_allclose(out.w_left, [-9.33 * 20.0])
    np.testing.assert_allclose(out.w_right, [9.33 * 20.0])


def test_dead_zone_edge_is_continuous():
    inside = run((0, 0, 0), (0.05, 0), 0.0, (0, 0))
    outside = run((0, 0, 0), (0.05 + 1e-9, 0), 0.0, (0, 0))
    np.testing.assert_allclose(outside.w_left, inside.w_left, atol=1e-6)


def test_integral_freezes_when_saturated_or_inside_dead_zone():
    one = np.ones(3)
    pose = np.zeros((3, 3))
    ref = np.array([[0.2, 0.0], [0.2, 0.0], [0.01, 0.0]])
    out = ttc(pose, ref, np.zeros(3), np.zeros((3, 2)), np.zeros((3, 2)), 5 * one,
              0.5 * one, 10 * one, 0.05 * one, 66.68 * one, 9.33 * one, 0.01)
    e_int = integrate_error(np.zeros((3, 2)), out, np.array([False, True, False]), 0.01)
    np.testing.assert_allclose(e_int, [[0.002, 0.0], [0.0, 0.0], [0.0, 0.0]])


@pytest.mark.parametrize(("d_min", "kp"), [(0.0, 8.0), (0.225, 8.0), (0.4125, 5.0),
                                           (0.6, 2.0), (3.0, 2.0)])
def test_follower_kp_schedule(d_min, kp):
    f = FollowerGains()
    got = scheduled_kp(np.array([d_min]), f.kp_min, f.kp_max, f.d_c1, f.d_c2)
    np.testing.assert_allclose(got, [kp])
