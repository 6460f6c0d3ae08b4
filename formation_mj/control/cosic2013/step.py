"""One control step of the paper's controllers for every robot, compiled: the hot path.

:func:`control_step` chains the paper's controllers for all robots in one
call (Ćosić et al. 2013):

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
6. this step's outputs: wheel commands, references, the declared signals
   (:data:`SIGNALS`) and the mode.

Every equation lives in its own module as a scalar compiled function
(``ttc_one``, ``cc_weights_one``, ``mamdani_one``, ...) that the module's numpy
API and the tests call as well; this module only composes them, so the loop
costs one Python call per control step instead of a few hundred numpy calls.
The arguments are named bundles (``typing.NamedTuple``, which numba takes in
nopython mode): a new gain is one field of :class:`Gains`. It never imports
mujoco.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from formation_mj.control.cosic2013.combined import cc_weights_one, combine_one, saturate_one
from formation_mj.control.cosic2013.fuzzy import MamdaniTables, mamdani_one
from formation_mj.control.cosic2013.ttc import integrate_one, scheduled_kp_one, ttc_one
from formation_mj.control.interface import Signal
from formation_mj.control.neighbours import (
    nearest_obstacles_into,
    nearest_robots_into,
    nearest_robots_seen_into,
)
from formation_mj.control.references import PathState, path_append_state, slot_pose_state
from formation_mj.control.switching import SwitchTables, blend, switch_tables, switch_update
from formation_mj.world.geometry import GridTables

#: The per-robot signals the step writes, in the order of ``out.signals``' rows.
SIGNALS: tuple[Signal, ...] = (
    Signal("k1", "1", "CC weight of the TTC, K1 of eq. (9)", "CC weights K1 K2 K3 (eq. 9)"),
    Signal("k2", "1", "CC weight of the OAC, K2 of eq. (9)", "CC weights K1 K2 K3 (eq. 9)"),
    Signal("k3", "1", "CC weight of the VAC, K3 of eq. (9)", "CC weights K1 K2 K3 (eq. 9)"),
    Signal("kp", "1/s", "TTC proportional gain Kp (eq. 11 for followers)", "Kp (eq. 11)"),
    Signal("dw_oac", "rad/s", "OAC correction K_OAC·Δω'_OAC, eq. (6)",
           "OAC / VAC corrections (eqs. 6-7)"),
    Signal("dw_vac", "rad/s", "VAC correction K_VAC·Δω'_VAC, eq. (7)",
           "OAC / VAC corrections (eqs. 6-7)"),
    Signal("oac_term", "rad/s", "what the OAC adds to the wheels, K2·Δω_OAC of eq. (8)",
           "wheel terms of eq. (8)"),
    Signal("vac_term", "rad/s", "what the VAC adds to the wheels, K3·Δω_VAC of eq. (8)",
           "wheel terms of eq. (8)"),
    Signal("convoy", "1", "switching blend λ: 0 formation, 1 convoy (paper §5)",
           "formation (0) / convoy (1) blend"),
)
(_K1, _K2, _K3, _KP, _DWO, _DWV, _OAC, _VAC, _LAM) = range(len(SIGNALS))


class Gains(NamedTuple):
    """Per-robot gains and limits (n,), row 0 the leader (eqs. 3-11).

    Attributes
    ----------
    ti, k, d0, a_v, a_phi : TTC (eqs. 3-4): Ti [s], k [s/m], d0 [m], a_v [rad/m], a_phi.
    ts : the T_s of eq. (5) [s].
    k_oac, k_vac : OAC / VAC gains [rad/s] (the leader's K_VAC is 0).
    k1_min, k2_max, k3_max : CC weight limits, eq. (9).
    d_ko, d_kv : OAC / VAC activation distances [m].
    wmax : wheel speed limit from the model [rad/s].
    footprint : the distance the controllers subtract for a robot [m].
    deriv_alpha : the first-order filter's weight of a new backward difference
        in v* (eq. 2) and the velocities of eq. (7), h/(τ+h); 1 = the plain
        difference (the paper's reading).
    """

    ti: np.ndarray
    k: np.ndarray
    d0: np.ndarray
    a_v: np.ndarray
    a_phi: np.ndarray
    ts: np.ndarray
    k_oac: np.ndarray
    k_vac: np.ndarray
    k1_min: np.ndarray
    k2_max: np.ndarray
    k3_max: np.ndarray
    d_ko: np.ndarray
    d_kv: np.ndarray
    wmax: np.ndarray
    footprint: np.ndarray
    deriv_alpha: np.ndarray


class KpSchedule(NamedTuple):
    """The followers' Kp schedule of eq. (11): [1/s], [1/s], [m], [m]."""

    kp_min: float
    kp_max: float
    d_c1: float
    d_c2: float


class Fuzzy(NamedTuple):
    """The three fuzzy controllers' tables (:class:`MamdaniTables`)."""

    oac_leader: MamdaniTables
    oac_followers: MamdaniTables
    vac: MamdaniTables


class LeaderReference(NamedTuple):
    """The leader's planned reference at every control step.

    Attributes
    ----------
    xy : (steps, 2) position [m]; phi : (steps,) heading [rad];
    vel : (steps, 2) velocity [m/s]; sigma : (steps,) arc length [m].
    """

    xy: np.ndarray
    phi: np.ndarray
    vel: np.ndarray
    sigma: np.ndarray


class State(NamedTuple):
    """The controllers' state, updated in place.

    Attributes
    ----------
    e_int : (n, 2) TTC integral e_zi [m·s].
    kp : (n,) Kp [1/s].
    prev_meas : (n, 3) last measured poses (the velocities of eq. 7).
    prev_ref : (nf + 1, 2) last follower references [m] (row nf: 1 once set).
    scratch : (7, n) work space.
    vel : (n, 2) the velocities of eq. (7) [m/s] (filtered, with ``deriv_alpha`` < 1).
    v_ref : (n, 2) the followers' v* of eq. (2) [m/s] (row 0 unused).
    """

    e_int: np.ndarray
    kp: np.ndarray
    prev_meas: np.ndarray
    prev_ref: np.ndarray
    scratch: np.ndarray
    vel: np.ndarray
    v_ref: np.ndarray


class Perceived(NamedTuple):
    """What perception gives the controllers instead of the truth or the map (``[sensing]``).

    Attributes
    ----------
    use : (2,) [obstacles from the scan, neighbours from the radio], 1 or 0.
    gap, bearing : (n,) eq. (6)'s d_TO [m] and angle [rad] from the scan, if ``use[0]``.
    received, received_velocity, received_stamp : (n, 3), (n, 2), (n,) the
        robots' states as received over the radio (pose x, y [m], φ [rad],
        velocity [m/s], the step each was taken at), if ``use[1]``.
    others : (n, 3) scratch: the received poses extrapolated to now.
    leader_stamp : (1,) the stamp of the leader state last added to eq. (2)'s path.
    """

    use: np.ndarray
    gap: np.ndarray
    bearing: np.ndarray
    received: np.ndarray
    received_velocity: np.ndarray
    received_stamp: np.ndarray
    others: np.ndarray
    leader_stamp: np.ndarray


class Output(NamedTuple):
    """The arrays of a :class:`~formation_mj.control.interface.StepOutput`."""

    cmd: np.ndarray
    saturated: np.ndarray
    reference: np.ndarray
    signals: np.ndarray
    mode: np.ndarray


class Bundles(NamedTuple):
    """Every argument of :func:`control_step` but the step, period and poses."""

    lead: LeaderReference
    path: PathState
    switch: SwitchTables
    obstacles: GridTables
    fuzzy: Fuzzy
    gains: Gains
    kp_schedule: KpSchedule
    policy: int
    state: State
    out: Output
    perceived: Perceived


@njit(cache=True)
def received_leader(k: int, h: float, path: PathState, perceived: Perceived) -> float:
    """The radio's states for this step: eq. (2)'s path and the VAC's neighbours.

    A leader state that arrived since the last step is added to the realised
    path (the path holds only received leader poses); the leader's current
    arc length is the last sample's plus its advance since, v·age, v its
    received speed along its heading. Every robot's received pose is
    extrapolated at its received velocity over its age into ``others`` (the
    VAC, eq. 7). Returns the leader's arc length s [m].
    """
    rx, rv, stamp, others = (perceived.received, perceived.received_velocity,
                             perceived.received_stamp, perceived.others)
    for i in range(rx.shape[0]):
        age = (k - stamp[i]) * h
        others[i, 0] = rx[i, 0] + rv[i, 0] * age
        others[i, 1] = rx[i, 1] + rv[i, 1] * age
        others[i, 2] = rx[i, 2]
    if stamp[0] != perceived.leader_stamp[0]:
        path_append_state(path, rx[0, 0], rx[0, 1], rx[0, 2])
        perceived.leader_stamp[0] = stamp[0]
    forward = rv[0, 0] * np.cos(rx[0, 2]) + rv[0, 1] * np.sin(rx[0, 2])
    return path.s[path.count[0] - 1] + forward * (k - stamp[0]) * h


@njit(cache=True)
def step_plain(k: int, h: float, meas: np.ndarray, b: tuple) -> bool:
    """:func:`control_step` with the bundles as plain tuples (``plain(Bundles(...))``).

    What the controller calls from Python each step: numba types plain tuples
    of arrays in its dispatcher's fast path (:func:`~formation_mj.world.geometry.plain`);
    the names are rebuilt here, at no cost once compiled.
    """
    f = b[4]
    return control_step(k, h, meas, LeaderReference(*b[0]), PathState(*b[1]),
                        switch_tables(b[2]), GridTables(*b[3]),
                        Fuzzy(MamdaniTables(*f[0]), MamdaniTables(*f[1]), MamdaniTables(*f[2])),
                        Gains(*b[5]), KpSchedule(*b[6]), b[7], State(*b[8]), Output(*b[9]),
                        Perceived(*b[10]))


@njit(cache=True)
def control_step(k: int, h: float, meas: np.ndarray, lead: LeaderReference, path: PathState,
                 switch: SwitchTables, obstacles: GridTables, fuzzy: Fuzzy, gains: Gains,
                 kp_schedule: KpSchedule, policy: int, state: State, out: Output,
                 perceived: Perceived) -> bool:
    """Advance every controller by one control period and write ``out``.

    Parameters
    ----------
    k : control step index; ``h`` the control period [s].
    meas : (n, 3) measured poses x, y [m], φ [rad] (what the controllers see).
    lead : the leader's planned reference at every step.
    path : the realised leader path (appended in place).
    switch : the formation/convoy switching (updated in place).
    obstacles : the obstacles' grid index.
    fuzzy, gains, kp_schedule : the controllers.
    policy : saturation policy code (``SATURATION_POLICIES``).
    state : updated in place.
    out : this step's wheel commands (n, 2) [rad/s] after saturation, the
        saturated flags, references (n, 3), the signals (:data:`SIGNALS`
        rows) and the mode (0 formation, 1 ramp, 2 convoy).
    perceived : the nearest obstacle and the neighbours from perception, where
        ``perceived.use`` says so.

    Returns
    -------
    True if the formation/convoy target switched on this step.
    """
    n = meas.shape[0]
    nf = n - 1
    fp = gains.footprint
    e_int, kp, prev_meas, prev_ref, scratch = (state.e_int, state.kp, state.prev_meas,
                                               state.prev_ref, state.scratch)
    sig = out.signals
    radio = perceived.use[1] == 1
    if radio:  # eq. (2) from the leader states received ([sensing] neighbours = "comms")
        s_now = received_leader(k, h, path, perceived)
    else:
        path_append_state(path, meas[0, 0], meas[0, 1], meas[0, 2])
        s_now = path.s[path.count[0] - 1]
    # Eq. (6).
    to_gap, to_bearing = scratch[0], scratch[1]
    if perceived.use[0] == 1:  # from the scan ([sensing] obstacles = "lidar")
        for i in range(n):
            to_gap[i], to_bearing[i] = perceived.gap[i], perceived.bearing[i]
    else:
        to_index = np.empty(n, np.int64)
        nearest_obstacles_into(meas, fp, obstacles, to_gap, to_bearing, to_index)
    # References: the leader's from the plan, the followers' from eq. (2).
    p_now, q_now = scratch[2, :nf], scratch[3, :nf]
    switched = switch_update(meas[0, 0], meas[0, 1], meas[0, 2], s_now, lead.sigma[k],
                             to_gap[0] + fp[0], switch, path, p_now, q_now)
    ref = out.reference
    v_ref, alpha = state.v_ref, gains.deriv_alpha
    ref[0, 0], ref[0, 1], ref[0, 2] = lead.xy[k, 0], lead.xy[k, 1], lead.phi[k]
    v_ref[0, 0], v_ref[0, 1] = lead.vel[k, 0], lead.vel[k, 1]
    have_prev = prev_ref[nf, 0] == 1.0
    for i in range(nf):
        x, y, phi = slot_pose_state(path, s_now, p_now[i], q_now[i])
        ref[i + 1, 0], ref[i + 1, 1], ref[i + 1, 2] = x, y, phi
        if have_prev:
            vx, vy = (x - prev_ref[i, 0]) / h, (y - prev_ref[i, 1]) / h
            a = alpha[i + 1]
            if a < 1.0:  # v* of eq. (2) through the first-order filter
                vx = v_ref[i + 1, 0] + a * (vx - v_ref[i + 1, 0])
                vy = v_ref[i + 1, 1] + a * (vy - v_ref[i + 1, 1])
            v_ref[i + 1, 0], v_ref[i + 1, 1] = vx, vy
        else:
            v_ref[i + 1, 0] = v_ref[i + 1, 1] = 0.0
        prev_ref[i, 0], prev_ref[i, 1] = x, y
    prev_ref[nf, 0] = 1.0
    # Eq. (7): velocities from the measured poses' backward difference.
    vel = state.vel
    for i in range(n):
        vx, vy = (meas[i, 0] - prev_meas[i, 0]) / h, (meas[i, 1] - prev_meas[i, 1]) / h
        if alpha[i] < 1.0:
            vx = vel[i, 0] + alpha[i] * (vx - vel[i, 0])
            vy = vel[i, 1] + alpha[i] * (vy - vel[i, 1])
        vel[i, 0], vel[i, 1] = vx, vy
    prev_meas[:] = meas
    tv_gap, tv_bearing, tv_closing = scratch[4], scratch[5], scratch[6]
    tv_index = np.empty(n, np.int64)
    if radio:
        nearest_robots_seen_into(meas, vel, perceived.others, perceived.received_velocity,
                                 fp, tv_gap, tv_bearing, tv_index, tv_closing)
    else:
        nearest_robots_into(meas, vel, fp, tv_gap, tv_bearing, tv_index, tv_closing)
    for i in range(1, n):  # eq. (11)
        kp[i] = scheduled_kp_one(min(to_gap[i], tv_gap[i]), kp_schedule.kp_min,
                                 kp_schedule.kp_max, kp_schedule.d_c1, kp_schedule.d_c2)
    lam = blend(switch)
    for i in range(n):
        w_lt, w_dt, e_x, e_y, active, _, _, _, _ = ttc_one(
            meas[i, 0], meas[i, 1], meas[i, 2], ref[i, 0], ref[i, 1], ref[i, 2], v_ref[i, 0],
            v_ref[i, 1], e_int[i, 0], e_int[i, 1], kp[i], gains.ti[i], gains.k[i],
            gains.d0[i], gains.a_v[i], gains.a_phi[i], gains.ts[i])
        # OAC / VAC: no rule fires beyond the activation distance (output 0).
        dw_oac = 0.0
        if to_gap[i] < gains.d_ko[i]:
            table = fuzzy.oac_leader if i == 0 else fuzzy.oac_followers
            dw_oac = mamdani_one(table, to_gap[i], to_bearing[i], 0.0)
        d_tv = np.inf if i == 0 else tv_gap[i]  # the leader has no VAC (paper §4)
        dw_vac = 0.0
        if d_tv < gains.d_kv[i]:
            dw_vac = mamdani_one(fuzzy.vac, tv_gap[i], tv_bearing[i], tv_closing[i])
        dw_oac *= gains.k_oac[i]
        dw_vac *= gains.k_vac[i]
        k1, k2, k3 = cc_weights_one(to_gap[i], d_tv, gains.k1_min[i], gains.k2_max[i],
                                    gains.k3_max[i], gains.d_ko[i], gains.d_kv[i])
        w_l, w_r = combine_one(w_lt, w_dt, dw_oac, dw_vac, k1, k2, k3)
        w_l, w_r, sat = saturate_one(w_l, w_r, gains.wmax[i], policy)
        e_int[i, 0], e_int[i, 1] = integrate_one(e_int[i, 0], e_int[i, 1], e_x, e_y, active,
                                                 sat, h)
        out.cmd[i, 0], out.cmd[i, 1] = w_l, w_r
        out.saturated[i] = sat
        sig[_K1, i], sig[_K2, i], sig[_K3, i], sig[_KP, i] = k1, k2, k3, kp[i]
        sig[_DWO, i], sig[_DWV, i] = dw_oac, dw_vac
        sig[_OAC, i], sig[_VAC, i] = k2 * dw_oac, k3 * dw_vac
        sig[_LAM, i] = lam
    out.mode[0] = 0 if lam <= 0.0 else (2 if lam >= 1.0 else 1)
    return switched
