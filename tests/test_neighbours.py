"""Inputs of eqs. (6)-(7): gaps, bearings, closing velocity; the grid index is exact."""

import numpy as np
import pytest

from formation_mj.control.neighbours import nearest_obstacle, nearest_robot
from formation_mj.world.geometry import ObstacleIndex


def test_obstacle_gap_and_bearing_by_hand():
    # Robot at the origin heading +y; obstacle (1, 1) r = 0.3 is at 45 deg in
    # the world, i.e. -45 deg (on the right) in the robot frame.
    # d_TO = sqrt(2) - 0.3 - 0.18.
    nr = nearest_obstacle(np.array([[0.0, 0.0, np.pi / 2]]), np.array([0.18]),
                          np.array([[1.0, 1.0], [5.0, 5.0]]), np.array([0.3, 0.3]))
    assert nr.gap[0] == pytest.approx(np.sqrt(2) - 0.48)
    assert nr.bearing[0] == pytest.approx(-np.pi / 4)
    assert nr.index[0] == 0


def test_nearest_is_by_gap_not_by_centre():
    # Centre A at 1.0 m with r = 0.1 (gap 0.9), centre B at 1.2 m with r = 0.6 (gap 0.6).
    nr = nearest_obstacle(np.zeros((1, 3)), np.zeros(1), np.array([[1.0, 0.0], [0.0, 1.2]]),
                          np.array([0.1, 0.6]))
    assert nr.index[0] == 1 and nr.gap[0] == pytest.approx(0.6)


def test_robot_gap_bearing_and_closing_velocity():
    # Two robots 1 m apart on x, approaching head-on at 0.3 m/s each:
    # d_TV = 1 - 2*0.18, v_TV = 0.6 m/s; the other is dead ahead of robot 0.
    pose = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, np.pi]])
    vel = np.array([[0.3, 0.0], [-0.3, 0.0]])
    nr = nearest_robot(pose, vel, np.array([0.18, 0.18]))
    np.testing.assert_allclose(nr.gap, [0.64, 0.64])
    np.testing.assert_allclose(nr.closing_velocity, [0.6, 0.6])
    np.testing.assert_allclose(nr.bearing, [0.0, 0.0], atol=1e-12)
    # moving apart: negative closing velocity
    assert nearest_robot(pose, -vel, np.array([0.18, 0.18])).closing_velocity[0] == (
        pytest.approx(-0.6))


@pytest.mark.parametrize("seed", range(5))
def test_grid_index_equals_brute_force(seed):
    rng = np.random.default_rng(seed)
    centres = rng.uniform(-20, 20, (300, 2))
    radii = rng.uniform(0.05, 1.5, 300)
    pts = rng.uniform(-22, 22, (2000, 2))
    tree = ObstacleIndex(centres, radii, brute_limit=0)
    gap, j = tree.nearest(pts)
    d = np.hypot(*(centres[None] - pts[:, None]).transpose(2, 0, 1)) - radii
    np.testing.assert_array_equal(gap, d.min(axis=1))
    np.testing.assert_array_equal(j, d.argmin(axis=1))
    clear = rng.uniform(0, 0.5, 2000)
    np.testing.assert_array_equal(tree.blocked(pts, clear), d.min(axis=1) < clear)
