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

from formation_mj.geometry import wrap_angle as wrap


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


def dead_zone(v_ref: np.ndarray, d0: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Dead-zone size d = min(d0, d0/(k|v*|)) [m] (eq. 3) for v_ref (n, 2) [m/s]."""
    speed = np.hypot(v_ref[:, 0], v_ref[:, 1])
    return d0 / np.maximum(1.0, k * speed)


def ttc(pose: np.ndarray, ref_xy: np.ndarray, ref_phi: np.ndarray, v_ref: np.ndarray,
        e_int: np.ndarray, kp: np.ndarray, ti: np.ndarray, k: np.ndarray, d0: np.ndarray,
        a_v: np.ndarray, a_phi: np.ndarray, ts: float) -> TTCOutput:
    """Evaluate the TTC (eqs. 3-5) for all robots at once.

    Parameters
    ----------
    pose : (n, 3) x [m], y [m], φ [rad].
    ref_xy : (n, 2) desired position [m].
    ref_phi : (n,) desired heading φ* [rad].
    v_ref : (n, 2) desired velocity v* [m/s].
    e_int : (n, 2) integral of the tracking error e_zi [m·s].
    kp, ti, k, d0, a_v, a_phi : (n,) gains (see :class:`formation_mj.params.LeaderGains`).
    ts : sampling time Ts [s] of eq. (5).
    """
    e = ref_xy - pose[:, :2]
    e_norm = np.hypot(e[:, 0], e[:, 1])
    d = dead_zone(v_ref, d0, k)
    active = e_norm > d
    scale = np.where(active, kp * (1.0 - d / np.where(active, e_norm, 1.0)), 0.0)
    dv = scale[:, None] * (e + e_int / ti[:, None])
    v_z = v_ref + dv
    speed = np.hypot(v_z[:, 0], v_z[:, 1])
    phi_z = np.arctan2(v_z[:, 1], v_z[:, 0])
    target = np.where(active, phi_z, ref_phi)
    dphi = wrap(target - pose[:, 2]) / ts
    w_l = a_v * speed - a_phi * dphi
    w_r = a_v * speed + a_phi * dphi
    return TTCOutput(w_l, w_r, e, active, v_z, dphi, d)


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
    grow = out.active & ~saturated
    return e_int + np.where(grow[:, None], out.error * dt, 0.0)


def scheduled_kp(d_min: np.ndarray, kp_min: np.ndarray, kp_max: np.ndarray,
                 d_c1: np.ndarray, d_c2: np.ndarray) -> np.ndarray:
    """Followers' distance-scheduled Kp, eq. (11).

    Kp = Kp_max for d_min <= d_c1, Kp_min for d_min >= d_c2 and linear in
    between, d_min = min(d_TO, d_TV) [m].
    """
    frac = np.clip((d_min - d_c1) / (d_c2 - d_c1), 0.0, 1.0)
    return kp_max + (kp_min - kp_max) * frac
