r"""Per-robot EKF on the planar pose (x, y, φ), vectorised over robots.

State and covariance of every robot: ``x`` (n, 3) [m, m, rad], ``P`` (n, 3, 3).
Kernels are numba ``@njit(cache=True)`` functions over those arrays;
:class:`PoseEKF` holds the arrays and the ring buffer.

**Prediction** (one control step, input u = (Δs, Δφ) from
:func:`formation_mj.sensing.sensors.odometry_inputs`: Δs from the wheel
encoders, Δφ from the gyro), the midpoint arc of eq. (1):

.. math::

   m = φ + Δφ/2,\quad
   x^- = x + Δs\cos m,\quad y^- = y + Δs\sin m,\quad φ^- = φ + Δφ

   F = \begin{bmatrix}1&0&-Δs\sin m\\0&1&Δs\cos m\\0&0&1\end{bmatrix},\quad
   G = \begin{bmatrix}\cos m&-\tfrac12Δs\sin m\\ \sin m&\tfrac12Δs\cos m\\0&1\end{bmatrix}

   P^- = F P F^T + G\,\mathrm{diag}(σ^2_{Δs}, σ^2_{Δφ})\,G^T + Q_0

σ²_Δs, σ²_Δφ are the input variances (encoder quantisation, gyro noise);
Q₀ = diag(q_xy, q_xy, q_φ) per step is the additive process noise: model
error (wheel slip, the gyro's unknown bias, the 0.1 % rolling-radius error of
the MuJoCo plant). **It must trust odometry strongly**: with q_xy ≈ 1e-8 m²
per step (the default of ``[sensing.ekf]``) the estimate does not follow
the 5 mm fix noise; with 1e-6 it doubles its error (docs/sensing.md). With
position variance R = σ² per fix the steady-state position gain is about
√(q/R) (0.02 for q = 1e-8 m², σ = 5 mm), so a fix moves the estimate by 2 %
of its innovation.

**Correction** by a pose fix z (any of x, y, φ: ``mask`` bits 0, 1, 2), H the
rows of the identity, R diagonal: processed as sequential scalar updates
(exact for a diagonal R),

.. math::

   ν = z_c - x_c,\quad
   S = P_{cc} + R_c,\quad K = P_{:,c}/S,\quad x \mathrel{+}= Kν,\quad
   P \mathrel{-}= S K K^T.

with the heading measurement first unwrapped next to the prior,
z_φ ← φ⁻ + wrap(z_φ - φ⁻) (wrap to (-π, π]), so every innovation is that of
the batch update with a wrapped heading residual. φ is kept unwrapped in the
state (continuous); :attr:`PoseEKF.pose` wraps it.

**Latency.** A fix taken at step j arrives at step k = j + L. The ring
buffer of ``buffer_steps`` = B slots holds, for each of the last B steps l,
the prior (x⁻_l, P⁻_l) (after predicting into l, before the fixes of l), the
input u_l with its variances, and the fixes stamped l. When a fix stamped j
arrives it is stored in slot j, the robot's filter is reset to
(x⁻_j, P⁻_j) and re-run: the fixes of j, then for l = j+1..k prediction
with u_l (re-storing the new priors) and the fixes stamped l. This gives
exactly the filter that had every fix at its true time (tested to 1e-12);
the cost is L predictions per late fix and robot. A fix older than the
buffer (k - j ≥ B) is dropped and counted in :attr:`PoseEKF.dropped`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from formation_mj.sensing.sensors import noisy_fix, odometry_step, pose_rows
from formation_mj.world.geometry import wrap1


@njit(cache=True)
def predict_one(x: np.ndarray, P: np.ndarray, ds: float, dphi: float, var_ds: float,
                var_dphi: float, Q0: np.ndarray) -> None:
    """Prediction of one robot's x (3,), P (3, 3) in place (module notes); no allocation."""
    mid = x[2] + 0.5 * dphi
    c, s = np.cos(mid), np.sin(mid)
    x[0] += ds * c
    x[1] += ds * s
    x[2] += dphi
    f02, f12 = -ds * s, ds * c
    # F P F^T with F = I + f02 e0 e2^T + f12 e1 e2^T, P symmetric.
    p00, p01, p02 = P[0, 0], P[0, 1], P[0, 2]
    p11, p12, p22 = P[1, 1], P[1, 2], P[2, 2]
    a00 = p00 + 2.0 * f02 * p02 + f02 * f02 * p22
    a01 = p01 + f02 * p12 + f12 * p02 + f02 * f12 * p22
    a02 = p02 + f02 * p22
    a11 = p11 + 2.0 * f12 * p12 + f12 * f12 * p22
    a12 = p12 + f12 * p22
    # + G diag(var) G^T, G = [[c, -ds s / 2], [s, ds c / 2], [0, 1]].
    g01, g11 = -0.5 * ds * s, 0.5 * ds * c
    P[0, 0] = a00 + c * c * var_ds + g01 * g01 * var_dphi + Q0[0, 0]
    P[0, 1] = a01 + c * s * var_ds + g01 * g11 * var_dphi + Q0[0, 1]
    P[0, 2] = a02 + g01 * var_dphi + Q0[0, 2]
    P[1, 1] = a11 + s * s * var_ds + g11 * g11 * var_dphi + Q0[1, 1]
    P[1, 2] = a12 + g11 * var_dphi + Q0[1, 2]
    P[2, 2] = p22 + var_dphi + Q0[2, 2]
    P[1, 0] = P[0, 1]
    P[2, 0] = P[0, 2]
    P[2, 1] = P[1, 2]


@njit(cache=True)
def update_one(x: np.ndarray, P: np.ndarray, z: np.ndarray, mask: int,
               r: np.ndarray) -> None:
    """Correction of one robot by a fix z (3,) with components ``mask``, variances r (3,)."""
    # The heading measurement unwrapped next to the prior: every innovation
    # is then that of the batch update (the sequential updates of x, y move
    # φ before its own update, which must not change how it wraps).
    z_phi = x[2] + wrap1(z[2] - x[2])
    for c in range(3):
        if not (mask >> c) & 1:
            continue
        nu = (z_phi if c == 2 else z[c]) - x[c]
        s = P[c, c] + r[c]
        k0, k1, k2 = P[0, c] / s, P[1, c] / s, P[2, c] / s
        x[0] += k0 * nu
        x[1] += k1 * nu
        x[2] += k2 * nu
        P[0, 0] -= s * k0 * k0
        P[0, 1] -= s * k0 * k1
        P[0, 2] -= s * k0 * k2
        P[1, 1] -= s * k1 * k1
        P[1, 2] -= s * k1 * k2
        P[2, 2] -= s * k2 * k2
        P[1, 0], P[2, 0], P[2, 1] = P[0, 1], P[0, 2], P[1, 2]


@njit(cache=True)
def ekf_predict(k: int, x: np.ndarray, P: np.ndarray, u: np.ndarray, var: np.ndarray,
                Q0: np.ndarray, bx: np.ndarray, bP: np.ndarray, bu: np.ndarray,
                bvar: np.ndarray, bmask: np.ndarray, bstep: np.ndarray) -> None:
    """Predict every robot into step k and store the priors in slot k % B."""
    slot = k % bstep.shape[0]
    for i in range(x.shape[0]):
        predict_one(x[i], P[i], u[i, 0], u[i, 1], var[i, 0], var[i, 1], Q0[i])
        bx[slot, i] = x[i]
        bP[slot, i] = P[i]
        bu[slot, i] = u[i]
        bvar[slot, i] = var[i]
        bmask[slot, i] = 0
    bstep[slot] = k


@njit(cache=True)
def ekf_fix(k: int, x: np.ndarray, P: np.ndarray, Q0: np.ndarray, stamp: int,
            z: np.ndarray, mask: np.ndarray, r: np.ndarray, bx: np.ndarray, bP: np.ndarray,
            bu: np.ndarray, bvar: np.ndarray, bz: np.ndarray, bmask: np.ndarray,
            br: np.ndarray, bstep: np.ndarray, dropped: np.ndarray) -> None:
    """Apply fixes taken at step ``stamp`` (robots with ``mask`` != 0) at step k.

    ``stamp == k``: a plain correction (stored as well). Earlier: stored in
    its slot and the robot's filter re-run from there (module notes).
    """
    nb = bstep.shape[0]
    js = stamp % nb
    if stamp > k or k - stamp >= nb or bstep[js] != stamp:
        for i in range(x.shape[0]):
            if mask[i]:
                dropped[i] += 1
        return
    for i in range(x.shape[0]):
        if not mask[i]:
            continue
        bz[js, i] = z[i]
        bmask[js, i] = mask[i]
        br[js, i] = r[i]
        xi, Pi = x[i], P[i]
        xi[:] = bx[js, i]
        Pi[:] = bP[js, i]
        update_one(xi, Pi, bz[js, i], bmask[js, i], br[js, i])
        for step in range(stamp + 1, k + 1):
            sl = step % nb
            predict_one(xi, Pi, bu[sl, i, 0], bu[sl, i, 1], bvar[sl, i, 0], bvar[sl, i, 1],
                        Q0[i])
            bx[sl, i] = xi
            bP[sl, i] = Pi
            if bmask[sl, i]:
                update_one(xi, Pi, bz[sl, i], bmask[sl, i], br[sl, i])


@njit(cache=True)
def _wrapped(x: np.ndarray, out: np.ndarray) -> None:
    for i in range(x.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = x[i, 0], x[i, 1], wrap1(x[i, 2])


class PoseEKF:
    """EKF of every robot's pose with a ring buffer for delayed fixes.

    Parameters
    ----------
    x0 : ndarray (n, 3)
        Initial poses x, y [m], φ [rad] (step 0).
    P0 : ndarray (n, 3, 3) or (3, 3)
        Initial covariances.
    q : ndarray (3,), (n, 3) or (n, 3, 3)
        Additive process noise Q₀ per step: diag(q) or full matrices
        [m², m², rad²].
    buffer_steps : int
        Ring buffer length B: fixes up to B - 1 steps late are handled
        exactly; B ≥ latency + 1.

    Use: ``predict(u, var)`` once per control step (advances :attr:`k`),
    then ``fix(stamp, z, mask, r)`` for every batch of fixes that arrived.
    """

    def __init__(self, x0: np.ndarray, P0: np.ndarray, q: np.ndarray,
                 buffer_steps: int = 16) -> None:
        x0 = np.array(x0, dtype=float)
        n = x0.shape[0]
        if x0.shape != (n, 3):
            raise ValueError(f"x0 must have shape (n, 3), got {x0.shape}")
        if buffer_steps < 1:
            raise ValueError("buffer_steps must be >= 1")
        self.x = x0
        self.P = np.ascontiguousarray(np.broadcast_to(P0, (n, 3, 3)), dtype=float).copy()
        q = np.asarray(q, dtype=float)
        if q.shape[-2:] == (3, 3):
            Q0 = np.broadcast_to(q, (n, 3, 3))
        else:
            Q0 = np.array([np.diag(v) for v in np.broadcast_to(q, (n, 3))])
        self.Q0 = np.ascontiguousarray(Q0, dtype=float).copy()
        b = int(buffer_steps)
        self.k = 0
        self._bx = np.zeros((b, n, 3))
        self._bP = np.zeros((b, n, 3, 3))
        self._bu = np.zeros((b, n, 2))
        self._bvar = np.zeros((b, n, 2))
        self._bz = np.zeros((b, n, 3))
        self._bmask = np.zeros((b, n), dtype=np.int64)
        self._br = np.ones((b, n, 3))
        self._bstep = np.full(b, -1, dtype=np.int64)
        self._bx[0], self._bP[0], self._bstep[0] = self.x, self.P, 0
        #: Fixes dropped per robot because they were older than the buffer.
        self.dropped = np.zeros(n, dtype=np.int64)

    @property
    def n(self) -> int:
        return self.x.shape[0]

    @property
    def buffer_steps(self) -> int:
        return self._bstep.shape[0]

    @property
    def pose(self) -> np.ndarray:
        """Estimated poses (n, 3), φ wrapped to (-π, π]."""
        out = np.empty_like(self.x)
        _wrapped(self.x, out)
        return out

    def predict(self, u: np.ndarray, var: np.ndarray) -> None:
        """Advance every robot one step with inputs u = (Δs, Δφ) (n, 2), variances (n, 2)."""
        self.k += 1
        ekf_predict(self.k, self.x, self.P, np.ascontiguousarray(u, dtype=float),
                    np.ascontiguousarray(var, dtype=float), self.Q0, self._bx, self._bP,
                    self._bu, self._bvar, self._bmask, self._bstep)

    def fix(self, stamp: int, z: np.ndarray, mask: np.ndarray, r: np.ndarray) -> None:
        """Fixes z (n, 3) taken at step ``stamp`` ≤ k; robots with ``mask`` 0 have none.

        ``mask`` (n,) bits: 1 x, 2 y, 4 φ. ``r`` (n, 3) variances [m², m², rad²].
        """
        ekf_fix(self.k, self.x, self.P, self.Q0, int(stamp),
                np.ascontiguousarray(z, dtype=float),
                np.ascontiguousarray(mask, dtype=np.int64),
                np.ascontiguousarray(r, dtype=float), self._bx, self._bP, self._bu,
                self._bvar, self._bz, self._bmask, self._br, self._bstep, self.dropped)


@njit(cache=True)
def fused_observe(k: int, truth: np.ndarray, angles: np.ndarray, rates: np.ndarray,
                  fix_noise: np.ndarray, gyro_noise: np.ndarray, a: tuple, s: tuple,
                  seen: np.ndarray, rows: np.ndarray) -> None:
    """One control step of the fixes, the odometry and the EKF in one compiled call
    (:class:`FusedPoseLayer`): take a fix if one is due, predict from the encoders and
    the gyro, apply the fix that arrives, write the estimate and the pose signals.

    The same operations, in the same order, as
    :class:`~formation_mj.sensing.sensors.PoseFixes`,
    :func:`~formation_mj.sensing.sensors.odometry_step`, :meth:`PoseEKF.predict` and
    :meth:`PoseEKF.fix` one call each (tested bit for bit).
    """
    (enc_prev, rate_prev, r, u, var, pend_z, pend_stamp, fix_stamp, x, P, Q0, bx, bP, bu,
     bvar, bz, bmask, br, bstep, dropped, mask, rvar, std) = a
    h, resolution, bias, gyro_std, enc_var, period, latency, noisy = s
    if k % period == 0:  # a fix of the truth, held until it arrives
        slot = k % pend_z.shape[0]
        if noisy:
            noisy_fix(truth, fix_noise, std, pend_z[slot])
        else:
            pend_z[slot] = truth
        pend_stamp[slot] = k
    if k > 0:
        odometry_step(angles, rates, gyro_noise, resolution, bias, gyro_std, enc_prev,
                      rate_prev, r, h, enc_var, u, var)
        ekf_predict(k, x, P, u, var, Q0, bx, bP, bu, bvar, bmask, bstep)
    j = k - latency
    if j >= 0 and j % period == 0:
        slot = j % pend_z.shape[0]
        if pend_stamp[slot] == j:
            ekf_fix(k, x, P, Q0, j, pend_z[slot], mask, rvar, bx, bP, bu, bvar, bz, bmask, br,
                    bstep, dropped)
            fix_stamp[:] = j
    _wrapped(x, seen)
    pose_rows(seen, truth, fix_stamp, k, h, rows)


class FusedPoseLayer:
    """The EKF path of the sensing layer, one compiled call per step (:func:`fused_observe`).

    Parameters
    ----------
    ekf : the filter (its arrays are used in place).
    fixes : the pose fixes' settings (period, latency, noise, mask, variances).
    enc0, rate0 : the encoders' and the gyro's first readings, (n, 2) [rad], (n,) [rad/s].
    resolution, bias, gyro_std, enc_var : the encoders' and the gyro's parameters.
    wheel_radius : (n,) [m]; h : the control period [s].
    """

    def __init__(self, ekf: PoseEKF, fixes, enc0: np.ndarray, rate0: np.ndarray,
                 resolution: float, bias: float, gyro_std: float, enc_var: float,
                 wheel_radius: np.ndarray, h: float) -> None:
        n = ekf.n
        self.n = n
        std = np.ascontiguousarray(fixes.std, dtype=float)
        self.noisy = bool(std.any())
        self.period = fixes.period_steps
        self.gyro_std = float(gyro_std)
        ring = fixes.latency_steps + 1
        self.fix_stamp = np.zeros(n, dtype=np.int64)
        self._arrays = (
            np.array(enc0, dtype=float), np.array(rate0, dtype=float),
            np.ascontiguousarray(wheel_radius, dtype=float), np.zeros((n, 2)), np.zeros((n, 2)),
            np.zeros((ring, n, 3)), np.full(ring, -1, dtype=np.int64), self.fix_stamp,
            ekf.x, ekf.P, ekf.Q0, ekf._bx, ekf._bP, ekf._bu, ekf._bvar, ekf._bz, ekf._bmask,
            ekf._br, ekf._bstep, ekf.dropped,
            np.ascontiguousarray(fixes.mask, dtype=np.int64), fixes.variances, std)
        self._scalars = (float(h), float(resolution), float(bias), float(gyro_std),
                         float(enc_var), int(self.period), int(fixes.latency_steps),
                         self.noisy)
        self._zeros3, self._zeros1 = np.zeros((n, 3)), np.zeros(n)
        self._ekf = ekf
        self.taken = 0

    def step(self, k: int, truth: np.ndarray, angles: np.ndarray, rates: np.ndarray,
             noise_rng: np.random.Generator, sensor_rng: np.random.Generator,
             rows: np.ndarray) -> np.ndarray:
        """The estimate (n, 3) at step k (a new array); ``rows`` the pose signals."""
        fix_noise = self._zeros3
        if k % self.period == 0:
            self.taken += 1
            if self.noisy:
                fix_noise = noise_rng.standard_normal((self.n, 3))
        gyro_noise = self._zeros1
        if k > 0 and self.gyro_std > 0.0:
            gyro_noise = sensor_rng.standard_normal(self.n)
        seen = np.empty((self.n, 3))
        fused_observe(k, truth, angles, rates, fix_noise, gyro_noise, self._arrays,
                      self._scalars, seen, rows)
        self._ekf.k = k
        return seen
