"""Fleet geometry and limits as plain arrays: what the controllers may know.

Everything here is *read from the compiled MJCF model* by
:func:`formation_mj.scene.fleet_geometry` (one source of truth); this module
only holds the values and never imports mujoco, so the controllers can use it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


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
