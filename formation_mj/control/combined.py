"""Combined controller, CC (eqs. 8-9), and wheel saturation.

    ω_L = K1 ω_Lt - K2 Δω_OAC - K3 Δω_VAC                      (eq. 8)
    ω_D = K1 ω_Dt + K2 Δω_OAC + K3 Δω_VAC

    K1 = min( min(1, (1 - K1_min) d_TO/d_kO + K1_min),
              min(1, (1 - K1_min) d_TV/d_kV + K1_min) )         (eq. 9)
    K2 = max(0, K2_max - K2_max d_TO/d_kO)
    K3 = max(0, K3_max - K3_max d_TV/d_kV)

**Choice**: gaps are clipped at 0 before eq. (9), so a penetrating robot
keeps K1 = K1_min instead of a smaller or negative tracking weight. The
leader has no VAC: pass ``d_tv = inf`` and ``k3_max = 0``.
"""

from __future__ import annotations

import numpy as np


def cc_weights(d_to: np.ndarray, d_tv: np.ndarray, k1_min: np.ndarray, k2_max: np.ndarray,
               k3_max: np.ndarray, d_ko: np.ndarray,
               d_kv: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Weights (K1, K2, K3) of eq. (9), each shape (n,).

    Parameters
    ----------
    d_to, d_tv : (n,) gaps to the nearest obstacle / robot [m] (inf = none).
    k1_min, k2_max, k3_max : (n,) weight limits.
    d_ko, d_kv : (n,) activation distances [m].
    """
    to = np.maximum(d_to, 0.0)
    tv = np.maximum(d_tv, 0.0)
    k1 = np.minimum(np.minimum(1.0, (1.0 - k1_min) * to / d_ko + k1_min),
                    np.minimum(1.0, (1.0 - k1_min) * tv / d_kv + k1_min))
    # max(0, K_max - K_max d/d_k) written as K_max max(0, 1 - d/d_k): same
    # value, and 0 (not nan) for an absent object (d = inf).
    k2 = k2_max * np.maximum(0.0, 1.0 - to / d_ko)
    k3 = k3_max * np.maximum(0.0, 1.0 - tv / d_kv)
    return k1, k2, k3


def combine(w_lt: np.ndarray, w_dt: np.ndarray, dw_oac: np.ndarray, dw_vac: np.ndarray,
            k1: np.ndarray, k2: np.ndarray, k3: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Wheel commands (ω_L, ω_D) [rad/s] of eq. (8)."""
    turn = k2 * dw_oac + k3 * dw_vac
    return k1 * w_lt - turn, k1 * w_dt + turn


def saturate(w_l: np.ndarray, w_r: np.ndarray, w_max: np.ndarray,
             policy: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Limit wheel commands to ±w_max [rad/s].

    ``"clip"`` clips each wheel (a motor driver); ``"scale"`` divides both by
    max(1, max(|ω_L|, |ω_D|)/w_max), keeping the commanded curvature.
    Returns (ω_L, ω_D, saturated) where ``saturated`` flags robots with a
    command beyond its limit (the TTC integral freezes for them).
    """
    peak = np.maximum(np.abs(w_l), np.abs(w_r))
    saturated = peak > w_max
    if policy == "clip":
        return np.clip(w_l, -w_max, w_max), np.clip(w_r, -w_max, w_max), saturated
    if policy == "scale":
        f = np.maximum(1.0, peak / w_max)
        return w_l / f, w_r / f, saturated
    raise ValueError(f"unknown saturation policy {policy!r} (expected 'clip' or 'scale')")
