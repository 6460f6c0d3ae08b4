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
"""

from __future__ import annotations

import numpy as np

from formation_mj.geometry import wrap_angle as wrap


class LeaderPath:
    """The realised leader path, stored against arc length.

    Preallocated for ``capacity`` samples; a sample is appended only when the
    leader has moved (so ``s`` stays strictly increasing), the heading is
    stored unwrapped so it interpolates continuously.

    Parameters
    ----------
    start : (3,) leader start pose x [m], y [m], φ [rad].
    capacity : maximum number of samples (control steps + 1).
    min_step : smallest displacement stored as a new sample [m].
    """

    def __init__(self, start: np.ndarray, capacity: int, min_step: float = 1e-6) -> None:
        self._s = np.empty(capacity + 1)
        self._xy = np.empty((capacity + 1, 2))
        self._phi = np.empty(capacity + 1)
        self._s[0] = 0.0
        self._xy[0] = start[:2]
        self._phi[0] = start[2]
        self._n = 1
        self._min_step = min_step
        self._heading0 = np.array([np.cos(start[2]), np.sin(start[2])])

    @property
    def length(self) -> float:
        """Driven arc length s [m]."""
        return float(self._s[self._n - 1])

    @property
    def pose(self) -> np.ndarray:
        """Last stored pose (x, y, φ unwrapped)."""
        i = self._n - 1
        return np.array([self._xy[i, 0], self._xy[i, 1], self._phi[i]])

    def append(self, pose: np.ndarray) -> None:
        """Add the leader's pose (3,) if it moved by at least ``min_step``."""
        i = self._n - 1
        step = float(np.hypot(pose[0] - self._xy[i, 0], pose[1] - self._xy[i, 1]))
        if step < self._min_step:
            # Turning in place: keep the newest heading at the same s.
            self._phi[i] = self._phi[i] + float(wrap(pose[2] - self._phi[i]))
            return
        if self._n >= len(self._s):
            raise RuntimeError("LeaderPath capacity exceeded")
        self._s[self._n] = self._s[i] + step
        self._xy[self._n] = pose[:2]
        self._phi[self._n] = self._phi[i] + float(wrap(pose[2] - self._phi[i]))
        self._n += 1

    def sample(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Position (k, 2) [m] and heading (k,) [rad] at arc lengths ``s`` (k,) [m]."""
        s = np.asarray(s, dtype=float)
        n = self._n
        ss = self._s[:n]
        if n == 1:
            x = np.full_like(s, self._xy[0, 0])
            y = np.full_like(s, self._xy[0, 1])
            phi = np.full_like(s, self._phi[0])
        else:
            x = np.interp(s, ss, self._xy[:n, 0])
            y = np.interp(s, ss, self._xy[:n, 1])
            phi = np.interp(s, ss, self._phi[:n])
        back = s < 0.0
        if np.any(back):
            x = np.where(back, self._xy[0, 0] + s * self._heading0[0], x)
            y = np.where(back, self._xy[0, 1] + s * self._heading0[1], y)
            phi = np.where(back, self._phi[0], phi)
        return np.stack([x, y], axis=-1), phi


def slot_poses(path: LeaderPath, p: np.ndarray, q: np.ndarray,
               s: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (2): desired positions (k, 2) [m] and headings (k,) [rad] of slots (p, q).

    ``s`` is the leader's arc length to measure p back from (default: now).
    """
    s_now = path.length if s is None else s
    xy, phi = path.sample(s_now - p)
    normal_right = np.stack([np.sin(phi), -np.cos(phi)], axis=-1)
    return xy + q[:, None] * normal_right, phi
