"""A planar range scanner on every robot, and the OAC's nearest obstacle from its scan.

**The scan.** R rays per robot at θ_j = −π + 2πj/R from its heading, from its
``lidar`` site (on the yaw axis, 0.135 m above the floor: above the wheels,
through every bumper and obstacle). Everything that plane cuts in this world
is an upright cylinder — the obstacles and the other robots' bumpers — so
:class:`Scanner` intersects the rays with those circles exactly, in numba,
from the true poses (the robot's own bumper is skipped, as a real scanner's
mount hides it). It is the scan MuJoCo's ``mj_multiRay`` gives on the
compiled scene, to 1e-13 m (:class:`MultiRayScanner`, the reference
``tests/test_sensing_lidar.py`` holds it against), and works on the ideal
plant too. It costs far less (``formation-mj bench --lidar``, 2-core VM,
180 rays, µs per control period): 8 against 146 for ``mj_multiRay`` at
N = 3, 313 against 63 524 at N = 100; MuJoCo ``rangefinder`` sensors cost
2.0-5.4× the ``mj_multiRay`` scan, because MuJoCo evaluates sensors at every
physics step (docs/sensing.md).

Noise: each range gets N(0, std²), clipped to [0, range]; a ray returns
nothing (``nan``) with probability ``dropout``; no return within the range is
``inf``. Draws from the run's scanner stream.

**Attribution** (:func:`nearest_obstacle_return`). A real scanner does not
label its returns. A return is taken to be robot k's when its world point
(placed with the scanning robot's own pose as it knows it) lies within k's
footprint plus ``margin`` of k's position as the scanning robot knows it (the
neighbours' shared states); every other return is an obstacle's. The nearest
obstacle return gives the OAC its gap (range minus the own footprint, as
eq. (6)) and bearing (the ray's angle from the heading, quantised to 2π/R).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from formation_mj.world.geometry import FleetGeometry, wrap1


def ray_angles(n_rays: int) -> np.ndarray:
    """Body-frame ray angles (R,) [rad]: −π + 2πj/R."""
    return -np.pi + 2.0 * np.pi * np.arange(n_rays) / n_rays


@njit(cache=True)
def scan_circles(ox: np.ndarray, oy: np.ndarray, heading: np.ndarray, cx: np.ndarray,
                 cy: np.ndarray, cr: np.ndarray, owner: np.ndarray, n_rays: int,
                 max_range: float, ranges: np.ndarray, labels: np.ndarray) -> None:
    """Exact ray-circle ranges (N, R) [m] of every robot's scan, ``inf`` without a hit.

    Robot i scans from (ox, oy)[i] with heading[i]; circles (cx, cy, cr) [m],
    ``owner[c]`` the robot circle c belongs to (-1 an obstacle; a robot's own
    circle is skipped); ``labels`` (N, R) gets the index of the circle hit (-1).
    """
    step = 2.0 * np.pi / n_rays
    cos_t = np.cos(-np.pi + step * np.arange(n_rays))
    sin_t = np.sin(-np.pi + step * np.arange(n_rays))
    for i in range(ox.shape[0]):
        ranges[i, :] = np.inf
        labels[i, :] = -1
        for c in range(cx.shape[0]):
            if owner[c] == i:
                continue
            dx, dy = cx[c] - ox[i], cy[c] - oy[i]
            d2 = dx * dx + dy * dy
            rad = cr[c]
            reach = max_range + rad
            if d2 >= reach * reach or d2 <= rad * rad:
                continue  # out of range, or the origin inside the circle
            d = np.sqrt(d2)
            beta = np.arctan2(dy, dx) - heading[i]
            alpha = np.arcsin(rad / d)
            lo = int(np.ceil((beta - alpha + np.pi) / step))
            hi = int(np.floor((beta + alpha + np.pi) / step))
            cb, sb = np.cos(beta), np.sin(beta)
            for jj in range(lo, hi + 1):
                j = jj % n_rays
                cd = cos_t[j] * cb + sin_t[j] * sb  # cos(θ_j − β)
                sd = sin_t[j] * cb - cos_t[j] * sb  # sin(θ_j − β)
                disc = rad * rad - d2 * sd * sd
                if disc < 0.0:
                    continue
                t = d * cd - np.sqrt(disc)
                if 0.0 < t <= max_range and t < ranges[i, j]:
                    ranges[i, j] = t
                    labels[i, j] = c


@njit(cache=True)
def corrupt(ranges: np.ndarray, noise: np.ndarray, lost: np.ndarray, std: float,
            max_range: float) -> None:
    """Range noise ``std · noise`` clipped to [0, max_range], and dropouts (``nan``), in place."""
    for i in range(ranges.shape[0]):
        for j in range(ranges.shape[1]):
            r = ranges[i, j]
            if not np.isfinite(r):
                continue
            if lost[i, j]:
                ranges[i, j] = np.nan
                continue
            ranges[i, j] = min(max(r + std * noise[i, j], 0.0), max_range)


@njit(cache=True)
def nearest_obstacle_return(ranges: np.ndarray, angles: np.ndarray, own: np.ndarray,
                            shared: np.ndarray, footprint: np.ndarray, margin: float,
                            max_range: float, gap: np.ndarray, bearing: np.ndarray) -> None:
    """Gap [m] and bearing [rad] of the nearest return attributed to an obstacle, per robot.

    ``own`` (N, 3): each robot's pose as it knows it (places its returns);
    ``shared`` (N, 3): the neighbours' poses as the robots know them (a return
    within footprint[k] + ``margin`` of shared[k], k ≠ i, is robot k's). No
    obstacle return: gap ``inf``, bearing 0. See the module docstring.
    """
    n = own.shape[0]
    n_rays = angles.size
    step = 2.0 * np.pi / n_rays
    fp_max = footprint.max()
    robot_ret = np.zeros(n_rays, np.bool_)
    cos_a, sin_a = np.cos(angles), np.sin(angles)
    for i in range(n):
        robot_ret[:] = False
        ci, si = np.cos(own[i, 2]), np.sin(own[i, 2])
        reach = max_range + fp_max + margin
        for k in range(n):
            if k == i:
                continue
            dx, dy = shared[k, 0] - own[i, 0], shared[k, 1] - own[i, 1]
            d = np.hypot(dx, dy)
            rk = footprint[k] + margin
            if d >= reach:
                continue
            if d <= rk:  # inside robot k's circle: any ray may cross it
                lo, hi = 0, n_rays - 1
            else:  # the rays of its angular interval
                beta = np.arctan2(dy, dx) - own[i, 2]
                alpha = np.arcsin(rk / d)
                lo = int(np.floor((beta - alpha + np.pi) / step))
                hi = min(int(np.ceil((beta + alpha + np.pi) / step)), lo + n_rays - 1)
            for jj in range(lo, hi + 1):
                j = jj % n_rays
                r = ranges[i, j]
                if robot_ret[j] or not r < max_range:
                    continue
                px = own[i, 0] + r * (ci * cos_a[j] - si * sin_a[j])
                py = own[i, 1] + r * (si * cos_a[j] + ci * sin_a[j])
                if np.hypot(shared[k, 0] - px, shared[k, 1] - py) - footprint[k] < margin:
                    robot_ret[j] = True
        best, best_j = np.inf, -1
        for j in range(n_rays):
            r = ranges[i, j]
            if r < best and r < max_range and not robot_ret[j]:  # skips nan and inf
                best, best_j = r, j
        if best_j < 0:
            gap[i], bearing[i] = np.inf, 0.0
        else:
            gap[i] = ranges[i, best_j] - footprint[i]
            bearing[i] = wrap1(angles[best_j])


class Scanner:
    """Every robot's scan from the true poses (module docstring).

    Parameters
    ----------
    geometry : bumper radii and obstacles from the compiled model.
    rays, max_range, std, dropout : ``[sensing.lidar]`` (m, probability).
    """

    def __init__(self, geometry: FleetGeometry, rays: int, max_range: float,
                 std: float = 0.0, dropout: float = 0.0) -> None:
        if rays < 1 or not max_range > 0.0 or std < 0.0 or not 0.0 <= dropout <= 1.0:
            raise ValueError("rays >= 1, max_range > 0, std >= 0, dropout in [0, 1]")
        n = geometry.n_robots
        self.n_rays, self.max_range = int(rays), float(max_range)
        self.std, self.dropout = float(std), float(dropout)
        self.angles = ray_angles(self.n_rays)
        m = len(geometry.obstacle_radii)
        self._cr = np.concatenate([geometry.footprint_radius, geometry.obstacle_radii])
        self._owner = np.concatenate([np.arange(n), np.full(m, -1)]).astype(np.int64)
        self._ox = np.ascontiguousarray(geometry.obstacle_centers[:, 0], dtype=float)
        self._oy = np.ascontiguousarray(geometry.obstacle_centers[:, 1], dtype=float)
        self.ranges = np.empty((n, self.n_rays))
        #: The circle each ray hit in the last scan: robot index, n + obstacle index, -1.
        self.labels = np.empty((n, self.n_rays), dtype=np.int64)

    def scan(self, truth: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """Ranges (N, R) [m] from the true poses (N, 3) (``inf`` none, ``nan`` dropout)."""
        x = np.ascontiguousarray(truth[:, 0])
        y = np.ascontiguousarray(truth[:, 1])
        scan_circles(x, y, np.ascontiguousarray(truth[:, 2]), np.concatenate([x, self._ox]),
                     np.concatenate([y, self._oy]), self._cr, self._owner, self.n_rays,
                     self.max_range, self.ranges, self.labels)
        if self.std > 0.0 or self.dropout > 0.0:
            if rng is None:
                raise ValueError("a Generator is needed for range noise or dropout")
            shape = self.ranges.shape
            noise = rng.standard_normal(shape) if self.std > 0.0 else np.zeros(shape)
            lost = (rng.random(shape) < self.dropout if self.dropout > 0.0
                    else np.zeros(shape, dtype=np.bool_))
            corrupt(self.ranges, noise, lost, self.std, self.max_range)
        return self.ranges


class MultiRayScanner:
    """The same scan with MuJoCo's ``mj_multiRay`` on a compiled scene (the reference).

    One ``mj_multiRay`` per robot from its ``lidar`` site, its own ``base``
    body excluded, geom groups 0 and 3 (the collision geoms: obstacles in
    group 0, bumpers in 3; the visual group 2 ignored). Used by the tests to
    hold :class:`Scanner` against MuJoCo's own ray casting.
    """

    def __init__(self, model, robot_names, n_rays: int, max_range: float) -> None:
        import mujoco

        from formation_mj.world.diffdrive import BASE, LIDAR_SITE, scoped

        self._mujoco = mujoco
        self.model = model
        self.n_rays, self.max_range = int(n_rays), float(max_range)
        self.angles = ray_angles(self.n_rays)
        self._sites = [model.site(scoped(r, LIDAR_SITE)).id for r in robot_names]
        self._bodies = [model.body(scoped(r, BASE)).id for r in robot_names]
        self._groups = np.array([1, 0, 0, 1, 0, 0], dtype=np.uint8)

    def scan(self, data) -> np.ndarray:
        mj = self._mujoco
        mj.mj_kinematics(self.model, data)
        n = len(self._sites)
        out = np.full((n, self.n_rays), np.inf)
        geomid = np.empty(self.n_rays, dtype=np.int32)
        dist = np.empty(self.n_rays)
        for i, (site, body) in enumerate(zip(self._sites, self._bodies, strict=True)):
            mat = data.site_xmat[site].reshape(3, 3)
            heading = np.arctan2(mat[1, 0], mat[0, 0])
            a = heading + self.angles
            vec = np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], axis=1).reshape(-1)
            mj.mj_multiRay(self.model, data, data.site_xpos[site], vec, self._groups, 1, body,
                           geomid, dist, None, self.n_rays, self.max_range)
            hit = (geomid >= 0) & (dist >= 0) & (dist <= self.max_range)
            out[i, hit] = dist[hit]
        return out
