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

from collections.abc import Mapping
from types import MappingProxyType

import numpy as np
from numba import njit

#: Saturation policies by name, as the compiled kernels take them (read-only).
SATURATION_POLICIES: Mapping[str, int] = MappingProxyType({"clip": 0, "scale": 1})


@njit(cache=True)
def cc_weights_one(d_to: float, d_tv: float, k1_min: float, k2_max: float, k3_max: float,
                   d_ko: float, d_kv: float) -> tuple[float, float, float]:
    """(K1, K2, K3) of eq. (9) for one robot (see :func:`cc_weights`)."""
    to = max(d_to, 0.0)
    tv = max(d_tv, 0.0)
    k1 = min(min(1.0, (1.0 - k1_min) * to / d_ko + k1_min),
             min(1.0, (1.0 - k1_min) * tv / d_kv + k1_min))
    # max(0, K_max - K_max d/d_k) written as K_max max(0, 1 - d/d_k): same
    # value, and 0 (not nan) for an absent object (d = inf).
    k2 = k2_max * max(0.0, 1.0 - to / d_ko)
    k3 = k3_max * max(0.0, 1.0 - tv / d_kv)
    return k1, k2, k3


@njit(cache=True)
def combine_one(w_lt: float, w_dt: float, dw_oac: float, dw_vac: float, k1: float,
                k2: float, k3: float) -> tuple[float, float]:
    """(ω_L, ω_D) [rad/s] of eq. (8) for one robot."""
    turn = k2 * dw_oac + k3 * dw_vac
    return k1 * w_lt - turn, k1 * w_dt + turn


@njit(cache=True)
def saturate_one(w_l: float, w_r: float, w_max: float,
                 policy: int) -> tuple[float, float, bool]:
    """Limit one robot's wheel commands to ±w_max [rad/s] (see :func:`saturate`).

    ``policy`` is :data:`SATURATION_POLICIES` ``["clip"]`` or ``["scale"]``.
    """
    peak = max(abs(w_l), abs(w_r))
    saturated = peak > w_max
    if policy == 0:
        return min(max(w_l, -w_max), w_max), min(max(w_r, -w_max), w_max), saturated
    f = max(1.0, peak / w_max)
    return w_l / f, w_r / f, saturated


def _per_robot(*arrays: np.ndarray) -> list[np.ndarray]:
    return [np.ravel(a) for a in np.broadcast_arrays(*(np.asarray(a, dtype=float)
                                                        for a in arrays))]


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
    rows = _per_robot(d_to, d_tv, k1_min, k2_max, k3_max, d_ko, d_kv)
    out = np.array([cc_weights_one(*v) for v in zip(*rows, strict=True)]).reshape(-1, 3)
    return out[:, 0].copy(), out[:, 1].copy(), out[:, 2].copy()


def combine(w_lt: np.ndarray, w_dt: np.ndarray, dw_oac: np.ndarray, dw_vac: np.ndarray,
            k1: np.ndarray, k2: np.ndarray, k3: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Wheel commands (ω_L, ω_D) [rad/s] of eq. (8)."""
    rows = _per_robot(w_lt, w_dt, dw_oac, dw_vac, k1, k2, k3)
    out = np.array([combine_one(*v) for v in zip(*rows, strict=True)]).reshape(-1, 2)
    return out[:, 0].copy(), out[:, 1].copy()


def saturate(w_l: np.ndarray, w_r: np.ndarray, w_max: np.ndarray,
             policy: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Limit wheel commands to ±w_max [rad/s].

    ``"clip"`` clips each wheel (a motor driver); ``"scale"`` divides both by
    max(1, max(|ω_L|, |ω_D|)/w_max), keeping the commanded curvature.
    Returns (ω_L, ω_D, saturated) where ``saturated`` flags robots with a
    command beyond its limit (the TTC integral freezes for them).
    """
    if policy not in SATURATION_POLICIES:
        raise ValueError(f"unknown saturation policy {policy!r} (expected 'clip' or 'scale')")
    code = SATURATION_POLICIES[policy]
    rows = _per_robot(w_l, w_r, w_max)
    res = [saturate_one(a, b, c, code) for a, b, c in zip(*rows, strict=True)]
    return (np.array([r[0] for r in res]), np.array([r[1] for r in res]),
            np.array([r[2] for r in res], dtype=bool))
