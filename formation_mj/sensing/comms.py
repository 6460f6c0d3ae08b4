"""The radio: each robot broadcasts its state; the others hold what arrives.

``[sensing] neighbours = "comms"`` with ``[comms] rate_hz, latency_s, loss``.
Every ``period_steps`` control steps (1/rate_hz) each robot broadcasts its
state as it knows it: its pose as its controller sees it (the estimate, or
the latest fix) and its planar velocity from its wheel speeds, v = r/2
(ω_L + ω_R) along its heading (eq. 1). A message is stamped with the step
it was taken at and arrives ``latency_steps`` later, unless it is lost: one
draw per message, with probability ``loss``, for every receiver at once (one
broadcast medium: every robot holds the same state of every other, so the
followers share one realised leader path for eq. 2). Receivers hold the
newest state that has arrived from each sender (a late message never
replaces a newer one: with a fixed latency they arrive in order); the
controllers decide what to do with its age (cosic2013 extrapolates the
neighbours at their received velocity and advances the leader's arc length,
:meth:`formation_mj.control.cosic2013.controller.Cosic2013.step`).

Before a sender's first message arrives, the receivers hold its start state
(stamp 0, at rest): the formation's start is known to all.

Random draws: from the run's ``comms`` stream, one (robots,) uniform draw
per broadcast, so the losses of a run are fixed by its seed.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from numba import njit


class Radio:
    """The broadcast channel of one run (module docstring).

    Parameters
    ----------
    start : (n, 3) start poses x, y [m], φ [rad] (what every robot holds first).
    period_steps : a broadcast every this many control steps (>= 1).
    latency_steps : a message taken at step k arrives at step k + latency_steps.
    loss : probability that a message is lost, in [0, 1].
    rng : the run's comms stream.
    """

    def __init__(self, start: np.ndarray, period_steps: int, latency_steps: int, loss: float,
                 rng: np.random.Generator) -> None:
        if period_steps < 1 or latency_steps < 0 or not 0.0 <= loss <= 1.0:
            raise ValueError("period_steps >= 1, latency_steps >= 0, loss in [0, 1]")
        n = start.shape[0]
        self.n = n
        self.period_steps, self.latency_steps, self.loss = (int(period_steps),
                                                            int(latency_steps), float(loss))
        self._rng = rng
        #: What every receiver holds: pose (n, 3), velocity (n, 2), stamp (n,).
        self.pose = np.array(start, dtype=float)
        self.velocity = np.zeros((n, 2))
        self.stamp = np.zeros(n, dtype=np.int64)
        self._air: deque[tuple[int, np.ndarray, np.ndarray, np.ndarray]] = deque()
        self.sent = 0
        self.lost = 0
        #: Senders whose message was lost, per broadcast step (for review).
        self.drops: list[tuple[int, np.ndarray]] = []

    def broadcast(self, k: int, pose: np.ndarray, velocity: np.ndarray) -> None:
        """Each robot sends its ``pose`` (n, 3) and ``velocity`` (n, 2) if step k is a
        broadcast step."""
        if k % self.period_steps:
            return
        lost = (self._rng.random(self.n) < self.loss if self.loss > 0.0
                else np.zeros(self.n, dtype=np.bool_))
        self.sent += self.n
        n_lost = int(lost.sum())
        self.lost += n_lost
        if n_lost:
            self.drops.append((k, np.flatnonzero(lost)))
        if n_lost < self.n:
            self._air.append((k, ~lost, np.array(pose, dtype=float),
                              np.array(velocity, dtype=float)))

    def deliver(self, k: int) -> None:
        """Hand the receivers every message that has arrived by step k."""
        air = self._air
        while air and air[0][0] + self.latency_steps <= k:
            stamp, got, pose, vel = air.popleft()
            self.pose[got] = pose[got]
            self.velocity[got] = vel[got]
            self.stamp[got] = stamp

    def age_s(self, k: int, period: float, out: np.ndarray | None = None) -> np.ndarray:
        """Age (n,) [s] at step k of the state held of each robot (into ``out`` if given)."""
        return np.multiply(k - self.stamp, period, out=out)


def wheel_velocity(pose: np.ndarray, wheels: np.ndarray, wheel_radius: np.ndarray
                   ) -> np.ndarray:
    """Planar velocity (n, 2) [m/s]: r/2 (ω_L + ω_R) along the heading φ (eq. 1)."""
    out = np.empty((pose.shape[0], 2))
    wheel_velocity_into(np.asarray(pose, dtype=float), np.asarray(wheels, dtype=float),
                        np.asarray(wheel_radius, dtype=float), out)
    return out


@njit(cache=True)
def wheel_velocity_into(pose: np.ndarray, wheels: np.ndarray, r: np.ndarray,
                        out: np.ndarray) -> None:
    """:func:`wheel_velocity` into a preallocated ``out`` (n, 2)."""
    for i in range(pose.shape[0]):
        v = 0.5 * r[i] * (wheels[i, 0] + wheels[i, 1])
        out[i, 0] = v * np.cos(pose[i, 2])
        out[i, 1] = v * np.sin(pose[i, 2])
