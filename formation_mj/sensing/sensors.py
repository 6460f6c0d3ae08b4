"""Measurement models over plain arrays: encoders, gyro, external pose fixes.

Every random draw comes from a :class:`numpy.random.Generator` passed in, so
a run is reproducible from its seed. Time is counted in control steps k
(period h): the encoders and the gyro are read once per step, a pose fix is
stamped with the step at which it was taken.

* :class:`Encoders` quantise the wheel angles to ``ticks_per_rev`` (a
  counter: ``floor(θ / Δ)``, Δ = 2π / ticks_per_rev).
* :class:`Gyro` adds a constant bias and white Gaussian noise to the yaw rate.
* :func:`odometry_inputs` turns two consecutive readings into the EKF's
  input u = (Δs, Δφ) and its variances (:mod:`formation_mj.sensing.ekf`).
* :class:`PoseFixes` samples the true pose every ``period_steps`` steps, adds
  noise, and delivers it ``latency_steps`` later, stamped with the step it
  was taken at. With a fix every step, no latency and the heading measured,
  it draws exactly what the older ``[noise] position_std`` / ``heading_std``
  drew (one (n, 3) standard normal per step), so those runs are unchanged.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from formation_mj.world.geometry import wrap_angle


class Encoders:
    """Incremental wheel encoders: angle readings quantised to ``ticks_per_rev``.

    ``read(angles)`` returns ``floor(angles / Δ) · Δ`` [rad] (Δ = 2π /
    ticks_per_rev); ``ticks_per_rev = 0`` means exact readings.
    """

    def __init__(self, ticks_per_rev: int) -> None:
        if ticks_per_rev < 0:
            raise ValueError(f"ticks_per_rev must be >= 0, got {ticks_per_rev}")
        self.ticks_per_rev = int(ticks_per_rev)
        self.resolution = 2.0 * np.pi / ticks_per_rev if ticks_per_rev else 0.0

    def read(self, angles: np.ndarray) -> np.ndarray:
        if not self.ticks_per_rev:
            return np.array(angles, dtype=float)
        return np.floor(np.asarray(angles) / self.resolution) * self.resolution

    @property
    def increment_variance(self) -> float:
        """Variance of one wheel's angle increment [rad²]: two readings, each uniform ±Δ/2.

        Δ²/6 (treating consecutive increments as independent overstates the
        error: the quantisation error of the accumulated angle stays within
        ±Δ/2, it does not random-walk).
        """
        return self.resolution ** 2 / 6.0


class Gyro:
    """Yaw-rate gyro: ``rate + bias + N(0, noise_std²)`` per reading [rad/s]."""

    def __init__(self, noise_std: float, bias: float = 0.0) -> None:
        if noise_std < 0:
            raise ValueError(f"noise_std must be >= 0, got {noise_std}")
        self.noise_std = float(noise_std)
        self.bias = float(bias)

    def read(self, rate: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        out = np.asarray(rate, dtype=float) + self.bias
        if self.noise_std > 0.0:
            out = out + self.noise_std * rng.standard_normal(out.shape)
        return out


def odometry_inputs(enc_prev: np.ndarray, enc_now: np.ndarray, gyro_prev: np.ndarray,
                    gyro_now: np.ndarray, wheel_radius: np.ndarray, h: float,
                    enc_increment_var: float, gyro_std: float,
                    ) -> tuple[np.ndarray, np.ndarray]:
    """EKF input u = (Δs, Δφ) (n, 2) and its variances (n, 2) for one control step.

    Δs = r/2 (Δθ_L + Δθ_R) [m] from the encoder increments (eq. 1); Δφ =
    h (ω_{k-1} + ω_k)/2 [rad] from the gyro (trapezoid over the step).
    Variances: r²/4 · 2 · var(Δθ) and h²·σ_g²/2.
    """
    d = np.asarray(enc_now) - np.asarray(enc_prev)
    r = np.asarray(wheel_radius, dtype=float)
    n = d.shape[0]
    u = np.empty((n, 2))
    u[:, 0] = 0.5 * r * (d[:, 0] + d[:, 1])
    u[:, 1] = 0.5 * h * (np.asarray(gyro_prev) + np.asarray(gyro_now))
    var = np.empty((n, 2))
    var[:, 0] = 0.25 * r * r * 2.0 * enc_increment_var
    var[:, 1] = 0.5 * (h * gyro_std) ** 2
    return u, var


@dataclass
class Fix:
    """A batch of pose fixes taken at one step (one per robot where ``mask`` != 0)."""

    stamp: int
    z: np.ndarray      # (n, 3) x, y [m], φ [rad]
    mask: np.ndarray   # (n,) int64: bit 0 x, bit 1 y, bit 2 φ measured
    r: np.ndarray      # (n, 3) measurement variances [m², m², rad²]


class PoseFixes:
    """External pose fixes (motion capture, UWB): noise, rate and latency.

    Parameters
    ----------
    n : number of robots.
    period_steps : a fix every this many control steps (1 = every step).
    latency_steps : a fix taken at step k is delivered at step k + latency_steps.
    position_std : noise on x and y [m].
    heading_std : noise on φ [rad].
    heading : whether the fix measures φ (false: position only, as UWB).
    """

    def __init__(self, n: int, period_steps: int, latency_steps: int, position_std: float,
                 heading_std: float = 0.0, heading: bool = True) -> None:
        if period_steps < 1 or latency_steps < 0:
            raise ValueError("period_steps must be >= 1 and latency_steps >= 0")
        self.n = n
        self.period_steps = int(period_steps)
        self.latency_steps = int(latency_steps)
        self._std = np.array([position_std, position_std, heading_std if heading else 0.0])
        self._queue: deque[Fix] = deque()
        self._mask = np.full(n, 0b111 if heading else 0b011, dtype=np.int64)
        # A zero variance would make the EKF's update singular for an exact fix.
        self._r = np.tile(np.maximum(self._std ** 2, 1e-18), (n, 1))
        self.taken = 0

    @property
    def variances(self) -> np.ndarray:
        """Measurement variances (n, 3) the fixes carry (R of the EKF)."""
        return self._r.copy()

    def sample(self, k: int, truth: np.ndarray, rng: np.random.Generator) -> None:
        """Take a fix of the true poses (n, 3) at step k if one is due."""
        if k % self.period_steps:
            return
        z = np.array(truth, dtype=float)
        if self._std.any():
            z = z + rng.standard_normal(z.shape) * self._std
            z[:, 2] = wrap_angle(z[:, 2])
        self._queue.append(Fix(k, z, self._mask, self._r))
        self.taken += 1

    def deliver(self, k: int) -> list[Fix]:
        """Fixes that arrive at step k (taken at k - latency_steps or before)."""
        out = []
        while self._queue and self._queue[0].stamp + self.latency_steps <= k:
            out.append(self._queue.popleft())
        return out
