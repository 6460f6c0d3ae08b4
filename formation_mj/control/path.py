"""The leader's path: straight segments and circular arcs, G1-smooth, against arc length.

:class:`Path` is what :func:`formation_mj.control.planner.plan_path` returns
and what :meth:`Path.from_waypoints` builds through caller-given points
(every corner filleted by a circular arc, heading continuous), with
:meth:`Path.min_clearance` to check it against the obstacles. The
primitives are :class:`Segment` and :class:`Arc`. All lengths are in
metres, angles in radians. This module does not import mujoco.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TypeAlias

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = (
    "Arc",
    "Clearance",
    "Path",
    "PlanningError",
    "Primitive",
    "Segment",
    "obstacle_name",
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
