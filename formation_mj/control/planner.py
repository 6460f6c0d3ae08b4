"""The leader's reference trajectory: the paper's "high level planner".

Ćosić et al. (2013) assume the leader follows a path produced by a high
level planner that the paper does not describe.  This module supplies one:

1. :func:`plan_path` — the shortest collision-free path from a start to a
   goal among circular obstacles, each inflated by the robot footprint
   radius plus a clearance margin.  It searches the *tangent (visibility)
   graph* of the inflated circles: straight tangent segments joined by arcs
   along the circles, so the result is G1-smooth (continuous heading) by
   construction.  The graph is directed by the sense of travel around each
   circle, so the path can never reverse its heading at a tangent point.
2. :meth:`Path.from_waypoints` — a polyline through caller-given points with
   every corner filleted by a circular arc (heading continuous), plus
   :meth:`Path.min_clearance` to check it against the obstacles.
3. :class:`Trajectory` — a trapezoidal (or, for short paths, triangular)
   speed profile along a :class:`Path`, at rest at both ends, with closed
   form s(t).
4. :func:`plan_leader_trajectory` — the one-call entry point.

All lengths are in metres, angles in radians, times in seconds.  This module
does not import mujoco.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TypeAlias

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.sparse import coo_array
from scipy.sparse.csgraph import connected_components, dijkstra

__all__ = (
    "Arc",
    "Clearance",
    "Path",
    "PlanningError",
    "Primitive",
    "Segment",
    "Trajectory",
    "obstacle_name",
    "plan_leader_trajectory",
    "plan_path",
)

FloatArray: TypeAlias = NDArray[np.float64]

TWO_PI = 2.0 * math.pi
#: Default geometric tolerance [m]: a path may graze an inflated circle this closely.
DEFAULT_TOL = 1e-9
#: Default arc-length sample spacing of a :class:`Path` [m].
DEFAULT_DS = 0.01
#: Primitives shorter than this are dropped [m].
_MIN_PRIMITIVE_LENGTH = 1e-12
#: Consecutive primitives must meet within this distance [m].
_JOIN_TOL = 1e-6
#: Maximum number of (segment, circle) pairs tested in one vectorised block.
_CHUNK = 1_000_000
#: Node labels of the tangent graph.
_START, _GOAL = 0, 1


class PlanningError(ValueError):
    """No admissible path: an endpoint is inside an obstacle, or none exists."""


def obstacle_name(index: int) -> str:
    """1-based obstacle name used in messages, as in the paper and the MJCF.

    Parameters
    ----------
    index : int
        0-based obstacle index.

    Returns
    -------
    str
        ``"obstacle{index + 1}"``.
    """
    return f"obstacle{index + 1}"


# ----------------------------------------------------------------------------
# Geometric primitives
# ----------------------------------------------------------------------------


def _unit(theta: ArrayLike) -> FloatArray:
    """Unit vectors (cos θ, sin θ), shape ``(..., 2)``."""
    th = np.asarray(theta, dtype=float)
    return np.stack([np.cos(th), np.sin(th)], axis=-1)


def _xy(p: ArrayLike) -> tuple[float, float]:
    a = np.asarray(p, dtype=float).reshape(2)
    return float(a[0]), float(a[1])


@dataclass(frozen=True)
class Segment:
    """Straight line piece of a path.

    Attributes
    ----------
    start, end : tuple[float, float]
        End points [m].
    """

    start: tuple[float, float]
    end: tuple[float, float]

    @property
    def length(self) -> float:
        """Length [m]."""
        return math.dist(self.start, self.end)

    @property
    def heading(self) -> float:
        """Constant heading [rad], in (-π, π]."""
        return math.atan2(self.end[1] - self.start[1], self.end[0] - self.start[0])

    @property
    def curvature(self) -> float:
        """Signed curvature [1/m] (zero)."""
        return 0.0

    def evaluate(self, u: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Points and headings at local arc length ``u`` [m] (shape (n,))."""
        p0, p1 = np.asarray(self.start), np.asarray(self.end)
        length = self.length
        frac = u / length if length > 0 else np.zeros_like(u)
        xy = p0 + frac[:, None] * (p1 - p0)
        return xy, np.full(u.shape, self.heading)

    def translated(self, offset: FloatArray) -> Segment:
        """Copy shifted by ``offset`` [m]."""
        return Segment(_xy(np.asarray(self.start) + offset), _xy(np.asarray(self.end) + offset))


@dataclass(frozen=True)
class Arc:
    """Circular arc piece of a path.

    Attributes
    ----------
    centre : tuple[float, float]
        Circle centre [m].
    radius : float
        Circle radius [m], > 0.
    theta0 : float
        Polar angle of the arc's first point about the centre [rad].
    sweep : float
        Signed swept angle [rad]: > 0 counter-clockwise (left turn),
        < 0 clockwise (right turn).
    """

    centre: tuple[float, float]
    radius: float
    theta0: float
    sweep: float

    @property
    def length(self) -> float:
        """Length [m]."""
        return self.radius * abs(self.sweep)

    @property
    def sense(self) -> float:
        """+1 for counter-clockwise travel, -1 for clockwise."""
        return 1.0 if self.sweep >= 0 else -1.0

    @property
    def curvature(self) -> float:
        """Signed curvature [1/m]: +1/radius for a left turn."""
        return self.sense / self.radius

    @property
    def start(self) -> tuple[float, float]:
        """First point [m]."""
        return _xy(np.asarray(self.centre) + self.radius * _unit(self.theta0))

    @property
    def end(self) -> tuple[float, float]:
        """Last point [m]."""
        return _xy(np.asarray(self.centre) + self.radius * _unit(self.theta0 + self.sweep))

    @property
    def heading(self) -> float:
        """Heading at the first point [rad]."""
        return self.theta0 + self.sense * 0.5 * math.pi

    def evaluate(self, u: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Points and headings at local arc length ``u`` [m] (shape (n,))."""
        theta = self.theta0 + self.sense * u / self.radius
        xy = np.asarray(self.centre) + self.radius * _unit(theta)
        return xy, theta + self.sense * 0.5 * math.pi

    def translated(self, offset: FloatArray) -> Arc:
        """Copy shifted by ``offset`` [m]."""
        return Arc(_xy(np.asarray(self.centre) + offset), self.radius, self.theta0, self.sweep)


Primitive: TypeAlias = Segment | Arc


@dataclass(frozen=True)
class Clearance:
    """Closest approach of a path to a set of circles.

    Attributes
    ----------
    distance : float
        Minimum over the path of (distance to centre - radius) [m]; negative
        when the path enters a circle (then minus the deepest penetration).
    s : float
        Arc length where it occurs [m].
    xy : tuple[float, float]
        Path point where it occurs [m].
    obstacle : int
        0-based index of the circle concerned (-1 if there are no circles).
    """

    distance: float
    s: float
    xy: tuple[float, float]
    obstacle: int

    @property
    def obstacle_name(self) -> str:
        """1-based name, e.g. ``"obstacle3"``."""
        return obstacle_name(self.obstacle)


# ----------------------------------------------------------------------------
# Path
# ----------------------------------------------------------------------------


def _readonly(a: ArrayLike) -> FloatArray:
    arr = np.array(a, dtype=float)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class Path:
    """A planar path densely sampled in arc length.

    Build with :func:`plan_path`, :meth:`from_waypoints`,
    :meth:`from_primitives` or :meth:`stationary`.

    Attributes
    ----------
    s : ndarray, shape (k,)
        Arc length of each sample [m], strictly increasing from 0.
    xy : ndarray, shape (k, 2)
        Sample positions [m].
    heading : ndarray, shape (k,)
        Tangent direction [rad], unwrapped (continuous, not wrapped to ±π).
    length : float
        Total length [m] (= ``s[-1]``).
    primitives : tuple[Segment | Arc, ...]
        The exact pieces the samples were taken from (empty for a
        zero-length path).
    """

    s: FloatArray
    xy: FloatArray
    heading: FloatArray
    length: float
    primitives: tuple[Primitive, ...] = field(default=())

    def __post_init__(self) -> None:
        s, xy, heading = _readonly(self.s), _readonly(self.xy), _readonly(self.heading)
        if s.ndim != 1 or s.size == 0 or xy.shape != (s.size, 2) or heading.shape != s.shape:
            raise ValueError("Path needs s (k,), xy (k, 2), heading (k,) with k >= 1")
        if s[0] != 0.0 or np.any(np.diff(s) <= 0):
            raise ValueError("Path.s must start at 0 and increase strictly")
        object.__setattr__(self, "s", s)
        object.__setattr__(self, "xy", xy)
        object.__setattr__(self, "heading", heading)
        object.__setattr__(self, "length", float(self.length))
        object.__setattr__(self, "primitives", tuple(self.primitives))

    # -- constructors --------------------------------------------------------

    @classmethod
    def stationary(cls, point: ArrayLike, heading: float = 0.0) -> Path:
        """Zero-length path at ``point`` [m] with the given ``heading`` [rad]."""
        p = np.asarray(point, dtype=float).reshape(1, 2)
        return cls(s=np.zeros(1), xy=p, heading=np.array([heading]), length=0.0)

    @classmethod
    def from_primitives(cls, primitives: Sequence[Primitive], ds: float = DEFAULT_DS) -> Path:
        """Sample a chain of segments and arcs.

        Parameters
        ----------
        primitives : sequence of Segment | Arc
            Consecutive pieces; each must start where the previous one ends.
            Pieces shorter than 1e-12 m are dropped.
        ds : float
            Maximum sample spacing in arc length [m].  Every piece is split
            into equal steps <= ``ds`` and its exact end points are samples.

        Returns
        -------
        Path
        """
        if not ds > 0:
            raise ValueError(f"ds must be > 0 m, got {ds}")
        if len(primitives) == 0:
            raise ValueError("from_primitives needs at least one primitive")
        kept = [p for p in primitives if p.length > _MIN_PRIMITIVE_LENGTH]
        if not kept:
            return cls.stationary(primitives[0].start, heading=primitives[0].heading)
        for a, b in itertools.pairwise(kept):
            gap = math.dist(a.end, b.start)
            if gap > _JOIN_TOL:
                raise ValueError(f"primitives do not join: gap {gap:.3g} m at {a.end}")
        s_parts: list[FloatArray] = []
        xy_parts: list[FloatArray] = []
        h_parts: list[FloatArray] = []
        s0 = 0.0
        h_end: float | None = None
        for k, prim in enumerate(kept):
            ell = prim.length
            n = max(1, math.ceil(ell / ds - 1e-9))
            u = np.linspace(0.0, ell, n + 1)
            xy, h = prim.evaluate(u)
            if h_end is not None:  # unwrap: start within π of where the last piece ended
                h = h + TWO_PI * round((h_end - h[0]) / TWO_PI)
            h_end = float(h[-1])
            first = 0 if k == 0 else 1  # the junction sample belongs to the previous piece
            s_parts.append(s0 + u[first:])
            xy_parts.append(xy[first:])
            h_parts.append(h[first:])
            s0 += ell
        s = np.concatenate(s_parts)
        s[-1] = s0
        return cls(
            s=s,
            xy=np.concatenate(xy_parts),
            heading=np.concatenate(h_parts),
            length=s0,
            primitives=tuple(kept),
        )

    @classmethod
    def from_waypoints(
        cls,
        points: ArrayLike,
        corner_radius: float = 0.3,
        ds: float = DEFAULT_DS,
    ) -> Path:
        """Polyline through ``points`` with every corner filleted by an arc.

        Parameters
        ----------
        points : array_like, shape (k, 2)
            The full list: start, intermediate waypoints, goal [m].
            Consecutive duplicates are ignored.
        corner_radius : float
            Fillet radius [m] (>= 0; 0 keeps sharp corners, and then the
            heading jumps).  At a corner turning by angle θ the fillet
            replaces ``corner_radius * tan(θ/2)`` of each adjacent leg; when
            a leg is too short for the fillets at both its ends, both are
            shrunk in proportion (smaller radius) so they just fit.
        ds : float
            Maximum sample spacing [m].

        Returns
        -------
        Path
            Tangent-continuous path.  It passes *near* the interior
            waypoints (the fillets cut the corners), exactly through the
            first and last point.

        Raises
        ------
        PlanningError
            If the polyline doubles back (a 180-degree turn cannot be
            filleted).
        """
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 2:
            raise ValueError(f"points must have shape (k>=2, 2), got {pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise ValueError("points must be finite")
        if corner_radius < 0:
            raise ValueError(f"corner_radius must be >= 0 m, got {corner_radius}")
        keep = np.ones(len(pts), dtype=bool)
        keep[1:] = np.hypot(*np.diff(pts, axis=0).T) > _MIN_PRIMITIVE_LENGTH
        pts = pts[keep]
        if len(pts) == 1:
            return cls.stationary(pts[0])
        legs = np.diff(pts, axis=0)
        leg_len = np.hypot(legs[:, 0], legs[:, 1])
        u = legs / leg_len[:, None]
        n_corner = len(pts) - 2
        u_in, u_out = u[:-1], u[1:]
        turn = np.arctan2(
            u_in[:, 0] * u_out[:, 1] - u_in[:, 1] * u_out[:, 0],
            np.einsum("ij,ij->i", u_in, u_out),
        )
        reverse = np.flatnonzero(math.pi - np.abs(turn) < 1e-6)
        if reverse.size:
            i = int(reverse[0]) + 1
            raise PlanningError(
                f"waypoint path doubles back at point {i} {tuple(pts[i].round(4))} "
                "(a 180-degree turn cannot be filleted)"
            )
        half = 0.5 * np.abs(turn)
        tan_half = np.tan(half)
        t = corner_radius * tan_half  # tangent length of each fillet [m]
        # leg j runs from point j to j+1: fillets of corner j-1 (at point j) and corner j.
        t_at_leg = np.zeros(len(legs))
        t_at_leg[1:] += t
        t_at_leg[:-1] += t
        ratio = np.minimum(1.0, leg_len / np.where(t_at_leg > 0, t_at_leg, np.inf))
        if n_corner:
            t = t * np.minimum(ratio[:-1], ratio[1:])
        prims: list[Primitive] = []
        current = pts[0]
        for i in range(n_corner):
            corner = pts[i + 1]
            if t[i] <= _MIN_PRIMITIVE_LENGTH or abs(turn[i]) < 1e-12:
                continue
            a = corner - t[i] * u_in[i]
            b = corner + t[i] * u_out[i]
            radius = t[i] / tan_half[i]
            normal = np.sign(turn[i]) * np.array([-u_in[i, 1], u_in[i, 0]])
            centre = a + radius * normal
            prims.append(Segment(_xy(current), _xy(a)))
            theta0 = math.atan2(a[1] - centre[1], a[0] - centre[0])
            prims.append(Arc(_xy(centre), float(radius), theta0, float(turn[i])))
            current = b
        prims.append(Segment(_xy(current), _xy(pts[-1])))
        return cls.from_primitives(prims, ds=ds)

    # -- queries -------------------------------------------------------------

    @property
    def start(self) -> FloatArray:
        """First point [m], shape (2,)."""
        return self.xy[0]

    @property
    def end(self) -> FloatArray:
        """Last point [m], shape (2,)."""
        return self.xy[-1]

    def point_at(self, s: float | ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Position and heading at arc length ``s``, by linear interpolation.

        Parameters
        ----------
        s : float or array_like, shape (...)
            Arc length [m]; clipped to [0, length].

        Returns
        -------
        xy : ndarray, shape (..., 2)
            Position [m].
        heading : ndarray, shape (...)
            Heading [rad], interpolated on the unwrapped samples.
        """
        q = np.clip(np.asarray(s, dtype=float), 0.0, self.length)
        x = np.interp(q, self.s, self.xy[:, 0])
        y = np.interp(q, self.s, self.xy[:, 1])
        return np.stack([x, y], axis=-1), np.interp(q, self.s, self.heading)

    def curvature_at(self, s: float | ArrayLike) -> FloatArray:
        """Signed curvature [1/m] at arc length ``s`` [m] (piecewise constant).

        At a junction of two primitives the value of the following one is
        returned.  A path without primitives reports zero.
        """
        q = np.asarray(s, dtype=float)
        if not self.primitives:
            return np.zeros_like(q)
        bounds = np.cumsum([p.length for p in self.primitives])[:-1]
        kappa = np.array([p.curvature for p in self.primitives])
        return kappa[np.searchsorted(bounds, q, side="right")]

    def min_clearance(self, centres: ArrayLike, radii: ArrayLike) -> Clearance:
        """Closest approach of the path to the boundaries of circles.

        Computed exactly on the primitives (not on the samples).

        Parameters
        ----------
        centres : array_like, shape (m, 2)
            Circle centres [m].
        radii : array_like, shape (m,)
            Circle radii [m] (pass the *inflated* radii to check a robot of
            that footprint plus margin).

        Returns
        -------
        Clearance
            Minimum of (distance to centre - radius) over the path and
            circles [m], negative if the path cuts a circle, with where it
            happens.  With no circles, ``distance`` is +inf.
        """
        c, r = _as_circles(centres, radii)
        if len(c) == 0:
            return Clearance(math.inf, 0.0, _xy(self.xy[0]), -1)
        if self.primitives:
            pieces = list(self.primitives)
        elif self.length > 0:  # arrays only: treat the samples as a polyline
            pieces = [Segment(_xy(a), _xy(b)) for a, b in itertools.pairwise(self.xy)]
        else:
            pieces = []
        if not pieces:
            d = np.hypot(*(self.xy[0] - c).T) - r
            k = int(np.argmin(d))
            return Clearance(float(d[k]), 0.0, _xy(self.xy[0]), k)
        best = Clearance(math.inf, 0.0, _xy(self.xy[0]), -1)
        s0 = 0.0
        for prim in pieces:
            dist, u = _primitive_distance(prim, c)
            gap = dist - r
            k = int(np.argmin(gap))
            if gap[k] < best.distance:
                xy, _ = prim.evaluate(np.array([u[k]]))
                best = Clearance(float(gap[k]), s0 + float(u[k]), _xy(xy[0]), k)
            s0 += prim.length
        return best


def _primitive_distance(prim: Primitive, c: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Minimum distance from each centre to a primitive and where (local s).

    Returns
    -------
    dist : ndarray, shape (m,)
        Minimum distance [m] from each centre to the primitive.
    u : ndarray, shape (m,)
        Local arc length [m] of the closest point.
    """
    if isinstance(prim, Segment):
        a = np.asarray(prim.start)
        d = np.asarray(prim.end) - a
        ell = prim.length
        w = c - a
        u = np.clip(w @ d / ell, 0.0, ell) if ell > 0 else np.zeros(len(c))
        foot = a + (u / ell if ell > 0 else u)[:, None] * d
        return np.hypot(*(c - foot).T), u
    centre = np.asarray(prim.centre)
    v = c - centre
    big_d = np.hypot(v[:, 0], v[:, 1])
    phi = np.arctan2(v[:, 1], v[:, 0])
    rel = np.mod((phi - prim.theta0) * prim.sense, TWO_PI)
    span = abs(prim.sweep)
    p0, p1 = np.asarray(prim.start), np.asarray(prim.end)
    d0 = np.hypot(*(c - p0).T)
    d1 = np.hypot(*(c - p1).T)
    inside = rel <= span
    dist = np.where(inside, np.abs(big_d - prim.radius), np.minimum(d0, d1))
    u = np.where(inside, rel * prim.radius, np.where(d0 <= d1, 0.0, prim.length))
    return dist, u


# ----------------------------------------------------------------------------
# Tangent-graph planner
# ----------------------------------------------------------------------------


def _as_point(p: ArrayLike, name: str) -> FloatArray:
    a = np.asarray(p, dtype=float)
    if a.shape != (2,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be a finite point of shape (2,), got {a!r}")
    return a


def _as_circles(centres: ArrayLike, radii: ArrayLike) -> tuple[FloatArray, FloatArray]:
    c = np.asarray(centres, dtype=float).reshape(-1, 2)
    r = np.asarray(radii, dtype=float).reshape(-1)
    if len(c) != len(r):
        raise ValueError(f"{len(c)} centres but {len(r)} radii")
    if not (np.all(np.isfinite(c)) and np.all(np.isfinite(r))):
        raise ValueError("obstacle centres and radii must be finite")
    if np.any(r < 0):
        raise ValueError("obstacle radii must be >= 0 m")
    return c, r


def _check_free(p: FloatArray, what: str, c: FloatArray, r: FloatArray, tol: float) -> None:
    """Raise PlanningError if point ``p`` lies inside an (inflated) circle."""
    if len(c) == 0:
        return
    d = np.hypot(*(p - c).T)
    depth = r - d
    bad = np.flatnonzero(depth > tol)
    if bad.size == 0:
        return
    bad = bad[np.argsort(-depth[bad])]
    k = int(bad[0])
    msg = (
        f"{what} ({p[0]:.4g}, {p[1]:.4g}) m lies inside inflated {obstacle_name(k)} "
        f"by {depth[k]:.4g} m (distance to its centre {d[k]:.4g} m < inflated radius "
        f"{r[k]:.4g} m)"
    )
    if bad.size > 1:
        msg += "; also inside " + ", ".join(obstacle_name(int(j)) for j in bad[1:])
    raise PlanningError(msg)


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


# ----------------------------------------------------------------------------
# Time parameterisation
# ----------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Trapezoidal speed profile along a path, at rest at both ends.

    Accelerates at ``accel`` to ``speed``, cruises, and decelerates at
    ``accel`` to stop exactly at the end of the path; when the path is
    shorter than ``speed**2 / accel`` the profile is triangular with peak
    speed ``sqrt(accel * length)``.

    Attributes
    ----------
    path : Path
        Geometric path.
    speed : float
        Cruise speed [m/s], > 0.
    accel : float
        Acceleration and deceleration magnitude [m/s^2], > 0.
    """

    path: Path
    speed: float
    accel: float

    def __post_init__(self) -> None:
        if not (self.speed > 0 and math.isfinite(self.speed)):
            raise ValueError(f"speed must be a positive finite m/s value, got {self.speed}")
        if not (self.accel > 0 and math.isfinite(self.accel)):
            raise ValueError(f"accel must be a positive finite m/s^2 value, got {self.accel}")
        object.__setattr__(self, "speed", float(self.speed))
        object.__setattr__(self, "accel", float(self.accel))

    @property
    def length(self) -> float:
        """Path length [m]."""
        return self.path.length

    @property
    def peak_speed(self) -> float:
        """Highest speed reached [m/s]: ``speed``, or less if triangular."""
        return min(self.speed, math.sqrt(self.accel * self.length))

    @property
    def t_accel(self) -> float:
        """Duration of the acceleration (= deceleration) phase [s]."""
        return self.peak_speed / self.accel

    @property
    def t_cruise(self) -> float:
        """Duration of the constant-speed phase [s] (0 if triangular)."""
        v = self.peak_speed
        return max(0.0, (self.length - v * v / self.accel) / v) if v > 0 else 0.0

    @property
    def duration(self) -> float:
        """Time to reach the goal [s]: L/v + v/a, or 2 sqrt(L/a) if triangular."""
        return 2.0 * self.t_accel + self.t_cruise

    @property
    def is_triangular(self) -> bool:
        """True if the path is too short to reach the cruise speed."""
        return self.length < self.speed**2 / self.accel

    def s_at(self, t: float | ArrayLike) -> FloatArray:
        """Arc length travelled at time ``t`` [s] (closed form), in metres."""
        tt = np.asarray(t, dtype=float)
        a, v, ta, tc = self.accel, self.peak_speed, self.t_accel, self.t_cruise
        total, length = self.duration, self.length
        s = np.where(
            tt < ta,
            0.5 * a * tt**2,
            np.where(
                tt < ta + tc, 0.5 * v * ta + v * (tt - ta), length - 0.5 * a * (total - tt) ** 2
            ),
        )
        s = np.where(tt <= 0, 0.0, np.where(tt >= total, length, s))
        return np.clip(s, 0.0, length)

    def speed_at(self, t: float | ArrayLike) -> FloatArray:
        """Speed along the path at time ``t`` [s], in m/s (0 outside [0, duration])."""
        tt = np.asarray(t, dtype=float)
        a, v, ta, tc = self.accel, self.peak_speed, self.t_accel, self.t_cruise
        total = self.duration
        sp = np.minimum(v, np.minimum(a * tt, a * (total - tt)))
        sp = np.where((tt > ta) & (tt < ta + tc), v, sp)
        return np.where((tt <= 0) | (tt >= total), 0.0, np.maximum(sp, 0.0))

    def sample(self, t: float | ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Reference pose and velocity at time ``t``.

        Parameters
        ----------
        t : float or array_like, shape (...)
            Time [s].  Before 0 the start is held, after ``duration`` the
            goal is held with the final heading, both at zero velocity.

        Returns
        -------
        xy : ndarray, shape (..., 2)
            Position [m].
        heading : ndarray, shape (...)
            Heading [rad] (unwrapped, continuous in t).
        velocity : ndarray, shape (..., 2)
            ``speed(t) * (cos heading, sin heading)`` [m/s].
        """
        xy, heading = self.path.point_at(self.s_at(t))
        sp = self.speed_at(t)
        vel = sp[..., None] * np.stack([np.cos(heading), np.sin(heading)], axis=-1)
        return xy, heading, vel


# ----------------------------------------------------------------------------
# Entry point
# ----------------------------------------------------------------------------


def plan_leader_trajectory(
    start: ArrayLike,
    goal: ArrayLike,
    centres: ArrayLike,
    radii: ArrayLike,
    inflate: float,
    speed: float,
    accel: float,
    waypoints: ArrayLike | None = None,
    corner_radius: float = 0.3,
    *,
    ds: float = DEFAULT_DS,
    tol: float = DEFAULT_TOL,
) -> Trajectory:
    """Plan the leader's reference trajectory from ``start`` to ``goal``.

    Parameters
    ----------
    start, goal : array_like, shape (2,)
        End points [m].
    centres : array_like, shape (m, 2)
        Obstacle centres [m].
    radii : array_like, shape (m,)
        Obstacle radii [m].
    inflate : float
        Robot footprint radius + clearance margin added to every radius [m].
    speed : float
        Cruise speed [m/s].
    accel : float
        Acceleration limit [m/s^2].
    waypoints : array_like, shape (k, 2), optional
        Intermediate points [m].  If given, the path is the filleted
        polyline start -> waypoints -> goal instead of the shortest path.
    corner_radius : float
        Fillet radius of the waypoint polyline's corners [m].
    ds : float
        Path sample spacing [m].
    tol : float
        Geometric tolerance [m], see :func:`plan_path`.

    Returns
    -------
    Trajectory

    Raises
    ------
    PlanningError
        Start or goal inside an inflated obstacle, no path, or a waypoint
        path that cuts an inflated obstacle (named, with where and how deep).
    """
    if waypoints is None:
        path = plan_path(start, goal, centres, radii, inflate, ds=ds, tol=tol)
        return Trajectory(path, speed, accel)
    ps, pg = _as_point(start, "start"), _as_point(goal, "goal")
    c, r0 = _as_circles(centres, radii)
    if not inflate >= 0:
        raise ValueError(f"inflate must be >= 0 m, got {inflate}")
    r = r0 + inflate
    _check_free(ps, "start", c, r, tol)
    _check_free(pg, "goal", c, r, tol)
    wp = np.asarray(waypoints, dtype=float).reshape(-1, 2)
    path = Path.from_waypoints(np.r_[[ps], wp, [pg]], corner_radius=corner_radius, ds=ds)
    clear = path.min_clearance(c, r)
    if clear.distance < -tol:
        raise PlanningError(
            f"waypoint path cuts inflated {clear.obstacle_name} by {-clear.distance:.4g} m "
            f"at s = {clear.s:.4g} m, ({clear.xy[0]:.4g}, {clear.xy[1]:.4g}) m"
        )
    return Trajectory(path, speed, accel)
