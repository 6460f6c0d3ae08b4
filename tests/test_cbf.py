"""The CBF safety filter (formation_mj.safety.cbf): numbers, against brute force."""

from __future__ import annotations

import itertools
import subprocess
import sys

import numpy as np
import pytest

from formation_mj.safety import SOLVERS, CbfFilter, CbfParams
from formation_mj.safety.cbf import (
    _obstacle_pairs,
    _robot_pairs,
    point_jacobian,
)

R_W, B, FP, T = 0.06, 0.15, 0.18, 0.01


def make(n, obstacles=((), ()), wmax=None, **kw):
    kw.setdefault("wheel_accel_max", 80.0)
    oc, orad = obstacles
    wmax = [15.0] + [27.0] * (n - 1) if wmax is None else wmax
    return CbfFilter(CbfParams(**kw), [R_W] * n, [B] * n, [FP] * n, wmax,
                     np.asarray(oc, float).reshape(-1, 2), np.asarray(orad, float), T)


def brute_qp(w, unom, G, b, lo, hi):
    """Exact optimum of min ½Σw(u-unom)² s.t. Gu ≥ b, lo ≤ u ≤ hi by enumeration.

    For every set of at most nv constraints taken as equalities, the KKT system
    gives a candidate; the optimum is the minimiser of its own active set and
    feasible, and every feasible candidate costs at least as much, so the
    cheapest feasible candidate is the optimum (tiny problems only).
    """
    nv, m = unom.size, b.size
    # constraint c: rows 0..m-1 (G), then u_k = lo_k (m + k), u_k = hi_k (m + nv + k)
    A = np.vstack([G, np.eye(nv), np.eye(nv)])
    rhs = np.concatenate([b, lo, hi])
    best, best_f = None, np.inf
    for k in range(nv + 1):
        for act in itertools.combinations(range(m + 2 * nv), k):
            coords = [c - m for c in act if c >= m]
            coords = [c % nv for c in coords]
            if len(set(coords)) < len(coords):
                continue
            Ae = A[list(act)]
            K = np.block([[np.diag(w), Ae.T], [Ae, np.zeros((k, k))]])
            try:
                sol = np.linalg.solve(K, np.concatenate([w * unom, rhs[list(act)]]))
            except np.linalg.LinAlgError:
                continue
            z = sol[:nv]
            if np.any(G @ z < b - 1e-9) or np.any(z < lo - 1e-9) or np.any(z > hi + 1e-9):
                continue
            f = 0.5 * np.sum(w * (z - unom) ** 2)
            if f < best_f:
                best, best_f = z, f
    return best


def full_problem(f, pose, nom, wheels, accel):
    """Every row in range, every robot a variable: the QP the filter decomposes."""
    m = f.rows(pose, wheels)
    n = f.n
    G = np.zeros((m, 2 * n))
    for k in range(m):
        i, j = f.ri[k], f.rj[k]
        G[k, 2 * i:2 * i + 2] = f.coef[k, :2]
        if j >= 0:
            G[k, 2 * j:2 * j + 2] = f.coef[k, 2:]
    wmax = np.repeat(f.wmax, 2)
    lo, hi = -wmax, wmax.copy()
    if accel:
        lo = np.maximum(lo, wheels.reshape(-1) - accel * T)
        hi = np.minimum(hi, wheels.reshape(-1) + accel * T)
    return np.repeat(f.w, 2), G, f.rhs[:m].copy(), lo, hi


def crossing_case(seed):
    """Three robots and two obstacles close together, heading at each other."""
    rng = np.random.default_rng(seed)
    pose = np.array([[0.0, 0.0, 0.0], [0.62, 0.1, np.pi], [0.3, -0.55, np.pi / 2]])
    pose[:, :2] += rng.normal(0, 0.03, (3, 2))
    pose[:, 2] += rng.normal(0, 0.3, 3)
    nom = np.array([[12.0, 12.0], [20.0, 18.0], [15.0, 17.0]]) + rng.normal(0, 2, (3, 2))
    nom[0] = np.clip(nom[0], -15, 15)
    return pose, nom


OBST = (((1.0, -0.4), (-0.5, 0.7)), (0.25, 0.2))


@pytest.mark.parametrize("seed", range(4))
def test_qp_equals_brute_force_velocity_box(seed):
    pose, nom = crossing_case(seed)
    f = make(3, OBST, wheel_accel_max=None, range_m=0.35)
    out = np.empty((3, 2))
    info = f.filter(pose, nom, nom, out)
    assert info.rows_qp >= 1 and not info.infeasible
    w, G, b, lo, hi = full_problem(f, pose, nom, nom, None)
    assert 3 <= G.shape[0] <= 6
    ref = brute_qp(w, nom.reshape(-1), G, b, lo, hi)
    np.testing.assert_allclose(out.reshape(-1), ref, atol=1e-6)
    # Every row and the box hold.
    assert np.all(G @ out.reshape(-1) >= b - 1e-7)
    assert np.all(np.abs(out) <= f.wmax[:, None])


@pytest.mark.parametrize("seed", (0, 1, 4, 5))
def test_qp_equals_brute_force_accel_box(seed):
    pose, nom = crossing_case(seed)
    nom *= 0.4
    wheels = nom - 0.5  # the wheels lag the commands
    f = make(3, OBST, range_m=0.35)
    out = np.empty((3, 2))
    info = f.filter(pose, nom, wheels, out)
    assert info.robots_qp == 3 and not info.infeasible  # all coupled: the full QP
    w, G, b, lo, hi = full_problem(f, pose, nom, wheels, 80.0)
    ref = brute_qp(w, nom.reshape(-1), G, b, lo, hi)
    np.testing.assert_allclose(out.reshape(-1), ref, atol=1e-6)
    assert np.all(out.reshape(-1) >= lo) and np.all(out.reshape(-1) <= hi)
    # wheel accel box: |u - ω| <= a T
    assert np.all(np.abs(out - wheels) <= 80.0 * T + 1e-12)


def test_safety_does_not_import_mujoco_or_a_solver():
    code = ("import sys\nimport numpy as np\nfrom formation_mj.safety import CbfFilter, CbfParams\n"
            "f = CbfFilter(CbfParams(wheel_accel_max=80.0), [0.06] * 2, [0.15] * 2,\n"
            "              [0.18] * 2, [27, 27], np.zeros((0, 2)), np.zeros(0), 0.01)\n"
            "o = np.empty((2, 2))\n"
            "f.filter(np.array([[0, 0, 0], [0.6, 0, np.pi]], float), np.full((2, 2), 10.0),\n"
            "         np.full((2, 2), 10.0), o)\n"
            "print(sorted(m for m in ('mujoco', 'clarabel', 'osqp', 'proxsuite')\n"
            "             if m in sys.modules))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "[]"


@pytest.mark.parametrize("solver", SOLVERS)
def test_solvers_agree(solver):
    pytest.importorskip("clarabel")
    if solver.startswith("proxsuite"):
        pytest.importorskip("proxsuite")
    elif solver == "osqp":
        pytest.importorskip("osqp")
    pose, nom = crossing_case(7)
    outs = {}
    for s in ("clarabel", solver):
        f = make(3, OBST, solver=s, wheel_accel_max=None)
        outs[s] = np.empty((3, 2))
        f.filter(pose, nom, nom, outs[s])
    np.testing.assert_allclose(outs[solver], outs["clarabel"], atol=1e-6)


def test_two_robots_one_obstacle_brute():
    pose = np.array([[0.0, 0.0, 0.3], [0.55, 0.2, -2.8]])
    nom = np.array([[14.0, 15.0], [25.0, 22.0]])
    f = make(2, (((0.45, -0.5),), (0.2,)), wheel_accel_max=None)
    out = np.empty((2, 2))
    info = f.filter(pose, nom, nom, out)
    assert info.rows_qp >= 1
    w, G, b, lo, hi = full_problem(f, pose, nom, nom, None)
    ref = brute_qp(w, nom.reshape(-1), G, b, lo, hi)
    np.testing.assert_allclose(out.reshape(-1), ref, atol=1e-6)


def test_in_place_equals_separate_output():
    pose, nom = crossing_case(1)
    f = make(3, OBST)
    out = np.empty((3, 2))
    info = f.filter(pose, nom, nom, out)
    delta = info.delta.copy()
    assert delta.max() > 0.1
    cmd = nom.copy()
    info = make(3, OBST).filter(pose, cmd, nom, cmd)
    np.testing.assert_array_equal(cmd, out)
    np.testing.assert_array_equal(info.delta, delta)


def test_unconstrained_returns_nominal_exactly():
    pose = np.array([[0.0, 0.0, 0.0], [0.0, 3.0, 0.0], [5.0, 0.0, 1.0]])
    nom = np.array([[13.1, -7.3], [26.9, 12.0], [-3.3, 4.4]])
    f = make(3)
    out = np.empty((3, 2))
    info = f.filter(pose, nom, np.zeros((3, 2)), out)
    assert info.rows_in_range == 0 and info.status == "nominal"
    assert np.array_equal(out, nom)
    # In range but moving apart (safe): still exactly the nominal, no solve.
    pose = np.array([[0.0, 0.0, np.pi], [0.6, 0.0, 0.0], [0.0, 0.8, np.pi / 2]])
    nom = np.array([[10.0, 10.0], [20.0, 20.0], [15.0, 15.0]])
    info = f.filter(pose, nom, nom, out)
    assert info.rows_in_range == 3 and info.rows_qp == 0
    assert np.array_equal(out, nom) and not info.delta.any()


def test_infeasible_start_is_flagged_not_raised():
    # Robot 1 starts inside the safety distance of robot 0 (footprints overlap),
    # both driving at each other at full speed.
    pose = np.array([[0.0, 0.0, 0.0], [0.30, 0.0, np.pi]])
    nom = np.array([[15.0, 15.0], [27.0, 27.0]])
    f = make(2)
    out = np.empty((2, 2))
    info = f.filter(pose, nom, nom, out)
    assert info.infeasible and info.max_slack > 0.01 and info.min_h < 0
    assert np.all(np.abs(out) <= f.wmax[:, None])
    assert np.all(np.abs(out - nom) <= 80.0 * T + 1e-12)  # braking as hard as it can
    assert np.all(out < nom)
    # The slack QP: the same answer from the numba solver and from Clarabel.
    pytest.importorskip("clarabel")
    ref = np.empty((2, 2))
    make(2, solver="clarabel").filter(pose, nom, nom, ref)
    np.testing.assert_allclose(out, ref, atol=1e-6)


def test_infeasible_three_robots_gi_equals_clarabel():
    pytest.importorskip("clarabel")
    pose = np.array([[0.0, 0.0, 0.0], [0.40, 0.05, np.pi], [0.2, -0.38, 1.6]])
    nom = np.array([[15.0, 14.0], [27.0, 25.0], [20.0, 27.0]])
    outs = []
    for s in ("gi", "clarabel"):
        o = np.empty((3, 2))
        info = make(3, OBST, solver=s).filter(pose, nom, nom - 1.0, o)
        assert info.infeasible
        outs.append(o)
    np.testing.assert_allclose(outs[0], outs[1], atol=1e-6)


def unicycle_step(pose, u, dt):
    v = R_W * (u[:, 0] + u[:, 1]) / 2
    w = R_W * (u[:, 1] - u[:, 0]) / (2 * B)
    out = pose.copy()
    out[:, 0] += v * np.cos(pose[:, 2]) * dt
    out[:, 1] += v * np.sin(pose[:, 2]) * dt
    out[:, 2] += w * dt
    return out


def test_hdot_matches_finite_difference():
    rng = np.random.default_rng(3)
    oc = np.array([[0.5, 0.9], [-0.6, -0.4]])
    f = make(3, (oc, (0.3, 0.2)))
    for _ in range(5):
        pose = np.column_stack([rng.uniform(-0.6, 0.6, (3, 2)), rng.uniform(-3, 3, 3)])
        u = rng.uniform(-20, 20, (3, 2))
        m = f.rows(pose, u)
        hdot = f.hdot[:m].copy()
        key = list(zip(f.ri[:m], f.rj[:m], strict=True))
        dt = 1e-6
        # Exact flow of eq. 1 for a short time, central difference.
        f.rows(_flow(pose, u, dt), u)
        hp = f.hval[:m].copy()
        f.rows(_flow(pose, u, -dt), u)
        hm = f.hval[:m].copy()
        assert list(zip(f.ri[:m], f.rj[:m], strict=True)) == key
        np.testing.assert_allclose(hdot, (hp - hm) / (2 * dt), rtol=1e-6, atol=1e-7)


def _flow(pose, u, t):
    """Arc of eq. 1 over time t (exact)."""
    v = R_W * (u[:, 0] + u[:, 1]) / 2
    w = R_W * (u[:, 1] - u[:, 0]) / (2 * B)
    out = pose.copy()
    th = pose[:, 2]
    small = np.abs(w) < 1e-12
    ws = np.where(small, 1.0, w)
    out[:, 0] += np.where(small, v * t * np.cos(th), v / ws * (np.sin(th + w * t) - np.sin(th)))
    out[:, 1] += np.where(small, v * t * np.sin(th), -v / ws * (np.cos(th + w * t) - np.cos(th)))
    out[:, 2] += w * t
    return out


def test_row_is_hdot_and_rhs_formula():
    pose = np.array([[0.0, 0.0, 0.4], [0.7, 0.2, 2.0]])
    u = np.array([[5.0, 9.0], [-3.0, 4.0]])
    nom = np.array([[1.0, 2.0], [3.0, 4.0]])
    for order in (1, 2):
        f = make(2, order=order, gamma=6.0, gamma2=9.0)
        f.rows(pose, u)
        ell = f.params.projection_distance
        p = pose[:, :2] + ell * np.column_stack([np.cos(pose[:, 2]), np.sin(pose[:, 2])])
        d = p[0] - p[1]
        dist = np.linalg.norm(d)
        D = 2 * FP + 2 * ell + 0.03
        h = dist ** 2 - D ** 2
        J = [np.array(point_jacobian(pose[i, 2], R_W, B, ell)).reshape(2, 2) for i in range(2)]
        hdot_nom = 2 * d @ (J[0] @ nom[0] - J[1] @ nom[1])
        row_nom = f.coef[0, :2] @ nom[0] + f.coef[0, 2:] @ nom[1]
        assert row_nom == pytest.approx(hdot_nom / (2 * dist), rel=1e-12)
        assert f.hval[0] == pytest.approx(h, rel=1e-12)
        hdot_act = 2 * d @ (J[0] @ u[0] - J[1] @ u[1])
        expect = (-6.0 * h if order == 1 else
                  hdot_act * (1 - 15.0 * T) - 54.0 * T * h) / (2 * dist)
        assert f.rhs[0] == pytest.approx(expect, rel=1e-12)


def test_barrier_keeps_bumpers_apart():
    """h >= 0 on the offset points implies a bumper gap >= d_s for any headings."""
    rng = np.random.default_rng(0)
    f = make(2)
    ds = f.params.safety_distance
    for _ in range(2000):
        pose = np.column_stack([rng.uniform(-0.4, 0.4, (2, 2)), rng.uniform(-np.pi, np.pi, 2)])
        f.rows(pose, np.zeros((2, 2)))
        if f.hval[0] >= 0:
            gap = np.linalg.norm(pose[0, :2] - pose[1, :2]) - 2 * FP
            assert gap >= ds - 1e-12


def test_pair_grid_equals_brute_force():
    rng = np.random.default_rng(1)
    n = 80
    x, y = rng.uniform(0, 12, n), rng.uniform(0, 9, n)
    fp = np.full(n, FP)
    a = np.zeros((4000, 2), np.int64)
    b = np.zeros((4000, 2), np.int64)
    ka = _robot_pairs(x, y, fp, 1.5, False, a)
    kb = _robot_pairs(x, y, fp, 1.5, True, b)
    assert ka == kb > 50
    assert {tuple(r) for r in a[:ka]} == {tuple(r) for r in b[:kb]}
    # Obstacles through the filter's grid (> 24 obstacles) against brute force.
    m = 60
    oc = np.column_stack([rng.uniform(-2, 14, m), rng.uniform(-2, 11, m)])
    orad = rng.uniform(0.1, 0.5, m)
    f = make(n, (oc, orad), wmax=[27.0] * n)
    assert not f.brute_obstacles
    gx0, gy0, cell, nx, ny, start, items = f._ogrid
    o1 = np.zeros((4000, 2), np.int64)
    o2 = np.zeros((4000, 2), np.int64)
    k1 = _obstacle_pairs(x, y, fp, f.ocx, f.ocy, f.orad, 1.5, False, gx0, gy0, cell, nx, ny,
                         start, items, o1)
    k2 = _obstacle_pairs(x, y, fp, f.ocx, f.ocy, f.orad, 1.5, True, gx0, gy0, cell, nx, ny,
                         start, items, o2)
    assert k1 == k2 > 50
    assert {tuple(r) for r in o1[:k1]} == {tuple(r) for r in o2[:k2]}


def test_pair_modes_and_capacity_growth():
    n = 40
    xs, ys = np.meshgrid(np.arange(8) * 0.5, np.arange(5) * 0.5)
    pose = np.column_stack([xs.ravel(), ys.ravel(), np.zeros(n)])
    oc = np.array([[1.7, 1.0]])
    f = make(n, (oc, (0.05,)), wmax=[27.0] * n)
    m = f.rows(pose, np.zeros((n, 2)))
    assert m > 8 * n  # more rows than the first allocation: grown and redone
    k_all = m
    f_r = make(n, (oc, (0.05,)), wmax=[27.0] * n, pairs="robots")
    f_o = make(n, (oc, (0.05,)), wmax=[27.0] * n, pairs="obstacles")
    assert f_r.rows(pose, np.zeros((n, 2))) + f_o.rows(pose, np.zeros((n, 2))) == k_all
    assert np.all(f_o.rj[:f_o.rows(pose, np.zeros((n, 2)))] == -1)


def test_leader_yields_less():
    # Leader and a follower head-on: the follower takes most of the correction.
    pose = np.array([[0.0, 0.0, 0.0], [0.6, 0.0, np.pi]])
    nom = np.array([[10.0, 10.0], [10.0, 10.0]])
    f = make(2, wheel_accel_max=None)
    out = np.empty((2, 2))
    info = f.filter(pose, nom, nom, out)
    assert info.active == 1 and not info.infeasible
    assert info.delta[1] > 50 * info.delta[0]
    f = make(2, wheel_accel_max=None, leader_weight=1.0)
    info = f.filter(pose, nom, nom, out)
    assert info.delta[1] == pytest.approx(info.delta[0], rel=1e-5)


def test_closed_loop_kinematic_swap_stays_apart():
    """Four robots swapping places through an obstacle field: no bumper overlap."""
    n = 4
    start = np.array([[-1.5, 0.0, 0.0], [1.5, 0.05, np.pi], [0.05, -1.5, np.pi / 2],
                      [0.0, 1.5, -np.pi / 2]])
    goal = -start[:, :2]
    oc = np.array([[0.6, 0.6]])
    f = make(n, (oc, (0.15,)), wmax=[27.0] * n)
    pose = start.copy()
    wheels = np.zeros((n, 2))
    out = np.empty((n, 2))
    min_gap, min_clear = np.inf, np.inf
    for _ in range(1500):
        e = goal - pose[:, :2]
        ang = np.arctan2(e[:, 1], e[:, 0]) - pose[:, 2]
        ang = (ang + np.pi) % (2 * np.pi) - np.pi
        v = np.clip(2.0 * np.linalg.norm(e, axis=1), 0, 1.0) * np.cos(ang)
        w = 4.0 * ang
        nom = np.column_stack([(v - w * B) / R_W, (v + w * B) / R_W])
        nom = np.clip(nom, -27, 27)
        f.filter(pose, nom, wheels, out)
        # wheels follow at 80 rad/s²
        wheels = wheels + np.clip(out - wheels, -80 * T, 80 * T)
        pose = unicycle_step(pose, wheels, T)
        for i in range(n):
            for j in range(i):
                min_gap = min(min_gap, np.linalg.norm(pose[i, :2] - pose[j, :2]) - 2 * FP)
            min_clear = min(min_clear, np.linalg.norm(pose[i, :2] - oc[0]) - 0.15 - FP)
    assert min_gap > 0.0 and min_clear > 0.0
