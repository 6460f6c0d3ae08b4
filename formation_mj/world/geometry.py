"""Fleet geometry and limits as plain arrays: what the controllers may know.

Everything here is *read from the compiled MJCF model* by
:func:`formation_mj.world.scene.fleet_geometry` (one source of truth); this module
only holds the values and never imports mujoco, so the controllers can use it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numba import njit, vectorize


@njit(cache=True)
def wrap1(a: float) -> float:
    """Map one angle [rad] to (-pi, pi]; an angle already in range is returned unchanged."""
    if a != a or -np.pi < a <= np.pi:  # NaN in, NaN out (no FP warning); in range
        return a
    return np.pi - np.mod(np.pi - a, 2.0 * np.pi)


@vectorize(["float64(float64)"], cache=True)
def _wrap_ufunc(a: float) -> float:
    return wrap1(a)


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """:func:`wrap1` element-wise (same arithmetic): angles [rad] to (-pi, pi]."""
    return _wrap_ufunc(np.asarray(a, dtype=float))


@dataclass(frozen=True)
class FleetGeometry:
    """Geometry and wheel limits of every robot and obstacle in a scene.

    Attributes
    ----------
    robot_names : tuple[str, ...]
        ``("leader", "follower1", ...)``; index 0 is the leader.
    wheel_radius : ndarray, shape (n,)
        Wheel radius r of each robot [m] (paper: 0.06).
    half_track : ndarray, shape (n,)
        Half the wheel track, b [m] (paper: 0.15, track 2b = 0.30).
    footprint_radius : ndarray, shape (n,)
        Radius of the bumper cylinder that encloses the wheels [m]; the
        robot's collision footprint, used for d_TO (eq. 6) and d_TV (eq. 7).
    wheel_speed_max : ndarray, shape (n,)
        Wheel angular speed limit, the actuator ctrlrange [rad/s].
    obstacle_names : tuple[str, ...]
        ``("obstacle1", ...)``, 1-based as in the paper.
    obstacle_centers : ndarray, shape (m, 2)
        Cylinder axes in the plane [m].
    obstacle_radii : ndarray, shape (m,)
        Cylinder radii [m].
    bumper_height : ndarray, shape (n,)
        Height of each robot's bumper-cylinder centre above the floor [m]
        (where the geometric overlap events of the ideal plant are placed).
    wheel_accel_max : ndarray, shape (n,)
        The largest wheel acceleration the model's actuators can give when
        the robot drives straight [rad/s²]
        (:func:`formation_mj.world.scene.wheel_accel_max`): a property of
        the robot, the same on both plants (the ideal plant does not enforce
        it: its wheels take any command at once).
    """

    robot_names: tuple[str, ...]
    wheel_radius: np.ndarray
    half_track: np.ndarray
    footprint_radius: np.ndarray
    wheel_speed_max: np.ndarray
    obstacle_names: tuple[str, ...]
    obstacle_centers: np.ndarray
    obstacle_radii: np.ndarray
    bumper_height: np.ndarray
    wheel_accel_max: np.ndarray

    @property
    def n_robots(self) -> int:
        return len(self.robot_names)

    @property
    def n_obstacles(self) -> int:
        return len(self.obstacle_names)

    @property
    def entity_names(self) -> tuple[str, ...]:
        """Robots first, then obstacles: the index space of contact pairs."""
        return self.robot_names + self.obstacle_names


# -- spatial index -------------------------------------------------------------------------
#
# A uniform grid of square cells (a counting sort of the points) searched in
# rings of cells around the query point. Exact: after the rings up to k - 1,
# every point not yet visited lies at least (k - 1)·cell from the query, so its
# gap is at least (k - 1)·cell - r_max - r_query, and the search stops as soon
# as the best gap is strictly below that bound. Ties go to the lower index, as
# an argmin over all points would. Building is O(m), a query O(1) on average
# for points spread over the plane (the controllers' case), O(m) at worst.

def plain(bundle: Any) -> Any:
    """A bundle of kernel arguments (``NamedTuple``s, nested) as plain tuples of the same arrays.

    Inside compiled code the kernels work on named bundles. From Python they
    are called with plain tuples: numba types a plain tuple of arrays in the
    C fast path of its dispatcher, a ``NamedTuple`` through its Python
    ``typeof``, about 1-3 µs per field on every call. A kernel called from
    Python rebuilds the names on entry (``GridTables(*t)``, free once compiled).
    The arrays are the same objects, so in-place updates are shared.
    """
    if isinstance(bundle, tuple):
        return tuple(plain(v) for v in bundle)
    return bundle


class GridTables(NamedTuple):
    """The uniform grid of :func:`grid_tables` over m circles, for :func:`nearest_by_gap`.

    Attributes
    ----------
    x, y, r : (m,) circle centres and radii [m].
    r_max : the largest radius [m] (0 without circles).
    x0, y0 : the grid's lower-left corner [m].
    cell : cell side [m].
    nx, ny : cells along x and y.
    start : (nx·ny + 1,) the circles of cell c = i·ny + j are
        ``items[start[c]:start[c + 1]]``.
    items : (m,) circle indices sorted by cell.
    brute : scan every circle instead (small sets are faster so).
    """

    x: np.ndarray
    y: np.ndarray
    r: np.ndarray
    r_max: float
    x0: float
    y0: float
    cell: float
    nx: int
    ny: int
    start: np.ndarray
    items: np.ndarray
    brute: bool


@njit(cache=True)
def _cell_size(x: np.ndarray, y: np.ndarray, min_cell: float) -> float:
    """Cell side [m]: about one point per cell, at least ``min_cell``, at most 4m + 16 cells."""
    m = x.size
    w = max(x.max() - x.min(), min_cell)
    h = max(y.max() - y.min(), min_cell)
    cell = max(min_cell, np.sqrt(w * h / m))
    while (w / cell + 1.0) * (h / cell + 1.0) > 4.0 * m + 16.0:
        cell *= 1.5
    return cell


@njit(cache=True)
def bucket(x: np.ndarray, y: np.ndarray, cell: float):
    """Counting sort of the points into cells: (x0, y0, nx, ny, start, items).

    The points of cell c = i·ny + j are ``items[start[c]:start[c + 1]]``, in
    increasing index order.
    """
    m = x.size
    x0, y0 = x.min(), y.min()
    nx = int((x.max() - x0) / cell) + 1
    ny = int((y.max() - y0) / cell) + 1
    start = np.zeros(nx * ny + 1, np.int64)
    cell_of = np.empty(m, np.int64)
    for i in range(m):
        c = int((x[i] - x0) / cell) * ny + int((y[i] - y0) / cell)
        cell_of[i] = c
        start[c + 1] += 1
    for c in range(nx * ny):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    items = np.empty(m, np.int64)
    for i in range(m):
        c = cell_of[i]
        items[fill[c]] = i
        fill[c] += 1
    return x0, y0, nx, ny, start, items


@njit(cache=True)
def grid_tables(x: np.ndarray, y: np.ndarray, r: np.ndarray, brute: bool,
                min_cell: float = 0.0) -> GridTables:
    """Index circles (centres x, y [m], radii r [m]) for :func:`nearest_by_gap`."""
    m = x.size
    r_max = r.max() if m else 0.0
    if brute or m == 0:
        return GridTables(x, y, r, r_max, 0.0, 0.0, 1.0, 1, 1, np.zeros(2, np.int64),
                          np.arange(m), True)
    cell = _cell_size(x, y, max(min_cell, 2.0 * r_max, 1e-9))
    x0, y0, nx, ny, start, items = bucket(x, y, cell)
    return GridTables(x, y, r, r_max, x0, y0, cell, nx, ny, start, items, False)


@njit(cache=True)
def _scan(px: float, py: float, skip: int, rq: float, x: np.ndarray, y: np.ndarray,
          r: np.ndarray, items: np.ndarray, lo: int, hi: int, best: float,
          best_j: int) -> tuple[float, int]:
    for t in range(lo, hi):
        o = items[t]
        if o == skip:
            continue
        g = np.hypot(x[o] - px, y[o] - py) - r[o] - rq
        if g < best or (g == best and o < best_j):
            best, best_j = g, o
    return best, best_j


@njit(cache=True)
def nearest_by_gap(tables: GridTables, px: float, py: float, skip: int = -1,
                   rq: float = 0.0) -> tuple[float, int]:
    """Smallest gap |c_j - p| - r_j - rq [m] over circles j != skip, and its j.

    (inf, -1) when there is none. ``rq`` is the query's own radius [m]
    (0 for a point; a robot's footprint for robot-robot gaps, eq. 7).
    """
    x, y, r, r_max, x0, y0, cell, nx, ny, start, items, brute = tables
    best, best_j = np.inf, -1
    if brute:
        return _scan(px, py, skip, rq, x, y, r, items, 0, items.size, best, best_j)
    fi = min(max((px - x0) / cell, -1e9), 1e9)
    fj = min(max((py - y0) / cell, -1e9), 1e9)
    ci, cj = int(np.floor(fi)), int(np.floor(fj))
    k0 = max(0, -ci, ci - (nx - 1), -cj, cj - (ny - 1))
    k1 = max(ci, nx - 1 - ci, cj, ny - 1 - cj)
    for k in range(k0, k1 + 1):
        if best_j >= 0 and best < (k - 1) * cell - r_max - rq:
            break
        for i in range(max(ci - k, 0), min(ci + k, nx - 1) + 1):
            if abs(i - ci) == k:  # a full column of the ring
                for j in range(max(cj - k, 0), min(cj + k, ny - 1) + 1):
                    c = i * ny + j
                    best, best_j = _scan(px, py, skip, rq, x, y, r, items, start[c],
                                         start[c + 1], best, best_j)
            else:  # its top and bottom cells
                for j in (cj - k, cj + k):
                    if 0 <= j < ny:
                        c = i * ny + j
                        best, best_j = _scan(px, py, skip, rq, x, y, r, items, start[c],
                                             start[c + 1], best, best_j)
    return best, best_j


@njit(cache=True)
def _nearest_batch(plain_tables: tuple, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    tables = GridTables(*plain_tables)
    n = xy.shape[0]
    gap = np.empty(n)
    idx = np.empty(n, np.int64)
    for i in range(n):
        gap[i], idx[i] = nearest_by_gap(tables, xy[i, 0], xy[i, 1])
    return gap, idx


class ObstacleIndex:
    """Exact nearest-by-gap and overlap queries against many circles.

    A uniform grid (see :func:`nearest_by_gap`); at or below ``brute_limit``
    circles every query scans them all, which is faster for a few.

    Parameters
    ----------
    centres : (m, 2) obstacle centres [m].
    radii : (m,) obstacle radii [m].
    brute_limit : scan every circle up to this many.
    """

    def __init__(self, centres: np.ndarray, radii: np.ndarray, brute_limit: int = 24) -> None:
        self.centres = np.ascontiguousarray(np.asarray(centres, dtype=float).reshape(-1, 2))
        self.radii = np.ascontiguousarray(np.asarray(radii, dtype=float))
        self.tables: GridTables = grid_tables(
            self.centres[:, 0].copy(), self.centres[:, 1].copy(), self.radii,
            len(self.radii) <= brute_limit)
        #: :attr:`tables` as plain tuples, for kernels called from Python (:func:`plain`).
        self.plain_tables = plain(self.tables)

    def nearest(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Smallest centre distance minus radius (p,) [m] and its obstacle index (p,).

        (inf, -1) for every point when there are no obstacles.
        """
        xy = np.ascontiguousarray(np.asarray(xy, dtype=float).reshape(-1, 2))
        return _nearest_batch(self.plain_tables, xy)

    def blocked(self, xy: np.ndarray, clearance: np.ndarray) -> np.ndarray:
        """True where a point (p, 2) lies within clearance (p,) of an obstacle surface."""
        gap, _ = self.nearest(xy)
        return gap < clearance
