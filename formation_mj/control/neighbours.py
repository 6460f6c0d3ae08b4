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

from formation_mj.geometry import ObstacleIndex
from formation_mj.geometry import wrap_angle as wrap


@dataclass(frozen=True)
class Nearest:
    """Nearest object per robot.

    Attributes
    ----------
    gap : (n,) footprint-to-object gap [m]; inf when there is none.
    bearing : (n,) bearing in the robot frame [rad], > 0 = on the left.
    index : (n,) index of the object, -1 when there is none.
    (``nearest_obstacle`` takes an optional :class:`ObstacleIndex` built
    once per scene; without it the query is brute force.)
    closing_velocity : (n,) -d gap/dt [m/s] (robots only; zeros for obstacles).
    """

    gap: np.ndarray
    bearing: np.ndarray
    index: np.ndarray
    closing_velocity: np.ndarray


def _empty(n: int) -> Nearest:
    return Nearest(np.full(n, np.inf), np.zeros(n), np.full(n, -1), np.zeros(n))


def nearest_obstacle(pose: np.ndarray, footprint: np.ndarray, centres: np.ndarray,
                     radii: np.ndarray, index: ObstacleIndex | None = None) -> Nearest:
    """Nearest obstacle by gap, for every robot (eq. 6).

    Parameters
    ----------
    pose : (n, 3) x [m], y [m], φ [rad].
    footprint : (n,) footprint radius [m].
    centres : (m, 2) obstacle centres [m].
    radii : (m,) obstacle radii [m].
    """
    n = pose.shape[0]
    if len(radii) == 0:
        return _empty(n)
    if index is None:
        index = ObstacleIndex(centres, radii, brute_limit=len(radii))
    gap, j = index.nearest(pose[:, :2])
    d = centres[j] - pose[:, :2]
    bearing = wrap(np.arctan2(d[:, 1], d[:, 0]) - pose[:, 2])
    return Nearest(gap - footprint, bearing, j, np.zeros(n))


def nearest_robot(pose: np.ndarray, velocity: np.ndarray, footprint: np.ndarray) -> Nearest:
    """Nearest other robot by gap, with its closing velocity (eq. 7).

    Parameters
    ----------
    pose : (n, 3) x [m], y [m], φ [rad].
    velocity : (n, 2) planar velocities [m/s].
    footprint : (n,) footprint radius [m].
    """
    n = pose.shape[0]
    if n < 2:
        return _empty(n)
    delta = pose[None, :, :2] - pose[:, None, :2]
    dist = np.hypot(delta[..., 0], delta[..., 1])
    gaps = dist - footprint[:, None] - footprint[None, :]
    np.fill_diagonal(gaps, np.inf)
    j = np.argmin(gaps, axis=1)
    rows = np.arange(n)
    d = delta[rows, j]
    dn = np.maximum(dist[rows, j], 1e-12)
    dv = velocity[j] - velocity
    closing = -np.einsum("ij,ij->i", d, dv) / dn
    bearing = wrap(np.arctan2(d[:, 1], d[:, 0]) - pose[:, 2])
    return Nearest(gaps[rows, j], bearing, j, closing)


def all_gaps_min(pose: np.ndarray, footprint: np.ndarray) -> float:
    """Smallest footprint gap over all robot pairs [m] (inf for one robot)."""
    n = pose.shape[0]
    if n < 2:
        return float("inf")
    delta = pose[None, :, :2] - pose[:, None, :2]
    gaps = np.hypot(delta[..., 0], delta[..., 1]) - footprint[:, None] - footprint[None, :]
    iu = np.triu_indices(n, 1)
    return float(gaps[iu].min())
