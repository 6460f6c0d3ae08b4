"""Curvilinear follower references (eq. 2) on known leader paths."""

import numpy as np

from formation_mj.control.references import LeaderPath, slot_poses


def drive_circle(radius: float, arc: float, step: float = 0.001) -> LeaderPath:
    """Leader driven counter-clockwise on a circle centred at the origin from (R, 0)."""
    n = round(arc / step)
    path = LeaderPath(np.array([radius, 0.0, np.pi / 2]), capacity=n + 1)
    for k in range(1, n + 1):
        th = k * step / radius
        path.append(np.array([radius * np.cos(th), radius * np.sin(th), th + np.pi / 2]))
    return path


def test_slot_on_circle_is_at_arc_p_behind_and_q_outside():
    # Leader on a circle of radius 2 has driven 3 m. Slot (p = 0.8, q = 0.4):
    # along the path back 0.8 m (angle (3 - 0.8)/2), q to the right of a CCW
    # heading = outward, so radius 2.4; heading = tangent there.
    path = drive_circle(2.0, 3.0)
    xy, phi = slot_poses(path, np.array([0.8, 0.8]), np.array([0.4, -0.4]))
    th = (3.0 - 0.8) / 2.0
    np.testing.assert_allclose(xy[0], [2.4 * np.cos(th), 2.4 * np.sin(th)], atol=2e-6)
    np.testing.assert_allclose(xy[1], [1.6 * np.cos(th), 1.6 * np.sin(th)], atol=2e-6)
    np.testing.assert_allclose(phi, [th + np.pi / 2] * 2, atol=1e-6)


def test_backward_extension_before_leader_has_driven_p():
    path = LeaderPath(np.array([-1.05, 1.0, np.pi / 4]), capacity=10)
    xy, phi = slot_poses(path, np.array([0.8]), np.array([0.4]))
    c, s = np.cos(np.pi / 4), np.sin(np.pi / 4)
    expect = np.array([-1.05 - 0.8 * c + 0.4 * s, 1.0 - 0.8 * s - 0.4 * c])
    np.testing.assert_allclose(xy[0], expect, atol=1e-12)
    np.testing.assert_allclose(phi, [np.pi / 4])


def test_stopped_leader_does_not_move_the_slot():
    path = drive_circle(2.0, 1.0)
    before, _ = slot_poses(path, np.array([0.5]), np.array([0.0]))
    last = path.pose
    for _ in range(100):  # standing still, tiny jitter below min_step
        path.append(last + np.array([1e-8, 0.0, 0.0]))
    after, _ = slot_poses(path, np.array([0.5]), np.array([0.0]))
    np.testing.assert_allclose(after, before, atol=1e-12)


def test_heading_interpolates_across_the_pi_wrap():
    path = LeaderPath(np.array([0.0, 0.0, 3.1]), capacity=10)
    path.append(np.array([-0.1, 0.0, -3.1]))  # heading crossed +-pi
    _, phi = path.sample(np.array([0.05]))
    np.testing.assert_allclose(np.cos(phi), [np.cos(np.pi)], atol=1e-3)
