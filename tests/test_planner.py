"""Tests of the leader's high-level planner (formation_mj.control.planner).

Expected numbers are derived by hand in the comments (elementary geometry of
tangent-arc-tangent paths and of the trapezoidal speed profile).
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from formation_mj.control.path import Arc, Path, PlanningError, Segment
from formation_mj.control.planner import plan_path
from formation_mj.control.trajectory import Trajectory, plan_leader_trajectory

NO_OBSTACLES = (np.zeros((0, 2)), np.zeros(0))


def _random_field(seed: int, m: int, size: float = 20.0):
    """m random circles in a size x size square, none covering start or goal.

    Returns start (2,), goal (2,), centres (m', 2), raw radii (m',), inflate.
    """
    rng = np.random.default_rng(seed)
    inflate = 0.25
    start, goal = np.array([0.5, 0.5]), np.array([size - 0.5, size - 0.5])
    c = rng.uniform(0.0, size, (m, 2))
    r = rng.uniform(0.15, 0.8, m)
    keep = (np.hypot(*(c - start).T) > r + inflate + 0.05) & (
        np.hypot(*(c - goal).T) > r + inflate + 0.05
    )
    return start, goal, c[keep], r[keep], inflate


def _assert_path_consistent(path: Path, ds: float = 0.01) -> None:
    """Sampling invariants: s from 0, strictly increasing, spacing <= ds,
    primitive end points included, xy and heading agree with the motion."""
    assert path.s[0] == 0.0
    assert path.s[-1] == pytest.approx(path.length, abs=1e-12)
    steps = np.diff(path.s)
    assert np.all(steps > 0)
    assert steps.max() <= ds * (1 + 1e-9)
    # Chord length never exceeds arc length, and is nearly equal for small ds.
    chords = np.hypot(*np.diff(path.xy, axis=0).T)
    assert np.all(chords <= steps + 1e-12)
    assert np.sum(chords) == pytest.approx(path.length, rel=1e-4)
    # Every primitive junction is a sample.
    joints = np.cumsum([p.length for p in path.primitives])
    assert np.allclose(path.s[np.searchsorted(path.s, joints - 1e-12)], joints, atol=1e-9)
    # The heading points along the motion (catches a wrong sense of travel).
    motion = np.arctan2(*np.diff(path.xy, axis=0).T[::-1])
    mid_heading = 0.5 * (path.heading[1:] + path.heading[:-1])
    err = np.angle(np.exp(1j * (motion - mid_heading)))
    assert np.max(np.abs(err)) < 1e-6


# ----------------------------------------------------------------------------
# geometric planner
# ----------------------------------------------------------------------------


def test_no_obstacles_straight_line():
    start, goal = np.array([1.0, -2.0]), np.array([4.0, 2.0])
    path = plan_path(start, goal, *NO_OBSTACLES)
    assert path.length == pytest.approx(5.0, rel=1e-12)  # 3-4-5 triangle
    assert len(path.primitives) == 1 and isinstance(path.primitives[0], Segment)
    assert np.allclose(path.xy[0], start) and np.allclose(path.xy[-1], goal)
    assert np.allclose(path.heading, math.atan2(4.0, 3.0))
    _assert_path_consistent(path)


def test_obstacle_off_the_line_is_ignored():
    path = plan_path([0, 0], [10, 0], [[5, 2.0]], [0.5], inflate=0.4)
    assert path.length == pytest.approx(10.0, rel=1e-12)


def test_symmetric_circle_tangent_arc_tangent_length():
    # Circle of inflated radius R at the origin, start (-d, 0), goal (d, 0).
    # Tangent from a point at distance d: length sqrt(d^2 - R^2), touching the
    # circle at polar angle alpha = acos(R/d) from the point's direction; the
    # arc over the top spans pi - 2 alpha.
    d, r_raw, inflate = 5.0, 0.8, 0.2
    big_r = r_raw + inflate
    expected = 2 * math.sqrt(d**2 - big_r**2) + big_r * (math.pi - 2 * math.acos(big_r / d))
    path = plan_path([-d, 0.0], [d, 0.0], [[0.0, 0.0]], [r_raw], inflate)
    assert path.length == pytest.approx(expected, rel=1e-6)
    # The samples realise that length too (arc length bookkeeping).
    chords = np.sum(np.hypot(*np.diff(path.xy, axis=0).T))
    assert chords == pytest.approx(expected, rel=1e-5)
    kinds = [type(p) for p in path.primitives]
    assert kinds == [Segment, Arc, Segment]
    assert path.primitives[1].radius == pytest.approx(big_r)
    # Symmetric: the top of the arc is at (0, R) and the heading there is 0.
    xy, heading = path.point_at(0.5 * path.length)
    assert np.allclose(xy, [0.0, big_r], atol=1e-4)
    assert np.cos(heading) == pytest.approx(1.0, abs=1e-6)
    _assert_path_consistent(path)


def test_inner_bitangent_s_curve_length():
    # Point-symmetric scene: A = (-b, e) and B = (b, -e), both of radius R,
    # both cut the x axis (e < R).  The shortest path from (-L, 0) to (L, 0)
    # passes under A and over B, crossing between them on the inner
    # bitangent through the origin O.  Half of it: tangent S->A
    # sqrt(|S-A|^2 - R^2), arc on A, tangent A->O sqrt(|O-A|^2 - R^2); the arc
    # (counter-clockwise, under A) spans the angle at A from A->S to A->O,
    # measured counter-clockwise, minus acos(R/|S-A|) + acos(R/|O-A|).
    big_l, b, e, big_r = 6.0, 2.0, 0.5, 1.0
    a = np.array([-b, e])
    s, o = np.array([-big_l, 0.0]), np.zeros(2)
    ds_a, do_a = np.linalg.norm(s - a), np.linalg.norm(o - a)
    ang_s, ang_o = math.atan2(*(s - a)[::-1]), math.atan2(*(o - a)[::-1])
    sweep = (ang_o - ang_s) % (2 * math.pi) - math.acos(big_r / ds_a) - math.acos(big_r / do_a)
    half = math.sqrt(ds_a**2 - big_r**2) + big_r * sweep + math.sqrt(do_a**2 - big_r**2)
    path = plan_path(s, -s, [[-b, e], [b, -e]], [0.7, 0.7], inflate=0.3)
    assert path.length == pytest.approx(2 * half, rel=1e-9)
    assert [type(p) for p in path.primitives] == [Segment, Arc, Segment, Arc, Segment]
    assert path.primitives[1].sweep > 0 > path.primitives[3].sweep  # under A, over B
    xy, _ = path.point_at(0.5 * path.length)
    assert np.allclose(xy, [0.0, 0.0], atol=1e-4)
    _assert_path_consistent(path)


def test_start_on_inflated_boundary_is_allowed():
    # The start touches the inflated circle: the path leaves along its arc.
    big_r = 1.0
    path = plan_path([0.0, -big_r], [0.0, 3.0], [[0.0, 0.0]], [0.7], inflate=0.3)
    assert path.length > 3.0 + big_r
    assert path.min_clearance([[0.0, 0.0]], [big_r]).distance >= -1e-9
    _assert_path_consistent(path)


def test_start_equals_goal_gives_stationary_path():
    path = plan_path([1.0, 2.0], [1.0, 2.0], [[5.0, 5.0]], [1.0], 0.2)
    assert path.length == 0.0 and path.xy.shape == (1, 2)
    traj = Trajectory(path, speed=0.5, accel=0.5)
    assert traj.duration == 0.0
    xy, _, vel = traj.sample(np.array([-1.0, 0.0, 3.0]))
    assert np.allclose(xy, [1.0, 2.0]) and np.allclose(vel, 0.0)


@pytest.mark.parametrize("m", [8, 25, 60])
@pytest.mark.parametrize("seed", range(8))
def test_random_fields_never_enter_inflated_circles(seed: int, m: int):
    start, goal, c, r, inflate = _random_field(seed, m)
    big_r = r + inflate
    try:
        path = plan_path(start, goal, c, r, inflate)
    except PlanningError as exc:  # a dense field may genuinely wall off the goal
        assert "enclosed" in str(exc), f"seed {seed}, m {m}: {exc}"
        return
    dist = np.hypot(*(path.xy[:, None, :] - c[None, :, :]).transpose(2, 0, 1))
    margin = dist - big_r[None, :]
    worst = np.unravel_index(np.argmin(margin), margin.shape)
    assert margin[worst] >= -1e-9, (
        f"seed {seed}, m {m}: sample {worst[0]} at {path.xy[worst[0]]} enters "
        f"obstacle{worst[1] + 1} by {-margin[worst]:.3g} m"
    )
    assert path.min_clearance(c, big_r).distance >= -1e-9, f"seed {seed}, m {m}"
    assert np.allclose(path.xy[0], start) and np.allclose(path.xy[-1], goal)
    assert path.length >= np.linalg.norm(goal - start) - 1e-12
    # Heading continuity: one sample step ds on an arc of radius >= 0.15 + 0.25 m.
    jump = np.max(np.abs(np.diff(path.heading)))
    assert jump <= 0.01 / 0.4 + 1e-9, f"seed {seed}, m {m}: heading jump {jump:.3g} rad"
    _assert_path_consistent(path)


def test_random_fields_mostly_solvable():
    solved = 0
    for seed in range(8):
        start, goal, c, r, inflate = _random_field(seed, 60)
        try:
            plan_path(start, goal, c, r, inflate)
            solved += 1
        except PlanningError:
            pass
    assert solved >= 6


def test_overlapping_circles_block_the_gap_between_them():
    # Two circles of inflated radius 1 at (0, +-0.9) overlap: no way between
    # them, so the path must go round the pair (length > going through).
    c = [[0.0, 0.9], [0.0, -0.9]]
    path = plan_path([-4.0, 0.0], [4.0, 0.0], c, [0.8, 0.8], inflate=0.2)
    assert path.min_clearance(c, [1.0, 1.0]).distance >= -1e-9
    # Going round: must clear y = 0.9 + 1 = 1.9 at x = 0.
    assert np.max(np.abs(path.xy[:, 1])) >= 1.9 - 1e-9
    # Same pair with a 0.2 m gap (inflate 0): the path goes through the gap.
    path = plan_path([-4.0, 0.0], [4.0, 0.0], c, [0.8, 0.8], inflate=0.0)
    assert path.length == pytest.approx(8.0)


# ----------------------------------------------------------------------------
# errors
# ----------------------------------------------------------------------------


def test_start_inside_obstacle_names_it():
    c = [[10.0, 10.0], [-3.0, 3.0], [0.2, 0.0]]
    with pytest.raises(PlanningError, match=r"start .*obstacle3 by 0\.4 m") as info:
        plan_path([0.0, 0.0], [5.0, 0.0], c, [1.0, 1.0, 0.4], inflate=0.2)
    assert isinstance(info.value, ValueError)  # inflated radius 0.6 - distance 0.2


def test_goal_inside_obstacle_names_it():
    c = [[5.0, 0.5], [10.0, 10.0]]
    with pytest.raises(PlanningError, match=r"goal .*obstacle1 by 0\.2 m"):
        plan_path([0.0, 0.0], [5.0, 0.0], c, [0.5, 1.0], inflate=0.2)


def test_raw_obstacle_clear_but_inflated_one_not():
    # 0.7 m from the centre: outside the 0.5 m obstacle, inside 0.5 + 0.3 m.
    plan_path([0.0, 0.0], [5.0, 0.0], [[0.0, 0.7]], [0.5], inflate=0.1)
    with pytest.raises(PlanningError, match="obstacle1"):
        plan_path([0.0, 0.0], [5.0, 0.0], [[0.0, 0.7]], [0.5], inflate=0.3)


def _ring(n: int = 8, ring_radius: float = 1.5):
    ang = 2 * math.pi * np.arange(n) / n
    return ring_radius * np.stack([np.cos(ang), np.sin(ang)], axis=1)


def test_goal_enclosed_by_ring_of_overlapping_circles():
    # 8 circles of radius 0.5 on a ring of radius 1.5: neighbours are
    # 2 * 1.5 * sin(pi/8) = 1.148 m apart, so raw (gap 0.148 m) they leave
    # gaps but inflated by 0.1 m (1.148 < 1.2) they overlap into a wall.
    # obstacle1 is a bystander; the ring is obstacle2..obstacle9.
    c = np.r_[[[4.0, 4.0]], _ring()]
    r = np.full(len(c), 0.5)
    path = plan_path([5.0, 0.0], [0.0, 0.0], c, r, inflate=0.0)  # squeezes through
    assert path.min_clearance(c, r).distance >= -1e-9
    with pytest.raises(PlanningError, match="goal is enclosed") as info:
        plan_path([5.0, 0.0], [0.0, 0.0], c, r, inflate=0.1)
    msg = str(info.value)
    for k in range(2, 10):
        assert f"obstacle{k}" in msg
    assert "obstacle1," not in msg and "obstacle1)" not in msg
    with pytest.raises(PlanningError, match="start is enclosed"):
        plan_path([0.0, 0.0], [5.0, 0.0], c, r, inflate=0.1)
    with pytest.raises(PlanningError, match="obstacle5"):
        plan_leader_trajectory([5.0, 0.0], [0.0, 0.0], c, r, 0.1, speed=0.3, accel=0.2)


# ----------------------------------------------------------------------------
# waypoints and clearance
# ----------------------------------------------------------------------------


def test_single_right_angle_fillet_length():
    # Legs L1 = 3, L2 = 2, fillet radius R: each leg loses R (tan 45 deg = 1),
    # the quarter circle adds pi R / 2.
    big_r = 0.5
    path = Path.from_waypoints([[0, 0], [3, 0], [3, 2]], corner_radius=big_r)
    assert path.length == pytest.approx(3 + 2 - 2 * big_r + math.pi * big_r / 2, rel=1e-12)
    arc = path.primitives[1]
    assert isinstance(arc, Arc) and arc.radius == pytest.approx(big_r)
    assert np.allclose(arc.centre, [3 - big_r, big_r])
    assert path.heading[0] == pytest.approx(0.0) and path.heading[-1] == pytest.approx(math.pi / 2)
    assert np.max(np.abs(np.diff(path.heading))) <= 0.01 / big_r + 1e-9
    _assert_path_consistent(path)


def test_fillet_shrinks_on_short_legs():
    # First leg 0.2 m < R tan 45 = 0.3 m: the fillet shrinks to radius 0.2 m.
    path = Path.from_waypoints([[0, 0], [0.2, 0], [0.2, 2]], corner_radius=0.3)
    assert path.length == pytest.approx(0.2 + 2 - 2 * 0.2 + math.pi * 0.2 / 2, rel=1e-12)
    # Two 90-degree corners share a 0.4 m leg: tangent lengths 0.3 + 0.3 > 0.4,
    # both shrink to 0.2 m (radius 0.2 m) and the middle leg vanishes.
    path = Path.from_waypoints([[0, 0], [2, 0], [2, 0.4], [4, 0.4]], corner_radius=0.3)
    expected = 2 + 0.4 + 2 - 4 * 0.2 + 2 * (math.pi / 2 * 0.2)
    assert path.length == pytest.approx(expected, rel=1e-12)
    assert [type(p) for p in path.primitives] == [Segment, Arc, Arc, Segment]
    assert path.heading[-1] == pytest.approx(0.0, abs=1e-12)  # left then right turn
    _assert_path_consistent(path)


def test_waypoint_heading_unwraps_through_a_full_loop():
    # Square loop turning left four times: the heading reaches 2 pi, unwrapped.
    pts = [[0, 0], [2, 0], [2, 2], [0, 2], [0, 0.5], [1.0, 0.5]]
    path = Path.from_waypoints(pts, corner_radius=0.3)
    assert path.heading[-1] == pytest.approx(2 * math.pi)
    _assert_path_consistent(path)


def test_waypoints_doubling_back_raise():
    with pytest.raises(PlanningError, match="doubles back"):
        Path.from_waypoints([[0, 0], [2, 0], [1, 0]])


def test_min_clearance_by_hand():
    path = Path.from_waypoints([[0, 0], [10, 0]])
    clear = path.min_clearance([[5.0, 2.0], [20.0, 0.0]], [1.0, 1.0])
    assert clear.distance == pytest.approx(1.0) and clear.s == pytest.approx(5.0)
    assert clear.obstacle == 0 and clear.obstacle_name == "obstacle1"
    clear = path.min_clearance([[20.0, 0.0], [5.0, 0.5]], [1.0, 1.0])
    assert clear.distance == pytest.approx(-0.5) and clear.obstacle_name == "obstacle2"
    # On an arc: quarter circle of radius 0.5 about (2.5, 0.5); a circle of
    # radius 0.1 at the centre is 0.4 m from it; one beyond the arc's end
    # angle is closest to the arc's end point.
    path = Path.from_waypoints([[0, 0], [3, 0], [3, 2]], corner_radius=0.5)
    clear = path.min_clearance([[2.5, 0.5]], [0.1])
    assert clear.distance == pytest.approx(0.4, abs=1e-12)
    clear = path.min_clearance([[4.0, 0.5]], [0.2])  # nearest: the leg x = 3
    assert clear.distance == pytest.approx(0.8) and clear.xy[0] == pytest.approx(3.0)


def test_waypoint_trajectory_cutting_obstacle_raises():
    c, r = [[10, 10], [2.0, 0.1]], [0.5, 0.3]
    with pytest.raises(PlanningError, match=r"cuts inflated obstacle2 by 0\.4 m"):
        # Straight through obstacle2 (inflated 0.5, passes 0.1 from its centre).
        plan_leader_trajectory([0, 0], [4, 0], c, r, 0.2, 0.3, 0.2, waypoints=[[1.0, 0.0]])
    traj = plan_leader_trajectory(
        [0, 0], [4, 0], c, r, 0.2, 0.3, 0.2, waypoints=[[1.0, -1.0], [3.0, -1.0]]
    )
    assert traj.path.min_clearance(c, np.add(r, 0.2)).distance > 0
    assert np.allclose(traj.sample(traj.duration + 1)[0], [4, 0])


# ----------------------------------------------------------------------------
# time parameterisation
# ----------------------------------------------------------------------------


def test_trapezoid_profile_by_hand():
    # L = 10 m, v = 1 m/s, a = 0.5 m/s^2: accelerate 2 s over 1 m, cruise 8 s
    # over 8 m, decelerate 2 s over 1 m: T = L/v + v/a = 12 s.
    path = plan_path([0, 0], [10, 0], *NO_OBSTACLES)
    traj = Trajectory(path, speed=1.0, accel=0.5)
    assert not traj.is_triangular
    assert traj.duration == pytest.approx(10 / 1 + 1 / 0.5)
    t = np.array([-1.0, 0.0, 1.0, 2.0, 5.0, 10.0, 11.0, 12.0, 20.0])
    s_expected = [0, 0, 0.25, 1.0, 4.0, 9.0, 9.75, 10.0, 10.0]
    assert np.allclose(traj.s_at(t), s_expected, atol=1e-12)
    assert np.allclose(traj.speed_at(t), [0, 0, 0.5, 1.0, 1.0, 1.0, 0.5, 0, 0], atol=1e-12)
    xy, heading, vel = traj.sample(t)
    assert xy.shape == (9, 2) and heading.shape == (9,) and vel.shape == (9, 2)
    assert np.allclose(xy[:, 0], s_expected) and np.allclose(xy[:, 1], 0)
    assert np.allclose(vel[[0, 1, -2, -1]], 0.0)
    assert np.allclose(vel[4], [1.0, 0.0])


def test_triangular_profile_by_hand():
    # L = 1 m < v^2/a = 2 m: peak sqrt(a L) = sqrt(0.5) at T/2, T = 2 sqrt(L/a).
    path = plan_path([0, 0], [0, 1], *NO_OBSTACLES)
    traj = Trajectory(path, speed=1.0, accel=0.5)
    assert traj.is_triangular
    assert traj.duration == pytest.approx(2 * math.sqrt(1 / 0.5))
    assert traj.peak_speed == pytest.approx(math.sqrt(0.5))
    half = traj.duration / 2
    assert traj.s_at(half) == pytest.approx(0.5)
    assert traj.s_at(1.0) == pytest.approx(0.25)  # a t^2 / 2
    assert traj.s_at(traj.duration - 1.0) == pytest.approx(0.75)
    assert traj.speed_at(half) == pytest.approx(math.sqrt(0.5))
    _, heading, vel = traj.sample(1.0)
    assert heading == pytest.approx(math.pi / 2)
    assert np.allclose(vel, [0.0, 0.5])


def test_profile_continuity_limits_and_holds_on_a_curved_path():
    start, goal, c, r, inflate = _random_field(3, 25)
    speed, accel = 0.4, 0.3
    traj = plan_leader_trajectory(start, goal, c, r, inflate, speed, accel)
    t = np.linspace(-2.0, traj.duration + 2.0, 20001)
    xy, heading, vel = traj.sample(t)
    sp = np.hypot(vel[:, 0], vel[:, 1])
    assert sp.max() <= speed + 1e-12
    assert sp[0] == 0.0 and sp[-1] == 0.0
    assert np.allclose(xy[t <= 0], start) and np.allclose(xy[t >= traj.duration], goal)
    assert np.allclose(heading[t >= traj.duration], traj.path.heading[-1])
    assert np.allclose(heading[t <= 0], traj.path.heading[0])
    # Acceleration never exceeds the limit (finite differences of speed).
    dt = t[1] - t[0]
    assert np.max(np.abs(np.diff(traj.speed_at(t)))) <= accel * dt * (1 + 1e-6)
    # velocity ~ d xy / dt (up to the path's sampling).
    fd = np.diff(xy, axis=0) / dt
    mid = 0.5 * (vel[1:] + vel[:-1])
    assert np.max(np.abs(fd - mid)) < 0.02 * speed
    # scalar input gives scalar-shaped output
    p, h, v = traj.sample(1.0)
    assert p.shape == (2,) and np.shape(h) == () and v.shape == (2,)


def test_trajectory_rejects_bad_limits():
    path = plan_path([0, 0], [1, 0], *NO_OBSTACLES)
    with pytest.raises(ValueError):
        Trajectory(path, speed=0.0, accel=1.0)
    with pytest.raises(ValueError):
        Trajectory(path, speed=1.0, accel=-1.0)


# ----------------------------------------------------------------------------
# planning time (reported, not asserted)
# ----------------------------------------------------------------------------


@pytest.mark.parametrize("m", [5, 30, 200])
def test_planning_time_report(m: int):
    size = 30.0 if m > 100 else 20.0
    start, goal, c, r, inflate = _random_field(11, m - 1, size=size)
    r = np.minimum(r, 0.5) if m > 100 else r
    # One more obstacle on the straight line, so the graph search always runs.
    c, r = np.r_[c, [0.5 * (start + goal)]], np.r_[r, 0.5]
    t0 = time.perf_counter()
    try:
        path = plan_path(start, goal, c, r, inflate)
        outcome = f"length {path.length:.3f} m, {len(path.primitives)} primitives"
    except PlanningError as exc:
        outcome = f"no path ({exc})"
    elapsed = time.perf_counter() - t0
    print(f"\nplan_path with {len(c)} obstacles: {elapsed * 1e3:.1f} ms, {outcome}")
