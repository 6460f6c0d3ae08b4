"""The leader's path: the paper's "high level planner".

Ćosić et al. (2013) assume the leader follows a path produced by a high
level planner that the paper does not describe. :func:`plan_path` supplies
one: the shortest collision-free path from a start to a goal among circular
obstacles, each inflated by the robot footprint radius plus a clearance
margin. It searches the *tangent (visibility) graph* of the inflated
circles: straight tangent segments joined by arcs along the circles, so the
result is G1-smooth (continuous heading) by construction. The graph is
directed by the sense of travel around each circle, so the path can never
reverse its heading at a tangent point.

The path itself (:class:`~formation_mj.control.path.Path`, also through
caller-given waypoints) is in :mod:`formation_mj.control.path`; its speed
profile and the one-call entry point
(:func:`~formation_mj.control.trajectory.plan_leader_trajectory`) in
:mod:`formation_mj.control.trajectory`. All lengths are in metres, angles in
radians. This module does not import mujoco.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.sparse import coo_array
from scipy.sparse.csgraph import connected_components, dijkstra

from formation_mj.control.path import (
    _MIN_PRIMITIVE_LENGTH,
    DEFAULT_DS,
    DEFAULT_TOL,
    TWO_PI,
    Arc,
    FloatArray,
    Path,
    PlanningError,
    Primitive,
    Segment,
    _as_circles,
    _as_point,
    _check_free,
    _unit,
    _xy,
    obstacle_name,
)

__all__ = ("plan_path",)

#: Maximum number of (segment, circle) pairs tested in one vectorised block.
_CHUNK = 1_000_000
#: Node labels of the tangent graph.
_START, _GOAL = 0, 1

# ----------------------------------------------------------------------------
# Tangent-graph planner
# ----------------------------------------------------------------------------


def _segments_blocked(
    a: FloatArray, b: FloatArray, c: FloatArray, r: FloatArray, tol: float
) -> NDArray[np.bool_]:
    """Which segments a[i]->b[i] pass closer than r[k] - tol to some centre c[k].

    Vectorised over (segment, circle) pairs in blocks of ``_CHUNK``.
    """
    n, m = len(a), len(c)
    out = np.zeros(n, dtype=bool)
    if n == 0 or m == 0:
        return out
    d = b - a
    ell = np.hypot(d[:, 0], d[:, 1])
    u = d / np.where(ell > 0, ell, 1.0)[:, None]  # zero-length: u = 0, distance = |c - a|
    cc = np.einsum("ij,ij->i", c, c)
    lim = np.maximum(r - tol, 0.0) ** 2
    ct = c.T
    step = max(1, _CHUNK // m)
    for lo in range(0, n, step):
        hi = min(n, lo + step)
        aa, uu = a[lo:hi], u[lo:hi]
        # w = c - a;  proj = w.u;  |w|^2 by expansion (coordinates are centred).
        proj = uu @ ct
        proj -= np.einsum("ij,ij->i", aa, uu)[:, None]
        w2 = aa @ ct
        w2 *= -2.0
        w2 += cc
        w2 += np.einsum("ij,ij->i", aa, aa)[:, None]
        t = np.clip(proj, 0.0, ell[lo:hi, None])
        # |w - t u|^2 = |w|^2 - t (2 proj - t)
        proj *= 2.0
        proj -= t
        proj *= t
        w2 -= proj
        out[lo:hi] = (w2 < lim).any(axis=1)
    return out


def _arcs_blocked(
    circ: NDArray[np.intp],
    theta0: FloatArray,
    sweep: FloatArray,
    c: FloatArray,
    r: FloatArray,
    tol: float,
) -> NDArray[np.bool_]:
    """Which arcs (on circle ``circ``, from ``theta0`` by ``sweep``) enter another circle."""
    n, m = len(circ), len(c)
    out = np.zeros(n, dtype=bool)
    if n == 0 or m < 2:
        return out
    # Only circles that overlap the arc's own circle can block it.
    dc = np.hypot(*(c[:, None, :] - c[None, :, :]).transpose(2, 0, 1))
    overlap = dc < r[:, None] + r[None, :] - tol
    np.fill_diagonal(overlap, False)
    lim = r - tol
    for i in np.unique(circ):
        partners = np.flatnonzero(overlap[i])
        if partners.size == 0:
            continue
        sel = np.flatnonzero(circ == i)
        ck, rk = c[partners], lim[partners]
        v = ck - c[i]
        big_d = np.hypot(v[:, 0], v[:, 1])
        phi = np.arctan2(v[:, 1], v[:, 0])
        th0, sw = theta0[sel, None], sweep[sel, None]
        sense = np.where(sw >= 0, 1.0, -1.0)
        rel = np.mod((phi[None, :] - th0) * sense, TWO_PI)
        inside = rel <= np.abs(sw)
        p0 = c[i] + r[i] * _unit(th0[:, 0])
        p1 = c[i] + r[i] * _unit(th0[:, 0] + sw[:, 0])
        d0 = np.hypot(*(ck[None, :, :] - p0[:, None, :]).transpose(2, 0, 1))
        d1 = np.hypot(*(ck[None, :, :] - p1[:, None, :]).transpose(2, 0, 1))
        dmin = np.where(inside, np.abs(big_d[None, :] - r[i]), np.minimum(d0, d1))
        out[sel] = (dmin < rk[None, :]).any(axis=1)
    return out


def _point_tangent_angles(p: FloatArray, c: FloatArray, r: FloatArray) -> tuple[FloatArray, ...]:
    """Polar angles ψ of p about each centre and tangent half-angles α = acos(r/d)."""
    v = p - c
    d = np.hypot(v[:, 0], v[:, 1])
    psi = np.arctan2(v[:, 1], v[:, 0])
    with np.errstate(divide="ignore", invalid="ignore"):
        alpha = np.arccos(np.clip(np.where(d > 0, r / d, 1.0), -1.0, 1.0))
    return psi, alpha


def _shortest_primitives(
    ps: FloatArray, pg: FloatArray, c: FloatArray, r: FloatArray, tol: float
) -> list[Primitive] | None:
    """Shortest start->goal path on the directed tangent graph, or None.

    Nodes are (tangent point, sense of travel around its circle); a node is
    reached and left with the same sense, so every path is G1.  Inputs
    should be centred near the origin (numerical conditioning).
    """
    m = len(c)
    # ---- candidate straight segments ------------------------------------------
    # Each row: A, B, circle at A (-1: start), angle at A, forward sense at A,
    # circle at B (-1: goal), angle at B, forward sense at B.
    cand_a: list[FloatArray] = [ps[None, :]]
    cand_b: list[FloatArray] = [pg[None, :]]
    ca: list[NDArray[np.intp]] = [np.array([-1])]
    cb: list[NDArray[np.intp]] = [np.array([-1])]
    ta: list[FloatArray] = [np.zeros(1)]
    tb: list[FloatArray] = [np.zeros(1)]
    sa: list[FloatArray] = [np.zeros(1)]
    sb: list[FloatArray] = [np.zeros(1)]
    idx = np.arange(m)
    none = np.full(m, -1)
    zeros = np.zeros(m)
    if m:
        # start -> circle k: the tangent at ψ+α is reached counter-clockwise.
        psi, alpha = _point_tangent_angles(ps, c, r)
        for sgn in (1.0, -1.0):
            th = psi + sgn * alpha
            cand_a.append(np.broadcast_to(ps, (m, 2)))
            cand_b.append(c + r[:, None] * _unit(th))
            ca.append(none)
            ta.append(zeros)
            sa.append(zeros)
            cb.append(idx)
            tb.append(th)
            sb.append(np.full(m, sgn))
        # circle k -> goal: the tangent at ψ+α is left clockwise.
        psi, alpha = _point_tangent_angles(pg, c, r)
        for sgn in (1.0, -1.0):
            th = psi + sgn * alpha
            cand_a.append(c + r[:, None] * _unit(th))
            cand_b.append(np.broadcast_to(pg, (m, 2)))
            ca.append(idx)
            ta.append(th)
            sa.append(np.full(m, -sgn))
            cb.append(none)
            tb.append(zeros)
            sb.append(zeros)
    if m >= 2:
        i, j = np.triu_indices(m, 1)
        v = c[j] - c[i]
        big_d = np.hypot(v[:, 0], v[:, 1])
        phi = np.arctan2(v[:, 1], v[:, 0])
        # Outer bitangents: both ends on the same side, sense preserved.
        ok = big_d > np.abs(r[i] - r[j]) + _MIN_PRIMITIVE_LENGTH
        oi, oj, od, ophi = i[ok], j[ok], big_d[ok], phi[ok]
        beta = np.arccos(np.clip((r[oi] - r[oj]) / od, -1.0, 1.0))
        for sgn in (1.0, -1.0):
            th = ophi + sgn * beta
            cand_a.append(c[oi] + r[oi, None] * _unit(th))
            cand_b.append(c[oj] + r[oj, None] * _unit(th))
            ca.append(oi)
            cb.append(oj)
            ta.append(th)
            tb.append(th)
            sa.append(np.full(th.shape, -sgn))
            sb.append(np.full(th.shape, -sgn))
        # Inner bitangents: cross between the circles, sense flips.
        ok = big_d >= r[i] + r[j]
        ii, ij, idd, iphi = i[ok], j[ok], big_d[ok], phi[ok]
        gamma = np.arccos(np.clip((r[ii] + r[ij]) / idd, -1.0, 1.0))
        for sgn in (1.0, -1.0):
            th = iphi + sgn * gamma
            cand_a.append(c[ii] + r[ii, None] * _unit(th))
            cand_b.append(c[ij] + r[ij, None] * _unit(th + math.pi))
            ca.append(ii)
            cb.append(ij)
            ta.append(th)
            tb.append(th + math.pi)
            sa.append(np.full(th.shape, -sgn))
            sb.append(np.full(th.shape, sgn))
    a_pts, b_pts = np.concatenate(cand_a), np.concatenate(cand_b)
    c_a, c_b = np.concatenate(ca), np.concatenate(cb)
    t_a, t_b = np.concatenate(ta), np.concatenate(tb)
    s_a, s_b = np.concatenate(sa), np.concatenate(sb)
    n_sg = 1 + 4 * m  # rows before the circle-circle ones
    good = ~_segments_blocked(a_pts, b_pts, c, r, tol)
    sel = np.flatnonzero(good)
    a_pts, b_pts = a_pts[sel], b_pts[sel]
    c_a, c_b, t_a, t_b, s_a, s_b = c_a[sel], c_b[sel], t_a[sel], t_b[sel], s_a[sel], s_b[sel]
    seg_len = np.hypot(*(b_pts - a_pts).T)
    is_cc = sel >= n_sg
    is_sg = ~is_cc
    # ---- nodes -------------------------------------------------------------
    # start/goal segments: one directed edge, one node on a circle (if any).
    n_nodes = 2
    node_circ: list[NDArray[np.intp]] = []
    node_theta: list[FloatArray] = []
    node_sense: list[FloatArray] = []
    src: list[NDArray[np.intp]] = []
    dst: list[NDArray[np.intp]] = []
    seg_rows: list[NDArray[np.intp]] = []  # row into the kept segment table
    seg_rev: list[NDArray[np.bool_]] = []  # traversed B -> A

    rows = np.flatnonzero(is_sg)
    from_start = rows[(c_a[rows] == -1) & (c_b[rows] >= 0)]
    to_goal = rows[(c_a[rows] >= 0) & (c_b[rows] == -1)]
    direct = rows[(c_a[rows] == -1) & (c_b[rows] == -1)]
    k = len(from_start)
    new = n_nodes + np.arange(k)
    node_circ.append(c_b[from_start])
    node_theta.append(t_b[from_start])
    node_sense.append(s_b[from_start])
    src.append(np.full(k, _START))
    dst.append(new)
    seg_rows.append(from_start)
    seg_rev.append(np.zeros(k, dtype=bool))
    n_nodes += k
    k = len(to_goal)
    new = n_nodes + np.arange(k)
    node_circ.append(c_a[to_goal])
    node_theta.append(t_a[to_goal])
    node_sense.append(s_a[to_goal])
    src.append(new)
    dst.append(np.full(k, _GOAL))
    seg_rows.append(to_goal)
    seg_rev.append(np.zeros(k, dtype=bool))
    n_nodes += k
    src.append(np.full(len(direct), _START))
    dst.append(np.full(len(direct), _GOAL))
    seg_rows.append(direct)
    seg_rev.append(np.zeros(len(direct), dtype=bool))
    # circle-circle segments: forward A(sa) -> B(sb), backward B(-sb) -> A(-sa).
    rows = np.flatnonzero(is_cc)
    k = len(rows)
    base = n_nodes + np.arange(k)
    n_a_fwd, n_b_fwd, n_b_bwd, n_a_bwd = base, base + k, base + 2 * k, base + 3 * k
    node_circ += [c_a[rows], c_b[rows], c_b[rows], c_a[rows]]
    node_theta += [t_a[rows], t_b[rows], t_b[rows], t_a[rows]]
    node_sense += [s_a[rows], s_b[rows], -s_b[rows], -s_a[rows]]
    src += [n_a_fwd, n_b_bwd]
    dst += [n_b_fwd, n_a_bwd]
    seg_rows += [rows, rows]
    seg_rev += [np.zeros(k, dtype=bool), np.ones(k, dtype=bool)]
    n_nodes += 4 * k

    n_circ = np.concatenate(node_circ).astype(np.intp)
    n_theta = np.mod(np.concatenate(node_theta), TWO_PI)
    n_sense = np.concatenate(node_sense)
    seg_src, seg_dst = np.concatenate(src), np.concatenate(dst)
    seg_row, seg_back = np.concatenate(seg_rows), np.concatenate(seg_rev)
    seg_w = seg_len[seg_row]

    # ---- arc edges: each node to the next node of the same sense on its circle -
    arc_src_l: list[NDArray[np.intp]] = []
    arc_dst_l: list[NDArray[np.intp]] = []
    arc_sweep_l: list[FloatArray] = []
    if len(n_circ):
        order = np.lexsort((n_theta, n_sense, n_circ))
        key = n_circ[order] * 2 + (n_sense[order] > 0)
        starts = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
        ends = np.r_[starts[1:], len(order)]
        for lo, hi in zip(starts, ends, strict=True):
            if hi - lo < 2:
                continue
            grp = order[lo:hi] + 2  # node ids (start/goal are 0, 1)
            th = n_theta[order[lo:hi]]
            gaps = np.diff(np.r_[th, th[0] + TWO_PI])  # ccw gap from each to the next
            nxt = np.roll(grp, -1)
            if n_sense[order[lo]] > 0:
                arc_src_l.append(grp)
                arc_dst_l.append(nxt)
                arc_sweep_l.append(gaps)
            else:
                arc_src_l.append(nxt)
                arc_dst_l.append(grp)
                arc_sweep_l.append(-gaps)
    if arc_src_l:
        arc_src, arc_dst = np.concatenate(arc_src_l), np.concatenate(arc_dst_l)
        arc_sweep = np.concatenate(arc_sweep_l)
        arc_circ = n_circ[arc_src - 2]
        arc_th0 = n_theta[arc_src - 2]
        ok = ~_arcs_blocked(arc_circ, arc_th0, arc_sweep, c, r, tol)
        arc_src, arc_dst, arc_sweep = arc_src[ok], arc_dst[ok], arc_sweep[ok]
        arc_circ, arc_th0 = arc_circ[ok], arc_th0[ok]
    else:
        arc_src = arc_dst = arc_circ = np.zeros(0, dtype=np.intp)
        arc_sweep = arc_th0 = np.zeros(0)
    arc_w = r[arc_circ] * np.abs(arc_sweep)

    # ---- Dijkstra ----------------------------------------------------------
    e_src = np.r_[seg_src, arc_src].astype(np.intp)
    e_dst = np.r_[seg_dst, arc_dst].astype(np.intp)
    e_w = np.r_[seg_w, arc_w] + 1e-12  # keep zero-length edges as edges
    n_seg_edges = len(seg_src)
    key = e_src * n_nodes + e_dst
    order = np.lexsort((e_w, key))  # keep the lightest of any duplicate pair
    first = np.r_[True, key[order][1:] != key[order][:-1]]
    order = order[first]
    graph = coo_array((e_w[order], (e_src[order], e_dst[order])), shape=(n_nodes, n_nodes))
    dist, pred = dijkstra(graph.tocsr(), directed=True, indices=_START, return_predecessors=True)
    if not np.isfinite(dist[_GOAL]):
        return None
    # ---- reconstruct -------------------------------------------------------
    key_sorted = key[order]
    chain = [_GOAL]
    while chain[-1] != _START:
        chain.append(int(pred[chain[-1]]))
    chain.reverse()
    prims: list[Primitive] = []
    for u_node, v_node in itertools.pairwise(chain):
        e = int(order[np.searchsorted(key_sorted, u_node * n_nodes + v_node)])
        if e < n_seg_edges:
            row = seg_row[e]
            p, q = a_pts[row], b_pts[row]
            if seg_back[e]:
                p, q = q, p
            prims.append(Segment(_xy(p), _xy(q)))
        else:
            e -= n_seg_edges
            ci = int(arc_circ[e])
            arc = Arc(_xy(c[ci]), float(r[ci]), float(arc_th0[e]), float(arc_sweep[e]))
            prev = prims[-1] if prims else None
            if (
                isinstance(prev, Arc)
                and prev.centre == arc.centre
                and prev.radius == arc.radius
                and prev.sense == arc.sense
            ):
                prims[-1] = Arc(prev.centre, prev.radius, prev.theta0, prev.sweep + arc.sweep)
            else:
                prims.append(arc)
    return prims


def _diagnose_no_path(
    ps: FloatArray, pg: FloatArray, c: FloatArray, r: FloatArray, tol: float
) -> PlanningError:
    """Explain a failed search: find the cluster of overlapping circles that
    encloses the start or the goal."""
    m = len(c)
    dc = np.hypot(*(c[:, None, :] - c[None, :, :]).transpose(2, 0, 1))
    adj = dc < r[:, None] + r[None, :] - tol
    n_comp, label = connected_components(adj.astype(np.int8), directed=False)
    lo, hi = (
        np.min(np.r_[c - r[:, None], [ps, pg]], axis=0),
        np.max(np.r_[c + r[:, None], [ps, pg]], axis=0),
    )
    far = hi + (hi - lo) + 1.0  # a point outside every circle
    sizes = np.bincount(label, minlength=n_comp)
    for comp in np.argsort(-sizes):
        if sizes[comp] < 3:  # one or two overlapping disks cannot enclose anything
            break
        members = np.flatnonzero(label == comp)
        cm, rm = c[members], r[members]
        if _shortest_primitives(ps, pg, cm, rm, tol) is not None:
            continue
        what = "start" if _shortest_primitives(ps, far, cm, rm, tol) is None else "goal"
        names = ", ".join(obstacle_name(int(k)) for k in members)
        return PlanningError(
            f"no collision-free path from start to goal: the {what} is enclosed by "
            f"{len(members)} overlapping inflated obstacles ({names})"
        )
    return PlanningError(f"no collision-free path from start to goal among {m} inflated obstacles")


def plan_path(
    start: ArrayLike,
    goal: ArrayLike,
    centres: ArrayLike,
    radii: ArrayLike,
    inflate: float = 0.0,
    *,
    ds: float = DEFAULT_DS,
    tol: float = DEFAULT_TOL,
) -> Path:
    """Shortest collision-free path among inflated circular obstacles.

    Parameters
    ----------
    start, goal : array_like, shape (2,)
        End points [m].
    centres : array_like, shape (m, 2)
        Obstacle centres [m] (m may be 0).
    radii : array_like, shape (m,)
        Obstacle radii [m].
    inflate : float
        Added to every radius [m]: robot footprint radius + clearance margin.
    ds : float
        Maximum sample spacing of the returned path [m].
    tol : float
        Geometric tolerance [m]: the path may come this close inside an
        inflated circle (so tangential grazing is not rejected), and the
        start/goal may lie this deep inside one.

    Returns
    -------
    Path
        Straight tangent segments and arcs of inflated circles (G1).

    Raises
    ------
    PlanningError
        If the start or goal lies inside an inflated obstacle (named, with
        the depth), or no collision-free path exists (the enclosing cluster
        of obstacles is named).
    """
    ps, pg = _as_point(start, "start"), _as_point(goal, "goal")
    c, r0 = _as_circles(centres, radii)
    if not inflate >= 0:
        raise ValueError(f"inflate must be >= 0 m, got {inflate}")
    r = r0 + inflate
    _check_free(ps, "start", c, r, tol)
    _check_free(pg, "goal", c, r, tol)
    if math.dist(ps, pg) <= _MIN_PRIMITIVE_LENGTH:
        return Path.stationary(ps)
    if not _segments_blocked(ps[None, :], pg[None, :], c, r, tol)[0]:
        return Path.from_primitives([Segment(_xy(ps), _xy(pg))], ds=ds)  # line of sight
    # Work in coordinates centred on the scene for conditioning.
    everything = np.r_[c, [ps, pg]]
    origin = 0.5 * (everything.min(axis=0) + everything.max(axis=0))
    prims = _shortest_primitives(ps - origin, pg - origin, c - origin, r, tol)
    if prims is None:
        raise _diagnose_no_path(ps - origin, pg - origin, c - origin, r, tol)
    # Snap the ends to the exact input points (they differ by rounding only).
    prims = [p.translated(origin) for p in prims]
    if isinstance(prims[0], Segment):
        prims[0] = Segment(_xy(ps), prims[0].end)
    if isinstance(prims[-1], Segment):
        prims[-1] = Segment(prims[-1].start, _xy(pg))
    return Path.from_primitives(prims, ds=ds)
