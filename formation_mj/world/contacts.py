"""Contact samples and contact events between robots and obstacles.

Entities are indexed robots first (0..n-1, the ``bumper`` footprints), then
obstacles (n..n+m-1), as in :attr:`formation_mj.world.geometry.FleetGeometry.entity_names`.

Two sources of samples, one format (:class:`ContactSamples`):

* MuJoCo plant (``geometric=False``): at every physics step the contacts in
  ``data.contact`` are classified with the geom-to-entity map of
  :class:`formation_mj.world.scene.FleetIndex` (:func:`classify_contacts`). Pairs
  with a non-entity side (wheel-floor) are dropped. MuJoCo also reports
  contacts inside the geoms' margin with ``dist >= 0``; only ``dist < 0``
  (penetration) counts as contact, and ``depth = -dist``. The sample time is
  the time of the state at which MuJoCo detected the contact (the state
  *before* the ``mj_step`` that produced it).
* Kinematic plant (``geometric=True``): no physics, so the footprint circles
  are overlapped geometrically after every control step
  (:class:`GeometricOverlaps`); depth = overlap of the two circles on the
  line of centres, point = middle of that overlap.

:func:`merge_events` merges samples into events per pair. This module does
not import mujoco.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

_GAP_RTOL = 1e-6
"""Relative slack on ``gap`` in :func:`merge_events`: sample times are
multiples of a step computed in floating point, so consecutive samples are
``gap`` apart only to rounding."""


@dataclass(frozen=True)
class ContactSamples:
    """Contact samples between entity pairs.

    Attributes
    ----------
    t : ndarray, shape (k,)
        Sample time since the start of the run [s].
    pair : ndarray of int, shape (k, 2)
        Entity indices (a, b), a < b (robots before obstacles).
    depth : ndarray, shape (k,)
        Penetration depth [m], > 0.
    point : ndarray, shape (k, 3)
        Contact point in world coordinates [m].
    geometric : bool
        True for geometric footprint overlaps (kinematic plant), False for
        MuJoCo contacts.
    """

    t: np.ndarray
    pair: np.ndarray
    depth: np.ndarray
    point: np.ndarray
    geometric: bool = False

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @classmethod
    def empty(cls, geometric: bool = False) -> ContactSamples:
        """No samples."""
        return cls(
            t=np.zeros(0),
            pair=np.zeros((0, 2), dtype=np.intp),
            depth=np.zeros(0),
            point=np.zeros((0, 3)),
            geometric=geometric,
        )

    @classmethod
    def concatenate(
        cls, parts: Sequence[ContactSamples], geometric: bool | None = None
    ) -> ContactSamples:
        """Join samples in the order given.

        Parameters
        ----------
        parts : sequence of ContactSamples
            All with the same ``geometric`` flag.
        geometric : bool, optional
            Flag of the result when ``parts`` is empty (default False);
            must agree with the parts otherwise.

        Raises
        ------
        ValueError
            If the parts mix geometric and physics samples.
        """
        flags = {p.geometric for p in parts}
        if geometric is not None:
            flags.add(geometric)
        if len(flags) > 1:
            raise ValueError("cannot concatenate geometric and MuJoCo contact samples")
        flag = flags.pop() if flags else False
        parts = [p for p in parts if len(p)]
        if not parts:
            return cls.empty(flag)
        if len(parts) == 1:
            return parts[0]
        return cls(
            t=np.concatenate([p.t for p in parts]),
            pair=np.concatenate([p.pair for p in parts]),
            depth=np.concatenate([p.depth for p in parts]),
            point=np.concatenate([p.point for p in parts]),
            geometric=flag,
        )


def concat_samples(
    parts: Sequence[ContactSamples], geometric: bool | None = None
) -> ContactSamples:
    """Join samples in order; :meth:`ContactSamples.concatenate` as a function."""
    return ContactSamples.concatenate(parts, geometric)


class ContactCollector:
    """Accumulate samples cheaply: small arrays in lists, joined on :meth:`take`.

    Parameters
    ----------
    geometric : bool
        Flag of the samples collected.
    """

    def __init__(self, geometric: bool) -> None:
        self.geometric = geometric
        self._t: list[np.ndarray] = []
        self._pair: list[np.ndarray] = []
        self._depth: list[np.ndarray] = []
        self._point: list[np.ndarray] = []
        # What take() returns while nothing was added (most control periods).
        self._none = ContactSamples.empty(geometric)
        for arr in (self._none.t, self._none.pair, self._none.depth, self._none.point):
            arr.flags.writeable = False

    def add(self, t: float, pair: np.ndarray, depth: np.ndarray, point: np.ndarray) -> None:
        """Add the samples (k of them) seen at time ``t`` [s]."""
        self._t.append(np.full(depth.shape[0], t))
        self._pair.append(pair)
        self._depth.append(depth)
        self._point.append(point)

    def take(self) -> ContactSamples:
        """Return everything added since the last call, and clear."""
        if not self._t:
            return self._none
        out = ContactSamples(
            t=np.concatenate(self._t),
            pair=np.concatenate(self._pair).astype(np.intp, copy=False),
            depth=np.concatenate(self._depth),
            point=np.concatenate(self._point),
            geometric=self.geometric,
        )
        self._t, self._pair, self._depth, self._point = [], [], [], []
        return out


def classify_contacts(
    geom: np.ndarray, dist: np.ndarray, pos: np.ndarray, geom_entity: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Keep the penetrating contacts between two entities.

    Parameters
    ----------
    geom : ndarray of int, shape (k, 2)
        Geom ids of each contact (``data.contact.geom``).
    dist : ndarray, shape (k,)
        Signed distance [m] (``data.contact.dist``); < 0 is penetration.
    pos : ndarray, shape (k, 3)
        Contact position [m] (``data.contact.pos``).
    geom_entity : ndarray of int, shape (ngeom,)
        Entity of each geom, -1 for non-entities (floor, wheels, visuals).

    Returns
    -------
    (pair, depth, point) or None
        ``pair`` (j, 2) sorted entity indices, ``depth`` (j,) = -dist [m],
        ``point`` (j, 3) [m], copies; None when no contact qualifies.
    """
    ent = geom_entity[geom]
    keep = (ent >= 0).all(axis=1) & (dist < 0.0)
    if not keep.any():
        return None
    pair = np.sort(ent[keep], axis=1)
    return pair, -dist[keep], pos[keep]


class GeometricOverlaps:
    """Footprint overlaps of robots with robots and obstacles, in the plane.

    Parameters
    ----------
    footprint_radius : ndarray, shape (n,)
        Robot footprint radii [m].
    obstacle_centers : ndarray, shape (m, 2)
        Obstacle centres [m].
    obstacle_radii : ndarray, shape (m,)
        Obstacle radii [m].
    height : float, optional
        z of the reported contact points [m] (the plane model has none);
        default 0.
    """

    def __init__(
        self,
        footprint_radius: np.ndarray,
        obstacle_centers: np.ndarray,
        obstacle_radii: np.ndarray,
        height: float = 0.0,
    ) -> None:
        n = footprint_radius.shape[0]
        m = obstacle_radii.shape[0]
        self._n = n
        self._centers = np.zeros((n + m, 2))
        self._centers[n:] = obstacle_centers
        self._radii = np.concatenate([footprint_radius, obstacle_radii]).astype(float)
        ia, ib = np.triu_indices(n, 1)
        ra, ob = np.meshgrid(np.arange(n), np.arange(n, n + m), indexing="ij")
        self._a = np.concatenate([ia, ra.ravel()]).astype(np.intp)
        self._b = np.concatenate([ib, ob.ravel()]).astype(np.intp)
        self._rsum = self._radii[self._a] + self._radii[self._b]
        self._height = float(height)

    def __call__(self, robot_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """Overlaps for robot centres ``robot_xy`` (n, 2) [m].

        Returns
        -------
        (pair, depth, point) or None
            ``pair`` (j, 2) entity indices a < b; ``depth`` (j,) = sum of
            radii - centre distance [m] > 0; ``point`` (j, 3) [m], the middle
            of the overlap on the line of centres at z = ``height``. None
            when nothing overlaps.
        """
        c = self._centers
        c[: self._n] = robot_xy
        diff = c[self._b] - c[self._a]
        dist = np.hypot(diff[:, 0], diff[:, 1])
        depth = self._rsum - dist
        hit = depth > 0.0
        if not hit.any():
            return None
        a, b, diff, dist, depth = self._a[hit], self._b[hit], diff[hit], dist[hit], depth[hit]
        u = diff / np.where(dist > 0.0, dist, 1.0)[:, None]
        u[dist == 0.0] = (1.0, 0.0)  # coincident centres: any direction will do
        near_a = c[a] + self._radii[a, None] * u
        near_b = c[b] - self._radii[b, None] * u
        point = np.empty((a.shape[0], 3))
        point[:, :2] = 0.5 * (near_a + near_b)
        point[:, 2] = self._height
        return np.stack([a, b], axis=1), depth, point


def merge_events(samples: ContactSamples, entity_names: Sequence[str], gap: float) -> list[dict]:
    """Merge contact samples into contact events per entity pair.

    A new event of a pair starts when that pair has had no sample for more
    than ``gap`` seconds (with a relative slack of 1e-6 for rounding).

    Parameters
    ----------
    samples : ContactSamples
        Samples of a run, any order.
    entity_names : sequence of str
        Names by entity index (robots, then obstacles).
    gap : float
        Largest time between two samples of one event [s]: the physics
        timestep for the MuJoCo plant, the control period for the
        kinematic plant.

    Returns
    -------
    list of dict
        One dict per event, sorted by ``t_start`` then names, with keys
        ``a``, ``b`` (entity names, a before b in entity order, so robots
        before obstacles), ``t_start``, ``t_end`` [s], ``max_penetration_m``
        [m], ``point`` ([x, y, z] [m] of the deepest sample), ``geometric``.
    """
    if gap < 0:
        raise ValueError(f"gap must be >= 0, got {gap}")
    k = len(samples)
    if k == 0:
        return []
    names = tuple(entity_names)
    a, b, t = samples.pair[:, 0], samples.pair[:, 1], samples.t
    order = np.lexsort((t, b, a))
    a, b, t = a[order], b[order], t[order]
    depth, point = samples.depth[order], samples.point[order]
    new = np.ones(k, dtype=bool)
    new[1:] = (a[1:] != a[:-1]) | (b[1:] != b[:-1]) | (np.diff(t) > gap * (1.0 + _GAP_RTOL))
    starts = np.flatnonzero(new)
    ends = np.append(starts[1:], k)
    events = []
    for s, e in zip(starts, ends, strict=True):
        deepest = s + int(np.argmax(depth[s:e]))
        events.append(
            {
                "a": names[a[s]],
                "b": names[b[s]],
                "t_start": float(t[s]),
                "t_end": float(t[e - 1]),
                "max_penetration_m": float(depth[deepest]),
                "point": [float(v) for v in point[deepest]],
                "geometric": bool(samples.geometric),
            }
        )
    events.sort(key=lambda ev: (ev["t_start"], ev["a"], ev["b"]))
    return events
