"""CC (eqs. 8-9) and the saturation policies against hand-computed values."""

import numpy as np
import pytest

from formation_mj.control.cosic2013.combined import cc_weights, combine, saturate


def test_weights_follower_case():
    # d_TO = 0.2 of d_kO = 0.4, d_TV = 0.3 of d_kV = 0.6, K1_min = 0.5:
    # K1 = min(0.5*0.5 + 0.5, 0.5*0.5 + 0.5) = 0.75; K2 = K3 = 0.8 * (1 - 0.5) = 0.4.
    k1, k2, k3 = cc_weights(np.array([0.2]), np.array([0.3]), np.array([0.5]),
                            np.array([0.8]), np.array([0.8]), np.array([0.4]),
                            np.array([0.6]))
    np.testing.assert_allclose([k1[0], k2[0], k3[0]], [0.75, 0.4, 0.4])


def test_weights_far_away_pure_tracking_and_leader_without_vac():
    k1, k2, k3 = cc_weights(np.array([5.0, 0.3]), np.array([5.0, np.inf]),
                            np.array([0.5, 0.5]), np.array([0.8, 0.7]), np.array([0.8, 0.0]),
                            np.array([0.4, 0.6]), np.array([0.6, 1.0]))
    np.testing.assert_allclose(k1, [1.0, 0.75])
    np.testing.assert_allclose(k2, [0.0, 0.35])
    np.testing.assert_allclose(k3, [0.0, 0.0])


def test_penetration_keeps_k1_at_its_minimum():
    k1, k2, _ = cc_weights(np.array([-0.05]), np.array([np.inf]), np.array([0.5]),
                           np.array([0.8]), np.array([0.0]), np.array([0.4]), np.array([1.0]))
    np.testing.assert_allclose([k1[0], k2[0]], [0.5, 0.8])


def test_combine_signs():
    # Positive dw turns left: right wheel faster (eq. 8).
    wl, wr = combine(np.array([10.0]), np.array([12.0]), np.array([2.0]), np.array([1.0]),
                     np.array([0.5]), np.array([0.4]), np.array([0.2]))
    np.testing.assert_allclose(wl, [0.5 * 10 - 0.4 * 2 - 0.2 * 1])
    np.testing.assert_allclose(wr, [0.5 * 12 + 0.4 * 2 + 0.2 * 1])


def test_clip_and_scale():
    wl, wr = np.array([30.0, 10.0]), np.array([-20.0, 5.0])
    cl, cr, sat = saturate(wl, wr, np.array([27.0, 27.0]), "clip")
    np.testing.assert_allclose(cl, [27.0, 10.0])
    np.testing.assert_allclose(cr, [-20.0, 5.0])
    np.testing.assert_array_equal(sat, [True, False])
    sl, sr, _ = saturate(wl, wr, np.array([27.0, 27.0]), "scale")
    np.testing.assert_allclose(sl, [27.0, 10.0])
    np.testing.assert_allclose(sr, [-18.0, 5.0])  # curvature wl/wr kept
    with pytest.raises(ValueError, match="saturation policy"):
        saturate(wl, wr, np.array([27.0, 27.0]), "bogus")
