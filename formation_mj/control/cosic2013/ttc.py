"""Trajectory tracking controller, TTC (eqs. 3-5), vectorised over robots.

For robot i with pose (x, y, φ), desired point (x*, y*, φ*) and desired
velocity v* (a 2-vector):

    e_z   = [x* - x, y* - y]                                   (eq. 3)
    d     = min(d0, d0 / (k |v*|))        dead zone            (eq. 3)
    Δv_z  = Kp (1 - d/|e_z|) (e_z + e_zi / Ti)   if |e_z| > d, else 0
    v_z   = v* + Δv_z
    Δφ_z  = wrap(φ_z - φ) / Ts   if |e_z| > d, else wrap(φ* - φ) / Ts   (eq. 5)
    ω_Lt  = a_v |v_z| - a_φ Δφ_z,   ω_Dt = a_v |v_z| + a_φ Δφ_z      (eq. 4)

**Choices** (see docs/paper-choices.md):

- the factor (1 - d/|e_z|) makes the dead zone continuous at its edge;
- ``d = d0 / max(1, k |v*|)``, equal to min(d0, d0/(k|v*|)) and defined at v* = 0;
- the integral e_zi = ∫ e_z dt only integrates while the correction is
  active (|e_z| > d) and no wheel saturates (the paper's anti-windup: it
  "freezes on the previous value when one of the motors saturates").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from formation_mj.world.geometry import wrap1


@dataclass(frozen=True)
class TTCOutput:
    """Result of :func:`ttc` for n robots.

    Attributes
    ----------
    w_left, w_right : ω_Lt, ω_Dt [rad/s], shape (n,), eq. (4).
    error : e_z [m], shape (n, 2).
    active : |e_z| > d (outside the dead zone), shape (n,).
    v_z : commanded velocity vector [m/s], shape (n, 2).
    dphi : Δφ_z [rad/s], shape (n,), eq. (5).
    dead_zone : d [m], shape (n,).
    """

    w_left: np.ndarray
    w_right: np.ndarray
    error: np.ndarray
    active: np.ndarray
    v_z: np.ndarray
    dphi: np.ndarray
    dead_zone: np.ndarray


@njit(cache=True)
def dead_zone_one(v_x: float, v_y: float, d0: float, k: float) -> float:
    """Dead-zone size d = min(d0, d0/(k|v*|)) [m] (eq. 3) for v* = (v_x, v_y) [m/s]."""
    return d0 / max(1.0, k * np.hypot(v_x, v_y))


@njit(cache=True)
def ttc_one(x: float, y: float, phi: float, ref_x: float, ref_y: float, ref_phi: float,
            v_x: float, v_y: float, ei_x: float, ei_y: float, kp: float, ti: float,
            k: float, d0: float, a_v: float, a_phi: float,
            ts: float) -> tuple[float, float, float, float, bool, float, float, float, float]:
    """The TTC (eqs. 3-5) for one robot; the arguments as for :func:`ttc`, per robot.

    Returns (ω_Lt, ω_Dt [rad/s], e_z x, y [m], active, v_z x, y [m/s], Δφ_z
    [rad/s], d [m]).
    """
    e_x, e_y = ref_x - x, ref_y - y
    e_norm = np.hypot(e_x, e_y)
    d = dead_zone_one(v_x, v_y, d0, k)
    active = e_norm > d
    if active:
        scale = kp * (1.0 - d / e_norm)
        vz_x = v_x + scale * (e_x + ei_x / ti)
        vz_y = v_y + scale * (e_y + ei_y / ti)
        target = np.arctan2(vz_y, vz_x)
    else:
        vz_x, vz_y, target = v_x, v_y, ref_phi
    speed = np.hypot(vz_x, vz_y)
    dphi = wrap1(target - phi) / ts
    return (a_v * speed - a_phi * dphi, a_v * speed + a_phi * dphi, e_x, e_y, active,
            vz_x, vz_y, dphi, d)


@njit(cache=True)
def _ttc_batch(pose: np.ndarray, ref_xy: np.ndarray, ref_phi: np.ndarray,
               v_ref: np.ndarray, e_int: np.ndarray, kp: np.ndarray, ti: np.ndarray,
               k: np.ndarray, d0: np.ndarray, a_v: np.ndarray, a_phi: np.ndarray, ts: float,
               w: np.ndarray, err: np.ndarray, active: np.ndarray, v_z: np.ndarray,
               dphi: np.ndarray, dz: np.ndarray) -> None:
    for i in range(pose.shape[0]):
        (w[i, 0], w[i, 1], err[i, 0], err[i, 1], active[i], v_z[i, 0], v_z[i, 1], dphi[i],
         dz[i]) = ttc_one(pose[i, 0], pose[i, 1], pose[i, 2], ref_xy[i, 0], ref_xy[i, 1],
                          ref_phi[i], v_ref[i, 0], v_ref[i, 1], e_int[i, 0], e_int[i, 1],
                          kp[i], ti[i], k[i], d0[i], a_v[i], a_phi[i], ts)


def _rows(n: int, *arrays: np.ndarray) -> list[np.ndarray]:
    """Per-robot float arrays of length n (scalars broadcast), C-contiguous."""
    return [np.ascontiguousarray(np.broadcast_to(np.asarray(a, dtype=float), (n,)))
            for a in arrays]


def dead_zone(v_ref: np.ndarray, d0: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Dead-zone size d = min(d0, d0/(k|v*|)) [m] (eq. 3) for v_ref (n, 2) [m/s]."""
    v_ref = np.asarray(v_ref, dtype=float)
    d0, k = _rows(v_ref.shape[0], d0, k)
    return np.array([dead_zone_one(v[0], v[1], a, b) for v, a, b in zip(v_ref, d0, k,
                                                                      strict=True)])


def ttc(pose: np.ndarray, ref_xy: np.ndarray, ref_phi: np.ndarray, v_ref: np.ndarray,
        e_int: np.ndarray, kp: np.ndarray, ti: np.ndarray, k: np.ndarray, d0: np.ndarray,
        a_v: np.ndarray, a_phi: np.ndarray, ts: float) -> TTCOutput:
    """Evaluate the TTC (eqs. 3-5) for all robots at once (:func:`ttc_one` per robot).

    Parameters
    ----------
    pose : (n, 3) x [m], y [m], φ [rad].
    ref_xy : (n, 2) desired position [m].
    ref_phi : (n,) desired heading φ* [rad].
    v_ref : (n, 2) desired velocity v* [m/s].
    e_int : (n, 2) integral of the tracking error e_zi [m·s].
    kp, ti, k, d0, a_v, a_phi : (n,) gains (see :class:`formation_mj.scenario.params.LeaderGains`).
    ts : sampling time Ts [s] of eq. (5).
    """
    pose = np.ascontiguousarray(pose, dtype=float)
    n = pose.shape[0]
    args = [np.ascontiguousarray(np.broadcast_to(np.asarray(a, dtype=float), shape))
            for a, shape in ((ref_xy, (n, 2)), (v_ref, (n, 2)), (e_int, (n, 2)))]
    gains = _rows(n, ref_phi, kp, ti, k, d0, a_v, a_phi)
    w, err, v_z = np.empty((n, 2)), np.empty((n, 2)), np.empty((n, 2))
    active = np.empty(n, dtype=bool)
    dphi, dz = np.empty(n), np.empty(n)
    _ttc_batch(pose, args[0], gains[0], args[1], args[2], *gains[1:], float(ts),
               w, err, active, v_z, dphi, dz)
    return TTCOutput(w[:, 0], w[:, 1], err, active, v_z, dphi, dz)


@njit(cache=True)
def integrate_one(ei_x: float, ei_y: float, e_x: float, e_y: float, active: bool,
                  saturated: bool, dt: float) -> tuple[float, float]:
    """One robot's e_zi [m·s] after a control period dt [s] (see :func:`integrate_error`).

    The anti-windup: e_zi grows by e_z·dt only while the correction is active
    and no wheel saturates; otherwise it is frozen.
    """
    if active and not saturated:
        return ei_x + e_x * dt, ei_y + e_y * dt
    return ei_x, ei_y


def integrate_error(e_int: np.ndarray, out: TTCOutput, saturated: np.ndarray,
                    dt: float) -> np.ndarray:
    """Advance e_zi by e_z·dt where the correction is active and no wheel saturates.

    Parameters
    ----------
    e_int : (n, 2) current integral [m·s].
    out : this step's :class:`TTCOutput`.
    saturated : (n,) a wheel command of robot i exceeded its limit this step.
    dt : control period [s].
    """
    sat = np.broadcast_to(np.asarray(saturated, dtype=bool), out.active.shape)
    return np.array([integrate_one(ei[0], ei[1], e[0], e[1], a, s, float(dt)) for ei, e, a, s
                     in zip(e_int, out.error, out.active, sat, strict=True)]).reshape(-1, 2)


@njit(cache=True)
def scheduled_kp_one(d_min: float, kp_min: float, kp_max: float, d_c1: float,
                     d_c2: float) -> float:
    """A follower's distance-scheduled Kp [1/s], eq. (11), d_min = min(d_TO, d_TV) [m]."""
    frac = min(max((d_min - d_c1) / (d_c2 - d_c1), 0.0), 1.0)
    return kp_max + (kp_min - kp_max) * frac


def scheduled_kp(d_min: np.ndarray, kp_min: np.ndarray, kp_max: np.ndarray,
                 d_c1: np.ndarray, d_c2: np.ndarray) -> np.ndarray:
    """Followers' distance-scheduled Kp, eq. (11) (:func:`scheduled_kp_one` per robot).

    Kp = Kp_max for d_min <= d_c1, Kp_min for d_min >= d_c2 and linear in
    between, d_min = min(d_TO, d_TV) [m].
    """
    d_min = np.asarray(d_min, dtype=float)
    rows = np.broadcast_arrays(d_min, *(np.asarray(a, dtype=float)
                                        for a in (kp_min, kp_max, d_c1, d_c2)))
    flat = [r.ravel() for r in rows]
    return np.array([scheduled_kp_one(*v) for v in zip(*flat, strict=True)]).reshape(
        rows[0].shape)
