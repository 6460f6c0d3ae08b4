"""Nearest obstacle and nearest robot: the inputs of eqs. (6), (7) and (11).

    d_TO = |(x_O, y_O) - (x, y)| - r_O - R          (eq. 6; R = footprint radius)
    α_TO = wrap(atan2(y_O - y, x_O - x) - φ)
    d_TV = |(x_V, y_V) - (x, y)| - R - R_V          (eq. 7)
    α_TV = wrap(atan2(y_V - y, x_V - x) - φ)
    v_TV = -d/dt d_TV

The paper's footprint is b; here it is the bumper radius R read from the
compiled model (it encloses the wheels, R > b). **Choice**: the OAC uses the
nearest obstacle by gap, the VAC the nearest robot by gap; v_TV is computed
exactly from the relative velocity, -(Δp · Δv)/|Δp|, so it does not jump when
the nearest robot changes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from formation_mj.world.geometry import (
    GridTables,
    ObstacleIndex,
    grid_tables,
    nearest_by_gap,
    wrap1,
)


@dataclass(frozen=True)
class Nearest:
    """Nearest object per robot.

    Attributes
    ----------
    gap : (n,) footprint-to-object gap [m]; inf when there is none.
    bearing : (n,) bearing in the robot frame [rad], > 0 = on the left.
    index : (n,) index of the object, -1 when there is none.
    closing_velocity : (n,) -d gap/dt [m/s] (robots only; zeros for obstacles).
    """

    gap: np.ndarray
    bearing: np.ndarray
    index: np.ndarray
    closing_velocity: np.ndarray


def _empty(n: int) -> Nearest:
    return Nearest(np.full(n, np.inf), np.zeros(n), np.full(n, -1), np.zeros(n))


@njit(cache=True)
def nearest_obstacles_into(pose: np.ndarray, footprint: np.ndarray, tables: GridTables,
                           gap: np.ndarray, bearing: np.ndarray, index: np.ndarray) -> None:
    """Eq. (6) for every robot, written into ``gap``, ``bearing``, ``index`` (n,).

    ``tables`` is :attr:`ObstacleIndex.tables` (every obstacle); no obstacle
    gives (inf, 0, -1).
    """
    cx, cy = tables.x, tables.y
    for i in range(pose.shape[0]):
        g, j = nearest_by_gap(tables, pose[i, 0], pose[i, 1])
        index[i] = j
        if j < 0:
            gap[i], bearing[i] = np.inf, 0.0
            continue
        gap[i] = g - footprint[i]
        bearing[i] = wrap1(np.arctan2(cy[j] - pose[i, 1], cx[j] - pose[i, 0]) - pose[i, 2])


@njit(cache=True)
def nearest_robots_into(pose: np.ndarray, velocity: np.ndarray, footprint: np.ndarray,
                        gap: np.ndarray, bearing: np.ndarray, index: np.ndarray,
                        closing: np.ndarray, brute_limit: int = 32) -> None:
    """Eq. (7) for every robot, written into ``gap``, ``bearing``, ``index``, ``closing`` (n,).

    Up to ``brute_limit`` robots every pair is checked; above, the robots are
    bucketed into a grid every call (O(n), :func:`~formation_mj.world.geometry.nearest_by_gap`).
    """
    nearest_robots_seen_into(pose, velocity, pose, velocity, footprint, gap, bearing, index,
                             closing, brute_limit)


@njit(cache=True)
def nearest_robots_seen_into(own: np.ndarray, own_velocity: np.ndarray, others: np.ndarray,
                             others_velocity: np.ndarray, footprint: np.ndarray,
                             gap: np.ndarray, bearing: np.ndarray, index: np.ndarray,
                             closing: np.ndarray, brute_limit: int = 32) -> None:
    """Eq. (7) when each robot knows itself by ``own`` (n, 3), ``own_velocity`` (n, 2)
    [m, rad, m/s] and the others by ``others``, ``others_velocity`` (what it received
    of them; row i, robot i's own broadcast state, is not used by robot i).

    With ``others is own`` this is :func:`nearest_robots_into`, bit for bit.
    """
    n = own.shape[0]
    if n < 2:
        gap[:], bearing[:], index[:], closing[:] = np.inf, 0.0, -1, 0.0
        return
    x, y = others[:, 0].copy(), others[:, 1].copy()
    tables = grid_tables(x, y, footprint, n <= brute_limit, 0.0)
    for i in range(n):
        g, j = nearest_by_gap(tables, own[i, 0], own[i, 1], i, footprint[i])
        dx, dy = x[j] - own[i, 0], y[j] - own[i, 1]
        dn = max(np.hypot(dx, dy), 1e-12)
        gap[i], index[i] = g, j
        closing[i] = -(dx * (others_velocity[j, 0] - own_velocity[i, 0])
                       + dy * (others_velocity[j, 1] - own_velocity[i, 1])) / dn
        bearing[i] = wrap1(np.arctan2(dy, dx) - own[i, 2])


def nearest_obstacle(pose: np.ndarray, footprint: np.ndarray, centres: np.ndarray,
                     radii: np.ndarray, index: ObstacleIndex | None = None) -> Nearest:
    """Nearest obstacle by gap, for every robot (eq. 6).

    Parameters
    ----------
    pose : (n, 3) x [m], y [m], φ [rad].
    footprint : (n,) footprint radius [m].
    centres : (m, 2) obstacle centres [m].
    radii : (m,) obstacle radii [m].
    index : the scene's :class:`ObstacleIndex`, built once (else built here).
    """
    n = pose.shape[0]
    if index is None:
        index = ObstacleIndex(centres, radii)
    out = Nearest(np.empty(n), np.empty(n), np.empty(n, np.int64), np.zeros(n))
    nearest_obstacles_into(np.ascontiguousarray(pose, dtype=float),
                           np.asarray(footprint, dtype=float), index.tables,
                           out.gap, out.bearing, out.index)
    return out


def nearest_robot(pose: np.ndarray, velocity: np.ndarray, footprint: np.ndarray) -> Nearest:
    """Nearest other robot by gap, with its closing velocity (eq. 7).

    Parameters
    ----------
    pose : (n, 3) x [m], y [m], φ [rad].
    velocity : (n, 2) planar velocities [m/s].
    footprint : (n,) footprint radius [m].
    """
    n = pose.shape[0]
    out = Nearest(np.empty(n), np.empty(n), np.empty(n, np.int64), np.empty(n))
    nearest_robots_into(np.ascontiguousarray(pose, dtype=float),
                        np.ascontiguousarray(velocity, dtype=float),
                        np.asarray(footprint, dtype=float),
                        out.gap, out.bearing, out.index, out.closing_velocity)
    return out


def all_gaps_min(pose: np.ndarray, footprint: np.ndarray) -> float:
    """Smallest footprint gap over all robot pairs [m] (inf for one robot)."""
    n = pose.shape[0]
    if n < 2:
        return float("inf")
    delta = pose[None, :, :2] - pose[:, None, :2]
    gaps = np.hypot(delta[..., 0], delta[..., 1]) - footprint[:, None] - footprint[None, :]
    iu = np.triu_indices(n, 1)
    return float(gaps[iu].min())
