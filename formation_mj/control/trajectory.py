"""The leader's reference trajectory: a speed profile along the planned path.

:class:`Trajectory` is a trapezoidal (or, for short paths, triangular)
speed profile along a :class:`~formation_mj.control.path.Path`, at rest at
both ends, with closed-form s(t); :func:`plan_leader_trajectory` plans the
path (:func:`formation_mj.control.planner.plan_path`, or the waypoints) and
times it in one call. Times in seconds, lengths in metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from formation_mj.control.path import (
    DEFAULT_DS,
    DEFAULT_TOL,
    FloatArray,
    Path,
    PlanningError,
    _as_circles,
    _as_point,
    _check_free,
)
from formation_mj.control.planner import plan_path

__all__ = ("Trajectory", "plan_leader_trajectory")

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
