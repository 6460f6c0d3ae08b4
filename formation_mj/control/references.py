"""Followers' desired trajectories from the realised leader path (eq. 2).

Follower i is given (p_i, q_i): p_i the arc length behind the leader along
the path the *real* leader drove, q_i the signed normal offset (+ = right of
the leader's heading). With s the leader's driven arc length and t_f the
instant where s(t) - s(t_f) = p_i:

    x_Fi*(t) = x_L(t_f) + q_i sin φ_L(t_f)
    y_Fi*(t) = y_L(t_f) - q_i cos φ_L(t_f)                         (eq. 2)
    φ_Fi*(t) = φ_L(t_f)

**Choices**: the stored path is interpolated in s, not in t (a stopped leader
does not make t_f jump); before the leader has driven p_i the path is
extended backwards as a straight line along its initial heading; the
desired velocity v_Fi* is the backward difference of (x_Fi*, y_Fi*) over one
control period.

**Sampling.** ``"distance"`` (the default, the paper's reading): a new
sample whenever the measured leader pose is ``min_step`` (1 µm) from the
last one, s growing by that distance. With measurement jitter this rectifies
the jitter: s grows by Σ|Δp̂| (7 mm per step at 5 mm of noise, where the
leader drives 3.5 mm), so a slot p behind in arc length sits much closer to
the leader. ``"progress"``: samples are taken against a progress signal
π_k = π_{k−1} + (p̂_k − p̂_{k−1})·(cos φ̄_k, sin φ̄_k), φ̄_k the mid heading
φ̂_{k−1} + wrap(φ̂_k − φ̂_{k−1})/2; a sample is stored when π exceeds its
value at the last stored sample by ``min_step``, s growing by that excess,
else only the last heading is updated. π telescopes: a position error
enters it as e_k·d − e_0·d, bounded, not accumulated, and a displacement
that comes back adds nothing. For a differential drive without side slip the
displacement over a period is the chord of an arc along the mid heading, so
noiseless, π advances by |Δp| and the path is the same (to rounding).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from formation_mj.world.geometry import wrap1


@njit(cache=True)
def path_append(s: np.ndarray, xy: np.ndarray, phi: np.ndarray, count: np.ndarray,
                x: float, y: float, heading: float, min_step: float) -> None:
    """Add a leader pose (x, y [m], φ [rad]) to the stored path (see :class:`LeaderPath`).

    ``count[0]`` samples are stored; a pose within ``min_step`` [m] of the
    last sample only updates its heading (turning in place).
    """
    i = count[0] - 1
    _store(s, xy, phi, count, x, y, heading, np.hypot(x - xy[i, 0], y - xy[i, 1]), min_step)


@njit(cache=True, inline="always")
def _store(s: np.ndarray, xy: np.ndarray, phi: np.ndarray, count: np.ndarray, x: float,
           y: float, heading: float, advance: float, min_step: float) -> bool:
    """Store (x, y, φ) as the next sample, ``advance`` [m] further along, if that is at
    least ``min_step``; else only turn the last sample's heading (unwrapped). Returns
    whether a sample was stored."""
    i = count[0] - 1
    turned = phi[i] + wrap1(heading - phi[i])
    if advance < min_step:
        phi[i] = turned
        return False
    if count[0] >= s.size:
        raise RuntimeError("LeaderPath capacity exceeded")
    j = i + 1
    s[j] = s[i] + advance
    xy[j, 0], xy[j, 1] = x, y
    phi[j] = turned
    count[0] = j + 1
    return True


@njit(cache=True)
def path_sample_one(s: np.ndarray, xy: np.ndarray, phi: np.ndarray, n: int, heading0_x: float,
                    heading0_y: float, at: float) -> tuple[float, float, float]:
    """Position x, y [m] and heading [rad] of the stored path at arc length ``at`` [m].

    Linear interpolation between samples exactly as ``np.interp`` does it;
    before s = 0 the straight extension along the initial heading.
    """
    if at < 0.0:
        return xy[0, 0] + at * heading0_x, xy[0, 1] + at * heading0_y, phi[0]
    if n == 1 or at <= s[0]:
        return xy[0, 0], xy[0, 1], phi[0]
    last = n - 1
    if at >= s[last]:
        return xy[last, 0], xy[last, 1], phi[last]
    j = np.searchsorted(s[:n], at, side="right") - 1  # s[j] <= at < s[j + 1]
    if s[j] == at:
        return xy[j, 0], xy[j, 1], phi[j]
    ds = s[j + 1] - s[j]
    dx = at - s[j]
    return ((xy[j + 1, 0] - xy[j, 0]) / ds * dx + xy[j, 0],
            (xy[j + 1, 1] - xy[j, 1]) / ds * dx + xy[j, 1],
            (phi[j + 1] - phi[j]) / ds * dx + phi[j])


@njit(cache=True)
def slot_pose_one(s: np.ndarray, xy: np.ndarray, phi: np.ndarray, n: int, heading0_x: float,
                  heading0_y: float, s_now: float, p: float,
                  q: float) -> tuple[float, float, float]:
    """Eq. (2) for one slot (p, q) [m]: desired x, y [m] and heading [rad]."""
    x, y, h = path_sample_one(s, xy, phi, n, heading0_x, heading0_y, s_now - p)
    return x + q * np.sin(h), y - q * np.cos(h), h


@njit(cache=True)
def _slots(s: np.ndarray, xy: np.ndarray, phi: np.ndarray, n: int, heading0_x: float,
           heading0_y: float, s_now: float, p: np.ndarray, q: np.ndarray,
           out_xy: np.ndarray, out_phi: np.ndarray) -> None:
    for i in range(p.size):
        out_xy[i, 0], out_xy[i, 1], out_phi[i] = slot_pose_one(
            s, xy, phi, n, heading0_x, heading0_y, s_now, p[i], q[i])


class PathState(NamedTuple):
    """The arrays of a :class:`LeaderPath`, as the compiled steps take them.

    Attributes
    ----------
    s : (capacity,) arc length of each sample [m], strictly increasing.
    xy : (capacity, 2) sample positions [m].
    phi : (capacity,) unwrapped headings [rad].
    count : (1,) samples stored.
    heading0 : (2,) unit vector of the initial heading (the backward extension).
    min_step : smallest displacement stored as a new sample [m].
    progress : (6,) [progress sampling 0/1, π [m], π at the last stored
        sample [m], the last pose x, y [m], φ [rad]] (:func:`path_append_progress`).
    """

    s: np.ndarray
    xy: np.ndarray
    phi: np.ndarray
    count: np.ndarray
    heading0: np.ndarray
    min_step: float
    progress: np.ndarray


#: Realised-path sampling of eq. (2) (module docstring).
SAMPLINGS: tuple[str, ...] = ("distance", "progress")


@njit(cache=True)
def path_append_progress(s: np.ndarray, xy: np.ndarray, phi: np.ndarray, count: np.ndarray,
                         x: float, y: float, heading: float, min_step: float,
                         progress: np.ndarray) -> None:
    """Add a leader pose sampled against the progress signal π (module docstring).

    ``progress`` (6,) = [1, π, π at the last stored sample, last x, last y,
    last φ], updated in place.
    """
    mid = progress[5] + 0.5 * wrap1(heading - progress[5])
    progress[1] += (x - progress[3]) * np.cos(mid) + (y - progress[4]) * np.sin(mid)
    progress[3], progress[4], progress[5] = x, y, heading
    if _store(s, xy, phi, count, x, y, heading, progress[1] - progress[2], min_step):
        progress[2] = progress[1]


@njit(cache=True)
def path_append_state(path: PathState, x: float, y: float, heading: float) -> None:
    """:func:`path_append` (or :func:`path_append_progress`) on a :class:`PathState`."""
    if path.progress[0] == 1.0:
        path_append_progress(path.s, path.xy, path.phi, path.count, x, y, heading,
                             path.min_step, path.progress)
    else:
        path_append(path.s, path.xy, path.phi, path.count, x, y, heading, path.min_step)


@njit(cache=True)
def slot_pose_state(path: PathState, s_now: float, p: float,
                    q: float) -> tuple[float, float, float]:
    """:func:`slot_pose_one` (eq. 2) on a :class:`PathState`."""
    return slot_pose_one(path.s, path.xy, path.phi, path.count[0], path.heading0[0],
                         path.heading0[1], s_now, p, q)


@njit(cache=True)
def formation_slots(start: np.ndarray, leader: np.ndarray, p: np.ndarray, q: np.ndarray,
                    min_step: float, out_x: np.ndarray, out_y: np.ndarray) -> None:
    """The formation-shape slots (p, q) of eq. (2) at every step of a recorded run.

    The leader's path is rebuilt from its start pose ``start`` (3,) and its
    recorded poses ``leader`` (steps, 3) x, y [m], φ [rad], appended one step
    at a time as a controller builds it; row k of ``out_x``, ``out_y``
    (steps, followers + 1) [m] is written with each follower's slot after
    step k's pose (column 0: the leader's own position).
    """
    steps = leader.shape[0]
    cap = steps + 2
    s, xy, phi = np.empty(cap), np.empty((cap, 2)), np.empty(cap)
    s[0], xy[0, 0], xy[0, 1], phi[0] = 0.0, start[0], start[1], start[2]
    count = np.ones(1, np.int64)
    h0x, h0y = np.cos(start[2]), np.sin(start[2])
    for k in range(steps):
        path_append(s, xy, phi, count, leader[k, 0], leader[k, 1], leader[k, 2], min_step)
        s_now = s[count[0] - 1]
        out_x[k, 0], out_y[k, 0] = leader[k, 0], leader[k, 1]
        for i in range(p.size):
            x, y, _ = slot_pose_one(s, xy, phi, count[0], h0x, h0y, s_now, p[i], q[i])
            out_x[k, i + 1], out_y[k, i + 1] = x, y


class LeaderPath:
    """The realised leader path, stored against arc length.

    Preallocated for ``capacity`` samples; a sample is appended only when the
    leader has moved (so ``s`` stays strictly increasing), the heading is
    stored unwrapped so it interpolates continuously. The arrays are public
    so the compiled control step (:mod:`formation_mj.control.cosic2013.step`) appends
    and samples them with :func:`path_append` and :func:`slot_pose_one`.

    Parameters
    ----------
    start : (3,) leader start pose x [m], y [m], φ [rad].
    capacity : maximum number of samples (control steps + 1).
    min_step : smallest displacement stored as a new sample [m].
    sampling : ``"distance"`` or ``"progress"`` (module docstring).
    """

    def __init__(self, start: np.ndarray, capacity: int, min_step: float = 1e-6,
                 sampling: str = "distance") -> None:
        if sampling not in SAMPLINGS:
            raise ValueError(f"unknown sampling {sampling!r} (expected one of {SAMPLINGS})")
        self.s = np.empty(capacity + 1)
        self.xy = np.empty((capacity + 1, 2))
        self.phi = np.empty(capacity + 1)
        self.s[0] = 0.0
        self.xy[0] = start[:2]
        self.phi[0] = start[2]
        self.count = np.ones(1, dtype=np.int64)
        self.min_step = float(min_step)
        self.heading0 = np.array([np.cos(start[2]), np.sin(start[2])])
        self.progress = np.array([float(sampling == "progress"), 0.0, 0.0,
                                  start[0], start[1], start[2]], dtype=float)

    @property
    def state(self) -> PathState:
        """The live arrays, for the compiled steps."""
        return PathState(self.s, self.xy, self.phi, self.count, self.heading0, self.min_step,
                         self.progress)

    @property
    def length(self) -> float:
        """Driven arc length s [m]."""
        return float(self.s[self.count[0] - 1])

    @property
    def pose(self) -> np.ndarray:
        """Last stored pose (x, y, φ unwrapped)."""
        i = self.count[0] - 1
        return np.array([self.xy[i, 0], self.xy[i, 1], self.phi[i]])

    def append(self, pose: np.ndarray) -> None:
        """Add the leader's pose (3,) if it moved (progressed) by at least ``min_step``."""
        path_append_state(self.state, float(pose[0]), float(pose[1]), float(pose[2]))

    def sample(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Position (k, 2) [m] and heading (k,) [rad] at arc lengths ``s`` (k,) [m]."""
        s = np.asarray(s, dtype=float)
        shape = s.shape
        flat = s.reshape(-1)
        xy, phi = np.empty((flat.size, 2)), np.empty(flat.size)
        _slots(self.s, self.xy, self.phi, int(self.count[0]), self.heading0[0],
               self.heading0[1], 0.0, -flat, np.zeros(flat.size), xy, phi)
        return xy.reshape(*shape, 2), phi.reshape(shape)


def slot_poses(path: LeaderPath, p: np.ndarray, q: np.ndarray,
               s: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (2): desired positions (k, 2) [m] and headings (k,) [rad] of slots (p, q).

    ``s`` is the leader's arc length to measure p back from (default: now).
    """
    s_now = path.length if s is None else float(s)
    p = np.ascontiguousarray(p, dtype=float)
    q = np.ascontiguousarray(np.broadcast_to(np.asarray(q, dtype=float), p.shape))
    xy, phi = np.empty((p.size, 2)), np.empty(p.size)
    _slots(path.s, path.xy, path.phi, int(path.count[0]), path.heading0[0],
           path.heading0[1], s_now, p, q, xy, phi)
    return xy, phi
