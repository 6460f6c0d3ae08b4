"""One control step for every robot, compiled: the closed loop's hot path.

:func:`control_step` chains the paper's controllers exactly as
:mod:`formation_mj.simulation` describes them, for all robots in one call:

1. the realised leader path grows (:func:`~formation_mj.control.references.path_append`);
2. nearest obstacle per robot, eq. (6) (grid index, exact);
3. the switching logic (:func:`~formation_mj.control.switching.switch_update`)
   sets the slots (p_i, q_i); the followers' references come from eq. (2), their
   desired velocities from its backward difference;
4. nearest robot per robot with its closing velocity, eq. (7); the followers'
   scheduled Kp, eq. (11);
5. TTC, eqs. (3)-(5); OAC and VAC, Tables 1-2 (only inside the activation
   distances, where a rule can fire); CC, eqs. (8)-(9); saturation;
   anti-windup;
6. the row of the record.

Every equation lives in its own module as a scalar compiled function
(``ttc_one``, ``cc_weights_one``, ``mamdani_one``, ...) that the module's numpy
API and the tests call as well; this module only composes them, so the loop
costs one Python call per control step instead of a few hundred numpy calls
(issue 5). It never imports mujoco.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from formation_mj.control.cosic2013.combined import cc_weights_one, combine_one, saturate_one
from formation_mj.control.cosic2013.fuzzy import mamdani_one
from formation_mj.control.cosic2013.ttc import integrate_one, scheduled_kp_one, ttc_one
from formation_mj.control.neighbours import nearest_obstacles_into, nearest_robots_into
from formation_mj.control.references import path_append, slot_pose_one
from formation_mj.control.switching import LAM, switch_update
from formation_mj.world.geometry import wrap1

#: Per-robot time series recorded at every control step, shape (steps, robots),
#: in the order of the record's first axis (see :class:`formation_mj.simulation.Record`).
SERIES: tuple[str, ...] = (
    "x", "y", "phi", "ref_x", "ref_y", "ref_phi", "cmd_left", "cmd_right",
    "wheel_left", "wheel_right", "k1", "k2", "k3", "kp", "dw_oac", "dw_vac",
    "tracking_error", "d_to", "d_tv", "formation_x", "formation_y",
)

#: Rows of the per-robot gain table passed to :func:`control_step` (row 0 of
#: each column is the leader): see :class:`formation_mj.scenario.params.LeaderGains` and
#: ``FollowerGains``; ``wmax`` is the wheel limit read from the model [rad/s],
#: ``footprint`` the bumper radius [m].
GAIN_ROWS: tuple[str, ...] = (
    "ti", "k", "d0", "a_v", "a_phi", "k_oac", "k_vac", "k1_min", "k2_max", "k3_max",
    "d_ko", "d_kv", "wmax", "footprint",
)
(_TI, _K, _D0, _AV, _APHI, _KOAC, _KVAC, _K1MIN, _K2MAX, _K3MAX, _DKO, _DKV, _WMAX,
 _FP) = range(len(GAIN_ROWS))
(_X, _Y, _PHI, _RX, _RY, _RPHI, _CL, _CR, _WL, _WR, _K1, _K2, _K3, _KP, _DWO, _DWV, _ERR,
 _DTO, _DTV, _FX, _FY) = range(len(SERIES))


@njit(cache=True)
def control_step(
    k: int, h: float, meas: np.ndarray, truth: np.ndarray, wheels: np.ndarray, noisy: bool,
    lead_xy: np.ndarray, lead_phi: np.ndarray, lead_vel: np.ndarray, lead_sigma: np.ndarray,
    path_s: np.ndarray, path_xy: np.ndarray, path_phi: np.ndarray, path_count: np.ndarray,
    heading0: np.ndarray, min_step: float,
    switch: tuple, obstacles: tuple,
    oac_leader: tuple, oac_followers: tuple, vac: tuple,
    gains: np.ndarray, kp_schedule: np.ndarray, policy: int,
    e_int: np.ndarray, kp: np.ndarray, prev_meas: np.ndarray, prev_ref: np.ndarray,
    scratch: np.ndarray, cmd: np.ndarray,
    rows: np.ndarray, saturated: np.ndarray, convoy: np.ndarray,
) -> bool:
    """Advance every controller by one control period and record row ``k``.

    Parameters
    ----------
    k : control step index; ``h`` the control period Ts [s].
    meas : (n, 3) measured poses x, y [m], φ [rad] (what the controllers see).
    truth : (n, 3) true poses (recorded; with ``noisy`` also the recorded
        tracking error and gaps are the true ones).
    wheels : (n, 2) actual wheel speeds [rad/s] (recorded).
    lead_xy, lead_phi, lead_vel, lead_sigma : the leader's planned reference
        at every step: (steps, 2) [m], (steps,) [rad], (steps, 2) [m/s],
        (steps,) arc length [m].
    path_s, path_xy, path_phi, path_count, heading0, min_step : the arrays of
        :class:`~formation_mj.control.references.LeaderPath` (updated in place).
    switch : the arguments of :func:`switch_update` from ``p_form`` to
        ``state`` (:meth:`FormationSwitch.kernel_args`).
    obstacles : :attr:`formation_mj.world.geometry.ObstacleIndex.tables`.
    oac_leader, oac_followers, vac : ``tables`` of the fuzzy controllers.
    gains : (len(GAIN_ROWS), n) per-robot gains and limits.
    kp_schedule : [Kp_min, Kp_max, d_c1, d_c2] of the followers, eq. (11).
    policy : saturation policy code (``SATURATION_POLICIES``).
    e_int, kp, prev_meas, prev_ref : controller state, updated in place:
        (n, 2) TTC integral [m·s], (n,) Kp [1/s], (n, 3) last measured poses,
        (nf + 1, 2) last follower references [m] (row nf: 1 once set).
    scratch : (12, n) work space.
    cmd : (n, 2) output wheel commands [rad/s] after saturation.
    rows, saturated, convoy : the record (len(SERIES), steps, n), (steps, n),
        (steps,), row ``k`` written.

    Returns
    -------
    True if the formation/convoy mode switched on this step.
    """
    n = meas.shape[0]
    nf = n - 1
    fp = gains[_FP]
    path_append(path_s, path_xy, path_phi, path_count, meas[0, 0], meas[0, 1], meas[0, 2],
                min_step)
    count = path_count[0]
    s_now = path_s[count - 1]
    # Eq. (6).
    to_gap, to_bearing = scratch[0], scratch[1]
    to_index = np.empty(n, np.int64)
    nearest_obstacles_into(meas, fp, obstacles, to_gap, to_bearing, to_index)
    # References: the leader's from the plan, the followers' from eq. (2).
    p_now, q_now = scratch[2, :nf], scratch[3, :nf]
    (p_form, q_form, p_convoy, clear, reach, slot_reach, sw_tables, plan_s, plan_next,
     ramp, lookahead, hold, enabled, last_blocked, sw_state) = switch
    switched = switch_update(meas[0, 0], meas[0, 1], meas[0, 2], s_now, lead_sigma[k],
                             to_gap[0] + fp[0], p_form, q_form, p_convoy, clear, reach,
                             slot_reach, sw_tables, plan_s, plan_next, ramp, lookahead,
                             hold, enabled, last_blocked, sw_state, p_now, q_now)
    ref = np.empty((n, 3))
    v_ref = np.empty((n, 2))
    ref[0, 0], ref[0, 1], ref[0, 2] = lead_xy[k, 0], lead_xy[k, 1], lead_phi[k]
    v_ref[0, 0], v_ref[0, 1] = lead_vel[k, 0], lead_vel[k, 1]
    have_prev = prev_ref[nf, 0] == 1.0
    for i in range(nf):
        x, y, phi = slot_pose_one(path_s, path_xy, path_phi, count, heading0[0], heading0[1],
                                  s_now, p_now[i], q_now[i])
        ref[i + 1, 0], ref[i + 1, 1], ref[i + 1, 2] = x, y, phi
        if have_prev:
            v_ref[i + 1, 0] = (x - prev_ref[i, 0]) / h
            v_ref[i + 1, 1] = (y - prev_ref[i, 1]) / h
        else:
            v_ref[i + 1, 0] = v_ref[i + 1, 1] = 0.0
        prev_ref[i, 0], prev_ref[i, 1] = x, y
        fx, fy, _ = slot_pose_one(path_s, path_xy, path_phi, count, heading0[0], heading0[1],
                                  s_now, p_form[i], q_form[i])
        rows[_FX, k, i + 1], rows[_FY, k, i + 1] = fx, fy
    prev_ref[nf, 0] = 1.0
    # Eq. (7): velocities from the measured poses' backward difference.
    vel = np.empty((n, 2))
    for i in range(n):
        vel[i, 0] = (meas[i, 0] - prev_meas[i, 0]) / h
        vel[i, 1] = (meas[i, 1] - prev_meas[i, 1]) / h
    prev_meas[:] = meas
    tv_gap, tv_bearing, tv_closing = scratch[4], scratch[5], scratch[6]
    tv_index = np.empty(n, np.int64)
    nearest_robots_into(meas, vel, fp, tv_gap, tv_bearing, tv_index, tv_closing)
    for i in range(1, n):  # eq. (11)
        kp[i] = scheduled_kp_one(min(to_gap[i], tv_gap[i]), kp_schedule[0], kp_schedule[1],
                                 kp_schedule[2], kp_schedule[3])
    for i in range(n):
        w_lt, w_dt, e_x, e_y, active, _, _, _, _ = ttc_one(
            meas[i, 0], meas[i, 1], meas[i, 2], ref[i, 0], ref[i, 1], ref[i, 2], v_ref[i, 0],
            v_ref[i, 1], e_int[i, 0], e_int[i, 1], kp[i], gains[_TI, i], gains[_K, i],
            gains[_D0, i], gains[_AV, i], gains[_APHI, i], h)
        # OAC / VAC: no rule fires beyond the activation distance (output 0).
        dw_oac = 0.0
        if to_gap[i] < gains[_DKO, i]:
            table = oac_leader if i == 0 else oac_followers
            dw_oac = mamdani_one(table, to_gap[i], to_bearing[i], 0.0)
        d_tv = np.inf if i == 0 else tv_gap[i]  # the leader has no VAC (paper §4)
        dw_vac = 0.0
        if d_tv < gains[_DKV, i]:
            dw_vac = mamdani_one(vac, tv_gap[i], tv_bearing[i], tv_closing[i])
        dw_oac *= gains[_KOAC, i]
        dw_vac *= gains[_KVAC, i]
        k1, k2, k3 = cc_weights_one(to_gap[i], d_tv, gains[_K1MIN, i], gains[_K2MAX, i],
                                    gains[_K3MAX, i], gains[_DKO, i], gains[_DKV, i])
        w_l, w_r = combine_one(w_lt, w_dt, dw_oac, dw_vac, k1, k2, k3)
        w_l, w_r, sat = saturate_one(w_l, w_r, gains[_WMAX, i], policy)
        e_int[i, 0], e_int[i, 1] = integrate_one(e_int[i, 0], e_int[i, 1], e_x, e_y, active,
                                                 sat, h)
        cmd[i, 0], cmd[i, 1] = w_l, w_r
        r = rows[:, k, i]
        r[_X], r[_Y], r[_PHI] = truth[i, 0], truth[i, 1], truth[i, 2]
        r[_RX], r[_RY], r[_RPHI] = ref[i, 0], ref[i, 1], wrap1(ref[i, 2])
        r[_CL], r[_CR], r[_WL], r[_WR] = w_l, w_r, wheels[i, 0], wheels[i, 1]
        r[_K1], r[_K2], r[_K3], r[_KP] = k1, k2, k3, kp[i]
        r[_DWO], r[_DWV] = dw_oac, dw_vac
        r[_ERR] = np.hypot(e_x, e_y)
        r[_DTO], r[_DTV] = to_gap[i], tv_gap[i]
        saturated[k, i] = sat
    rows[_FX, k, 0], rows[_FY, k, 0] = truth[0, 0], truth[0, 1]
    if noisy:
        # The record holds the truth; the controllers saw the measurement.
        nearest_obstacles_into(truth, fp, obstacles, to_gap, to_bearing, to_index)
        nearest_robots_into(truth, vel, fp, tv_gap, tv_bearing, tv_index, tv_closing)
        for i in range(n):
            rows[_ERR, k, i] = np.hypot(ref[i, 0] - truth[i, 0], ref[i, 1] - truth[i, 1])
            rows[_DTO, k, i] = to_gap[i]
            rows[_DTV, k, i] = tv_gap[i]
    convoy[k] = sw_state[LAM]
    return switched
