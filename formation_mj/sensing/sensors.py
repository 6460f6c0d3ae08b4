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
from numba import njit

from formation_mj.world.geometry import wrap1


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
        a = np.ascontiguousarray(angles, dtype=float)
        out = np.empty_like(a)
        _quantised_into(a.reshape(-1), self.resolution, out.reshape(-1))
        return out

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
        r = np.ascontiguousarray(rate, dtype=float)
        noise = (rng.standard_normal(r.shape) if self.noise_std > 0.0 else np.zeros(r.shape))
        out = np.empty_like(r)
        _gyro_into(r.reshape(-1), noise.reshape(-1), self.bias, self.noise_std, out.reshape(-1))
        return out


@njit(cache=True, inline="always")
def encoder_reading(angle: float, resolution: float) -> float:
    """An encoder's reading [rad]: ``floor(angle / Δ) · Δ`` (Δ = ``resolution``; 0: exact)."""
    if resolution > 0.0:
        return np.floor(angle / resolution) * resolution
    return angle


@njit(cache=True, inline="always")
def gyro_reading(rate: float, noise: float, bias: float, std: float) -> float:
    """The gyro's reading [rad/s]: ``rate + bias + std · noise`` (noise standard normal)."""
    g = rate + bias
    if std > 0.0:
        g = g + std * noise
    return g


@njit(cache=True)
def _quantised_into(a: np.ndarray, resolution: float, out: np.ndarray) -> None:
    for i in range(a.size):
        out[i] = encoder_reading(a[i], resolution)


@njit(cache=True)
def _gyro_into(rate: np.ndarray, noise: np.ndarray, bias: float, std: float,
               out: np.ndarray) -> None:
    for i in range(rate.size):
        out[i] = gyro_reading(rate[i], noise[i], bias, std)


def odometry_inputs(enc_prev: np.ndarray, enc_now: np.ndarray, gyro_prev: np.ndarray,
                    gyro_now: np.ndarray, wheel_radius: np.ndarray, h: float,
                    enc_increment_var: float, gyro_std: float,
                    ) -> tuple[np.ndarray, np.ndarray]:
    """EKF input u = (Δs, Δφ) (n, 2) and its variances (n, 2) for one control step.

    Δs = r/2 (Δθ_L + Δθ_R) [m] from the encoder increments (eq. 1); Δφ =
    h (ω_{k-1} + ω_k)/2 [rad] from the gyro (trapezoid over the step).
    Variances: r²/4 · 2 · var(Δθ) and h²·σ_g²/2.
    """
    n = np.asarray(enc_now).shape[0]
    u, var = np.empty((n, 2)), np.empty((n, 2))
    odometry_into(np.asarray(enc_prev, dtype=float), np.asarray(enc_now, dtype=float),
                  np.asarray(gyro_prev, dtype=float), np.asarray(gyro_now, dtype=float),
                  np.asarray(wheel_radius, dtype=float), h, enc_increment_var, gyro_std, u,
                  var)
    return u, var


@njit(cache=True)
def odometry_into(enc_prev: np.ndarray, enc_now: np.ndarray, gyro_prev: np.ndarray,
                  gyro_now: np.ndarray, r: np.ndarray, h: float, enc_increment_var: float,
                  gyro_std: float, u: np.ndarray, var: np.ndarray) -> None:
    """:func:`odometry_inputs` into preallocated ``u``, ``var`` (n, 2)."""
    for i in range(u.shape[0]):
        _odometry_row(i, enc_now[i, 0], enc_now[i, 1], gyro_now[i], enc_prev, gyro_prev, r, h,
                      enc_increment_var, gyro_std, u, var)


@njit(cache=True, inline="always")
def _odometry_row(i: int, e0: float, e1: float, g: float, enc_prev: np.ndarray,
                  rate_prev: np.ndarray, r: np.ndarray, h: float, enc_increment_var: float,
                  gyro_std: float, u: np.ndarray, var: np.ndarray) -> None:
    """Robot i's u = (Δs, Δφ) and variances from its previous and current readings."""
    u[i, 0] = 0.5 * r[i] * ((e0 - enc_prev[i, 0]) + (e1 - enc_prev[i, 1]))
    u[i, 1] = 0.5 * h * (rate_prev[i] + g)
    var[i, 0] = 0.25 * r[i] * r[i] * 2.0 * enc_increment_var
    var[i, 1] = 0.5 * (h * gyro_std) ** 2


@njit(cache=True)
def odometry_step(angles: np.ndarray, rates: np.ndarray, noise: np.ndarray, resolution: float,
                  bias: float, gyro_std: float, enc_prev: np.ndarray, rate_prev: np.ndarray,
                  r: np.ndarray, h: float, enc_increment_var: float, u: np.ndarray,
                  var: np.ndarray) -> None:
    """One control step of odometry in one call: the encoders read (quantised as
    :meth:`Encoders.read`), the gyro read (:meth:`Gyro.read`, ``noise`` its standard
    normal draws), :func:`odometry_inputs` into ``u``, ``var``; ``enc_prev`` (n, 2)
    and ``rate_prev`` (n,) become this step's readings."""
    for i in range(u.shape[0]):
        e0 = encoder_reading(angles[i, 0], resolution)
        e1 = encoder_reading(angles[i, 1], resolution)
        g = gyro_reading(rates[i], noise[i], bias, gyro_std)
        _odometry_row(i, e0, e1, g, enc_prev, rate_prev, r, h, enc_increment_var, gyro_std, u,
                      var)
        enc_prev[i, 0], enc_prev[i, 1], rate_prev[i] = e0, e1, g


@njit(cache=True)
def noisy_fix(truth: np.ndarray, noise: np.ndarray, std: np.ndarray, out: np.ndarray) -> None:
    """A pose fix (n, 3) into ``out``: truth + noise · std per component (noise
    standard normal), the heading wrapped to (−π, π]."""
    for i in range(truth.shape[0]):
        for c in range(3):
            out[i, c] = truth[i, c] + noise[i, c] * std[c]
        out[i, 2] = wrap1(out[i, 2])


@njit(cache=True)
def pose_rows(seen: np.ndarray, truth: np.ndarray, stamp: np.ndarray, k: int, h: float,
              rows: np.ndarray) -> None:
    """The sensing layer's pose signals (6, n): the pose seen, its distance [m] and
    wrapped heading error [rad] to the truth, the age of its newest fix [s]."""
    for i in range(seen.shape[0]):
        rows[0, i], rows[1, i], rows[2, i] = seen[i, 0], seen[i, 1], seen[i, 2]
        rows[3, i] = np.hypot(seen[i, 0] - truth[i, 0], seen[i, 1] - truth[i, 1])
        rows[4, i] = wrap1(seen[i, 2] - truth[i, 2])
        rows[5, i] = (k - stamp[i]) * h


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
        self._noisy = bool(self._std.any())
        self._queue: deque[Fix] = deque()
        self._mask = np.full(n, 0b111 if heading else 0b011, dtype=np.int64)
        # A zero variance would make the EKF's update singular for an exact fix.
        self._r = np.tile(np.maximum(self._std ** 2, 1e-18), (n, 1))
        self.taken = 0

    @property
    def std(self) -> np.ndarray:
        """Noise standard deviations (3,) of x, y [m] and φ [rad] (0 where not measured)."""
        return self._std.copy()

    @property
    def mask(self) -> np.ndarray:
        """(n,) which components every fix measures (bits: 1 x, 2 y, 4 φ)."""
        return self._mask.copy()

    @property
    def variances(self) -> np.ndarray:
        """Measurement variances (n, 3) the fixes carry (R of the EKF)."""
        return self._r.copy()

    def sample(self, k: int, truth: np.ndarray, rng: np.random.Generator) -> None:
        """Take a fix of the true poses (n, 3) at step k if one is due."""
        if k % self.period_steps:
            return
        if self._noisy:
            z = np.empty((self.n, 3))
            noisy_fix(truth, rng.standard_normal(truth.shape), self._std, z)
        else:
            z = np.array(truth, dtype=float)
        self._queue.append(Fix(k, z, self._mask, self._r))
        self.taken += 1

    def deliver(self, k: int) -> list[Fix]:
        """Fixes that arrive at step k (taken at k - latency_steps or before)."""
        out = []
        while self._queue and self._queue[0].stamp + self.latency_steps <= k:
            out.append(self._queue.popleft())
        return out
