"""Fleet geometry and limits as plain arrays: what the controllers may know.

Everything here is *read from the compiled MJCF model* by
:func:`formation_mj.scene.fleet_geometry` (one source of truth); this module
only holds the values and never imports mujoco, so the controllers can use it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Map angles [rad] to (-pi, pi]; angles already in range are returned unchanged."""
    a = np.asarray(a, dtype=float)
    inside = (a > -np.pi) & (a <= np.pi)
    return np.where(inside, a, np.pi - np.mod(np.pi - a, 2.0 * np.pi))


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
    """

    robot_names: tuple[str, ...]
    wheel_radius: np.ndarray
    half_track: np.ndarray
    footprint_radius: np.ndarray
    wheel_speed_max: np.ndarray
    obstacle_names: tuple[str, ...]
    obstacle_centers: np.ndarray
    obstacle_radii: np.ndarray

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


class ObstacleIndex:
    """Exact nearest-by-gap and overlap queries against many circles.

    A k-d tree over the centres gives the ``k`` nearest centres; the gap
    d - r of an obstacle farther than the k-th centre is at least
    d_k - r_max, so when the best of the k already beats that bound the
    answer is exact, and the few rows where it does not are solved by brute
    force. Below ``brute_limit`` obstacles plain broadcasting is faster.

    Parameters
    ----------
    centres : (m, 2) obstacle centres [m].
    radii : (m,) obstacle radii [m].
    k : candidates per query point.
    brute_limit : use broadcasting up to this many obstacles.
    """

    def __init__(self, centres: np.ndarray, radii: np.ndarray, k: int = 4,
                 brute_limit: int = 24) -> None:
        self.centres = np.asarray(centres, dtype=float).reshape(-1, 2)
        self.radii = np.asarray(radii, dtype=float)
        self._k = min(k, len(self.radii))
        self._tree = cKDTree(self.centres) if len(self.radii) > brute_limit else None
        self._rmax = float(self.radii.max()) if len(self.radii) else 0.0

    def _brute(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        d = self.centres[None, :, :] - xy[:, None, :]
        gaps = np.hypot(d[..., 0], d[..., 1]) - self.radii
        j = np.argmin(gaps, axis=1)
        return gaps[np.arange(len(xy)), j], j

    def nearest(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Smallest centre distance minus radius (p,) [m] and its obstacle index (p,)."""
        if self._tree is None:
            return self._brute(xy)
        kth, idx = self._tree.query(xy, k=self._k)
        kth = kth.reshape(len(xy), -1)[:, -1]
        idx = idx.reshape(len(xy), -1)
        # Same arithmetic as the brute-force path (hypot), so both agree bit for bit.
        delta = self.centres[idx] - xy[:, None, :]
        gaps = np.hypot(delta[..., 0], delta[..., 1]) - self.radii[idx]
        c = np.argmin(gaps, axis=1)
        rows = np.arange(len(xy))
        best, j = gaps[rows, c], idx[rows, c]
        unsure = np.flatnonzero(best > kth - self._rmax - 1e-12)
        if unsure.size:
            best[unsure], j[unsure] = self._brute(xy[unsure])
        return best, j

    def blocked(self, xy: np.ndarray, clearance: np.ndarray) -> np.ndarray:
        """True where a point (p, 2) lies within clearance (p,) of an obstacle surface."""
        if len(self.radii) == 0:
            return np.zeros(len(xy), dtype=bool)
        gap, _ = self.nearest(xy)
        return gap < clearance
