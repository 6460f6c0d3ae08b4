"""``orca``: Optimal Reciprocal Collision Avoidance as a baseline formation controller.

Every robot is an ORCA agent (van den Berg, Guy, Lin and Manocha,
"Reciprocal n-Body Collision Avoidance", ISRR 2009 / STAR 70, 2011) solved by
RVO2 through its ``pyrvo`` bindings (the library IR-SIM uses). The
differential-drive robots track ORCA's holonomic velocities as NH-ORCA does
(Alonso-Mora, Breitenmoser, Rufli, Beardsley and Siegwart, "Optimal
Reciprocal Collision Avoidance for Multiple Non-Holonomic Robots", DARS
2010). Per control step, for all robots:

1. **References.** The leader's is the plan at time t (Ćosić et al. 2013's
   virtual leader); the followers' are their eq. (2) slots on the realised
   leader path (:class:`~formation_mj.control.references.LeaderPath`,
   :func:`~formation_mj.control.references.slot_pose_one`, as ``cosic2013``),
   with the formation ↔ convoy switching of §5
   (:mod:`formation_mj.control.switching`) unless ``switching = false``.
2. **Preferred velocity** (holonomic, [m/s]): feed-forward plus a
   proportional pull toward the reference point, clamped to the agent's
   maximum speed::

       u_pref = v* + k_p (p* - p),   |u_pref| <= v_max = f_v · r · ω_max

   v* is the plan's velocity for the leader and the backward difference of
   the slot over one control period for a follower.
3. **ORCA.** RVO2 gets every agent's *measured* position and its velocity
   estimated from the wheel speeds (v = r (ω_L + ω_R) / 2 along the measured
   heading: exact on the ideal plant, and free of the 1/T_s amplification
   that differencing a noisy measured position would add), its preferred
   velocity; one ``do_step()``; the new velocity u is read back. RVO2 keeps
   no other state from step to step (positions and velocities are set anew
   each step), so the result is a function of the inputs: deterministic
   (RVO2 is built without OpenMP here; the tests compare runs byte for byte).
4. **Holonomic → differential drive (NH-ORCA).** Each agent's ORCA radius is
   the footprint plus a safety margin plus the tracking-error bound ε, so a
   robot that stays within ε of the holonomic trajectory p + u t keeps
   ORCA's guarantee. With heading error θ = wrap(atan2(u) - φ), the robot
   turns at ω = θ / T (T = 1 / ``heading_gain``) while driving at the speed
   that minimises its distance to p + u T at t = T (NH-ORCA's arc-then-line
   trajectory); the largest tracking error is then reached at t = T::

       v = |u| · θ sin θ / (2 (1 - cos θ))        (→ |u| as θ → 0)
       ω = θ / T
       ε(θ, |u|) = |u| T |sin(θ / 2)|

   and |u| is shrunk along its direction to ε / (T |sin(θ/2)|) where it
   exceeds that (the velocities NH-ORCA allows). **Deviation**: NH-ORCA adds
   that limit as constraints of ORCA's linear program; pyrvo exposes no way
   to, so it is applied after the program (a shrunk velocity stays in the
   ORCA set whenever 0 is in it). Wheels: ω_R = (v + b ω) / r,
   ω_L = (v - b ω) / r; if one exceeds ω_max both are scaled by the same
   factor (the curvature is kept, the turn takes longer than T and the ε
   bound is loosened: the step is flagged ``saturated``). Below
   ``stop_speed`` the robot stops (no turning on the spot at its reference).

**Why NH-ORCA and not a heading controller** (v = |u| cos θ, ω = k θ): both
turn at a rate proportional to θ, but NH-ORCA comes with a bound on how far
the robot strays from the velocity ORCA chose, which the radius absorbs;
its forward speed also stays positive up to θ = π (cos θ would stop the
robot at θ = π/2 and drive it backwards beyond).

**Obstacles**: each cylinder is a regular polygon of ``obstacle_sides``
sides, vertices counter-clockwise (as RVO2 requires for a solid obstacle)
at angles 2π k / m, circumradius (R + δ) / cos(π / m): every edge is then
tangent to the circle of radius R + δ, so the polygon encloses the cylinder
(its apothem is R + δ); δ = 1 µm + 2.5e-7 · (|c_x| + |c_y| + 2R) covers
RVO2's float32 rounding of the vertices. The polygon sticks out by at most
(R + δ)(1 / cos(π/m) - 1) beyond the circle (1.9 % of R at m = 16).

**Cost**: pyrvo is called per agent (three setters and three getters per
robot per step, about 0.2-0.5 µs each) around one ``do_step()``; everything
else is two compiled calls per step (:func:`preferred_velocities`,
:func:`nh_orca_wheels`). Measured (2 shared x86_64 cores, median µs per
control step, best of three, on the bench's N-robot scene with 2N obstacles
of 16 sides, ideal plant): N = 3: 25 (pyrvo calls 10, ``do_step`` 3);
N = 30: 155 (pyrvo calls 62, ``do_step`` 63); N = 100: about 610 (pyrvo
calls about 230, ``do_step`` about 270); cosic2013: 27 / 66 / 202. It
never imports mujoco; pyrvo is imported at :meth:`Orca.reset`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any, ClassVar

import numpy as np
from numba import njit

from formation_mj.control.interface import (
    ControlSetup,
    Observation,
    RobotMetric,
    Signal,
    StepOutput,
)
from formation_mj.control.references import (
    LeaderPath,
    PathState,
    path_append_state,
    slot_pose_one,
)
from formation_mj.control.switching import (
    FormationSwitch,
    blend,
    switch_tables,
    switch_update,
)
from formation_mj.scenario.validation import (
    Invalid,
    boolean,
    fraction,
    nonneg,
    positive,
    table,
    type_name,
)
from formation_mj.world.geometry import plain, wrap1

#: The per-robot signals the step writes, in the order of ``out.signals``' rows.
SIGNALS: tuple[Signal, ...] = (
    Signal("pref_speed", "m/s", "preferred speed |u_pref| = |v* + k_p (p* - p)|, clamped",
           "ORCA speeds [m/s]"),
    Signal("orca_speed", "m/s", "speed of ORCA's new holonomic velocity |u|",
           "ORCA speeds [m/s]"),
    Signal("drive_speed", "m/s", "forward speed v commanded to the wheels (NH-ORCA, limited)",
           "ORCA speeds [m/s]"),
    Signal("orca_change", "m/s", "|u_pref - u|: how far ORCA moved the preferred velocity",
           "ORCA correction [m/s]"),
    Signal("heading_error", "rad", "θ = wrap(atan2(u) - φ), the heading error NH-ORCA turns out",
           "heading error [rad]"),
    Signal("nh_scale", "1", "|u| kept by NH-ORCA's ε bound (1 = trackable as chosen)",
           "NH-ORCA tracking limit"),
    Signal("orca_neighbors", "1", "other agents in RVO2's neighbour set",
           "ORCA neighbours"),
    Signal("orca_obstacles", "1", "obstacle edges in RVO2's neighbour set",
           "ORCA neighbours"),
    Signal("convoy", "1", "switching blend λ: 0 formation, 1 convoy (Ćosić et al. 2013, §5)",
           "formation (0) / convoy (1) blend"),
)
(_PREF, _ORCA, _DRIVE, _CHANGE, _HEAD, _NH, _NBR, _OBS, _LAM) = range(len(SIGNALS))
#: Two scratch rows after the signals: u_pref (x, y) [m/s], for :func:`nh_orca_wheels`.
_UPX, _UPY = len(SIGNALS), len(SIGNALS) + 1
#: Largest number of polygon sides accepted for an obstacle.
MAX_SIDES = 1024


@dataclass(frozen=True)
class OrcaConfig:
    """The validated ``[control.orca]`` table (units in brackets).

    Attributes
    ----------
    neighbor_dist : RVO2 neighbour search radius, centre to centre [m], > 0.
    max_neighbors : most agents RVO2 considers per agent, >= 1.
    time_horizon : ORCA time horizon τ against other agents [s], > 0.
    time_horizon_obst : ORCA time horizon against obstacles [s], > 0.
    safety_margin : padding added to every footprint radius in ORCA [m], >= 0.
    tracking_error : NH-ORCA's tracking-error bound ε, also added to the radius [m], > 0.
    heading_gain : 1 / T of NH-ORCA, ω = θ / T [1/s], > 0; None: per robot
        r ω_max / (π b), so a turn in place from θ = π just reaches the
        wheel limit.
    position_gain : k_p of the preferred velocity [1/s], >= 0.
    max_speed_factor : f_v in v_max = f_v · r · ω_max, in (0, 1].
    stop_speed : below this |u| the robot stops [m/s], >= 0.
    obstacle_sides : sides m of each obstacle's enclosing polygon, 3..1024.
    switching : follow the formation ↔ convoy switching of §5 (and the
        scenario's ``[switching]``). Default true: the comparison with
        ``cosic2013`` is then one of the collision avoidance on the same
        references. Without it the triangle's slots run through the
        obstacles of the library's passages and ORCA, a local method, holds
        the followers at the walls: measured on the ideal plant (paper,
        corridor, dense) the closest obstacle approach falls from
        0.25 / 0.32 / 0.12 m to 0.06 / 0.06 / 0.05 m (the safety margin plus
        ε) and the followers' RMS tracking error rises to 0.10-0.22 m.
    avoidance : false passes u_pref straight to the NH-ORCA tracking, with
        no ORCA (the baseline that shows what ORCA adds).
    """

    neighbor_dist: float = 2.0
    max_neighbors: int = 10
    time_horizon: float = 2.0
    time_horizon_obst: float = 1.0
    safety_margin: float = 0.02
    tracking_error: float = 0.04
    heading_gain: float | None = None
    position_gain: float = 1.0
    max_speed_factor: float = 0.8
    stop_speed: float = 0.01
    obstacle_sides: int = 16
    switching: bool = True
    avoidance: bool = True

    def as_dict(self) -> dict[str, Any]:
        """Every setting, for ``metrics.json``."""
        return asdict(self)


def _int_at_least(low: int, high: int | None = None):
    def check(v: Any, key: str) -> int:
        if isinstance(v, bool) or not isinstance(v, int):
            raise Invalid(key, f"expected an integer, got {type_name(v)} {v!r}")
        if v < low:
            raise Invalid(key, f"must be >= {low}, got {v!r}")
        if high is not None and v > high:
            raise Invalid(key, f"must be <= {high}, got {v!r}")
        return int(v)

    return check


def _speed_factor(v: Any, key: str) -> float:
    x = fraction(v, key)
    if x == 0.0:
        raise Invalid(key, f"must be in (0, 1], got {v!r}")
    return x


_SCHEMA = {
    "neighbor_dist": positive, "max_neighbors": _int_at_least(1),
    "time_horizon": positive, "time_horizon_obst": positive, "safety_margin": nonneg,
    "tracking_error": positive, "heading_gain": positive, "position_gain": nonneg,
    "max_speed_factor": _speed_factor, "stop_speed": nonneg,
    "obstacle_sides": _int_at_least(3, MAX_SIDES), "switching": boolean,
    "avoidance": boolean,
}


def parse_config(raw: Mapping[str, Any], key: str) -> OrcaConfig:
    """Validate a ``[control.orca]`` table.

    Raises
    ------
    Invalid
        An unknown key, a wrong type or a value out of its range, naming the
        key path (``control.orca.time_horizon: must be > 0, got -1``).
    """
    return OrcaConfig(**table(dict(raw), key, _SCHEMA))


# -- geometry ------------------------------------------------------------------------------

def obstacle_pad(center: np.ndarray, radius: float) -> float:
    """δ [m]: what the polygon's apothem exceeds the radius by (float32 rounding)."""
    return 1e-6 + 2.5e-7 * (abs(float(center[0])) + abs(float(center[1])) + 2.0 * radius)


def circle_polygon(center: np.ndarray, radius: float, sides: int) -> np.ndarray:
    """Vertices (sides, 2) [m], counter-clockwise, of a regular polygon enclosing a circle.

    The circle of ``radius`` [m] about ``center`` (2,) [m] is inscribed in the
    polygon after padding by :func:`obstacle_pad`: vertex k at angle
    2π k / m, at distance (R + δ) / cos(π / m) from the centre.
    """
    m = int(sides)
    if m < 3:
        raise ValueError(f"a polygon needs at least 3 sides, got {m}")
    rc = (radius + obstacle_pad(center, radius)) / math.cos(math.pi / m)
    a = 2.0 * np.pi * np.arange(m) / m
    return np.stack([center[0] + rc * np.cos(a), center[1] + rc * np.sin(a)], axis=-1)


# -- compiled parts of a step --------------------------------------------------------------

@njit(cache=True)
def nh_orca_one(ux: float, uy: float, phi: float, heading_gain: float, eps: float,
                stop_speed: float, r: float, b: float,
                w_max: float) -> tuple[float, float, float, float, float, float, bool]:
    """NH-ORCA tracking of one holonomic velocity u = (ux, uy) [m/s] (module docstring).

    ``phi`` is the heading [rad], ``heading_gain`` 1/T [1/s], ``eps`` ε [m],
    ``stop_speed`` [m/s], r and b the wheel radius and half track [m],
    ``w_max`` the wheel limit [rad/s].

    Returns
    -------
    (ω_L, ω_R [rad/s], v [m/s], ω [rad/s], θ [rad], kept fraction of |u|,
    the wheels had to be scaled to ω_max).
    """
    speed = math.hypot(ux, uy)
    if not speed > stop_speed:  # also NaN: caught by the caller
        return 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, False
    theta = wrap1(math.atan2(uy, ux) - phi)
    half = abs(math.sin(0.5 * theta))
    kept = 1.0
    if eps * heading_gain < speed * half:  # |u| T |sin(θ/2)| > ε
        kept = eps * heading_gain / (speed * half)
    if abs(theta) < 1e-4:
        g = 1.0 - theta * theta / 12.0
    else:
        g = theta * math.sin(theta) / (2.0 * (1.0 - math.cos(theta)))
    v = speed * kept * g
    w = heading_gain * theta
    w_r = (v + b * w) / r
    w_l = (v - b * w) / r
    peak = max(abs(w_l), abs(w_r))
    sat = peak > w_max
    if sat:
        f = w_max / peak
        w_l, w_r, v, w = w_l * f, w_r * f, v * f, w * f
        # The product rounds: never leave a wheel a hair above its limit.
        w_l = min(max(w_l, -w_max), w_max)
        w_r = min(max(w_r, -w_max), w_max)
    return w_l, w_r, v, w, theta, kept, sat


@njit(cache=True)
def nh_orca_wheels(u: np.ndarray, meas: np.ndarray, heading_gain: np.ndarray, eps: float,
                   stop_speed: float, r: np.ndarray, b: np.ndarray, w_max: np.ndarray,
                   cmd: np.ndarray, saturated: np.ndarray, sig: np.ndarray) -> int:
    """:func:`nh_orca_one` for every robot, into ``cmd`` (n, 2), ``saturated`` and ``sig``.

    Returns the index of the first robot with a non-finite u, or -1.
    """
    for i in range(u.shape[0]):
        if not (np.isfinite(u[i, 0]) and np.isfinite(u[i, 1])):
            return i
        w_l, w_r, v, _, theta, kept, sat = nh_orca_one(
            u[i, 0], u[i, 1], meas[i, 2], heading_gain[i], eps, stop_speed, r[i], b[i],
            w_max[i])
        cmd[i, 0], cmd[i, 1] = w_l, w_r
        saturated[i] = sat
        sig[_DRIVE, i], sig[_HEAD, i], sig[_NH, i] = v, theta, kept
        sig[_ORCA, i] = math.hypot(u[i, 0], u[i, 1])
        sig[_CHANGE, i] = math.hypot(u[i, 0] - sig[_UPX, i], u[i, 1] - sig[_UPY, i])
    return -1


@njit(cache=True)
def preferred_velocities(k: int, h: float, meas: np.ndarray, wheels: np.ndarray,
                         lead_xy: np.ndarray, lead_phi: np.ndarray, lead_vel: np.ndarray,
                         lead_sigma: np.ndarray, plain_path: tuple, plain_switch: tuple,
                         p_now: np.ndarray, q_now: np.ndarray, prev_ref: np.ndarray,
                         kp: float, v_max: np.ndarray, r: np.ndarray, ref: np.ndarray,
                         pref: np.ndarray, vel: np.ndarray, sig: np.ndarray) -> bool:
    """References, preferred and measured velocities of every robot (steps 1-2).

    Parameters
    ----------
    k, h : control step and period [s].
    meas : (n, 3) measured poses [m, m, rad]; ``wheels`` (n, 2) wheel speeds [rad/s].
    lead_xy, lead_phi, lead_vel, lead_sigma : the plan at every step
        (steps, 2) [m], (steps,) [rad], (steps, 2) [m/s], (steps,) [m].
    plain_path : the realised leader path's :class:`PathState` (appended in place),
        as a plain tuple (:func:`~formation_mj.world.geometry.plain`).
    plain_switch : the switching's :class:`~formation_mj.control.switching.SwitchTables`
        (updated in place), likewise; ``p_now``, ``q_now`` (nf,) [m] out.
    prev_ref : (nf + 1, 2) the followers' last references [m] (row nf: 1 once set).
    kp : position gain [1/s]; ``v_max`` (n,) [m/s]; ``r`` (n,) wheel radii [m].
    ref : (n, 3) references out; ``pref`` (n, 2) preferred velocities out
        [m/s]; ``vel`` (n, 2) velocities from the wheel speeds out [m/s];
        ``sig`` the signal rows (``pref_speed``, ``convoy``) and the two
        scratch rows after them (u_pref, for :func:`nh_orca_wheels`).

    Returns
    -------
    True if the formation/convoy target switched on this step.
    """
    path = PathState(*plain_path)
    sw = switch_tables(plain_switch)
    n = meas.shape[0]
    nf = n - 1
    path_append_state(path, meas[0, 0], meas[0, 1], meas[0, 2])
    s_now = path.s[path.count[0] - 1]
    switched = switch_update(meas[0, 0], meas[0, 1], meas[0, 2], s_now, lead_sigma[k],
                             -np.inf, sw, path, p_now, q_now)
    lam = blend(sw)
    ref[0, 0], ref[0, 1], ref[0, 2] = lead_xy[k, 0], lead_xy[k, 1], lead_phi[k]
    ffx, ffy = lead_vel[k, 0], lead_vel[k, 1]
    have_prev = prev_ref[nf, 0] == 1.0
    for i in range(n):
        if i > 0:
            x, y, phi = slot_pose_one(path.s, path.xy, path.phi, path.count[0],
                                      path.heading0[0], path.heading0[1], s_now,
                                      p_now[i - 1], q_now[i - 1])
            ref[i, 0], ref[i, 1], ref[i, 2] = x, y, phi
            if have_prev:
                ffx = (x - prev_ref[i - 1, 0]) / h
                ffy = (y - prev_ref[i - 1, 1]) / h
            else:
                ffx = ffy = 0.0
            prev_ref[i - 1, 0], prev_ref[i - 1, 1] = x, y
        ux = ffx + kp * (ref[i, 0] - meas[i, 0])
        uy = ffy + kp * (ref[i, 1] - meas[i, 1])
        speed = math.hypot(ux, uy)
        if speed > v_max[i]:
            ux *= v_max[i] / speed
            uy *= v_max[i] / speed
            speed = v_max[i]
        pref[i, 0], pref[i, 1] = ux, uy
        sig[_PREF, i] = speed
        sig[_UPX, i], sig[_UPY, i] = ux, uy
        sig[_LAM, i] = lam
        v = 0.5 * r[i] * (wheels[i, 0] + wheels[i, 1])
        vel[i, 0] = v * math.cos(meas[i, 2])
        vel[i, 1] = v * math.sin(meas[i, 2])
    prev_ref[nf, 0] = 1.0
    return switched


# -- the controller ------------------------------------------------------------------------

class Orca:
    """ORCA (RVO2 via pyrvo) with NH-ORCA differential-drive tracking (Alonso-Mora et al. 2010).

    References as Ćosić et al. 2013 (plan for the leader, eq. 2 slots with
    §5 switching for the followers); see the module docstring for the
    equations and choices.
    """

    description: ClassVar[str] = ("ORCA baseline (RVO2 via pyrvo): preferred velocity to the "
                                  "plan / eq. (2) slots, NH-ORCA differential-drive tracking")
    signals: ClassVar[tuple[Signal, ...]] = SIGNALS
    modes: ClassVar[tuple[str, ...]] = ("formation", "ramp", "convoy")
    metrics: ClassVar[tuple[RobotMetric, ...]] = (
        RobotMetric("max_orca_change_m_s", signal="orca_change", reduce="max", unit="m/s",
                    meaning="largest change ORCA made to the preferred velocity, "
                    "max |u_pref - u|"),
        RobotMetric("min_nh_scale", signal="nh_scale", reduce="min", unit="fraction",
                    meaning="smallest fraction of |u| NH-ORCA's ε bound kept"),
    )

    @classmethod
    def parse_config(cls, table_: Mapping[str, Any], key: str) -> OrcaConfig:
        """Validate the ``[control.orca]`` table (:func:`parse_config`)."""
        return parse_config(table_, key)

    @classmethod
    def label(cls, config: OrcaConfig | None) -> str:
        """``"orca, ε = 0.04 m"`` (``"orca, no avoidance"`` with ``avoidance = false``)."""
        cfg = config or OrcaConfig()
        return ("orca, no avoidance" if not cfg.avoidance
                else f"orca, ε = {cfg.tracking_error:g} m")

    def reset(self, setup: ControlSetup) -> None:
        """Build the RVO2 simulator (agents, obstacle polygons), the plan, the path, switching."""
        import pyrvo  # imported here: the registry loads the class before any run

        cfg: OrcaConfig = setup.config if setup.config is not None else OrcaConfig()
        self._cfg = cfg
        g = setup.geometry
        n = setup.n_robots
        h = float(setup.control_period)
        self._h = h
        self._r = np.ascontiguousarray(g.wheel_radius, dtype=float)
        self._b = np.ascontiguousarray(g.half_track, dtype=float)
        self._wmax = np.ascontiguousarray(g.wheel_speed_max, dtype=float)
        self._v_max = cfg.max_speed_factor * self._r * self._wmax
        if cfg.heading_gain is None:
            self._k_head = self._r * self._wmax / (np.pi * self._b)
        else:
            self._k_head = np.full(n, float(cfg.heading_gain))
        self._radius = (np.asarray(g.footprint_radius, dtype=float) + cfg.safety_margin
                        + cfg.tracking_error)
        start = np.asarray(setup.start, dtype=float)
        sim = pyrvo.RVOSimulator()
        sim.set_time_step(h)
        for i in range(n):
            sim.add_agent((float(start[i, 0]), float(start[i, 1])), float(cfg.neighbor_dist),
                          int(cfg.max_neighbors), float(cfg.time_horizon),
                          float(cfg.time_horizon_obst), float(self._radius[i]),
                          float(self._v_max[i]), (0.0, 0.0))
        if sim.get_num_agents() != n:
            raise RuntimeError(f"RVO2 holds {sim.get_num_agents()} agents, expected {n}")
        self.polygons = tuple(circle_polygon(c, float(rad), cfg.obstacle_sides)
                              for c, rad in zip(g.obstacle_centers, g.obstacle_radii,
                                                strict=True))
        for j, poly in enumerate(self.polygons):
            if sim.add_obstacle(poly.tolist()) >= 2**63:  # RVO_ERROR = SIZE_MAX
                raise RuntimeError(f"RVO2 refused the polygon of {g.obstacle_names[j]}")
        sim.process_obstacles()
        self._sim = sim
        self._path = LeaderPath(start[0], capacity=setup.steps + 1,
                                sampling=setup.path_sampling)
        sw = setup.switching
        plan = setup.plan
        self._switch = FormationSwitch(
            setup.p, setup.q, g.footprint_radius[1:], g.obstacle_centers, g.obstacle_radii,
            sw.convoy_spacing, sw.ramp_distance, sw.margin, sw.lookahead, sw.hold_distance,
            plan.path.s, plan.path.xy, plan.path.heading,
            enabled=sw.enabled and cfg.switching, trigger=sw.trigger)
        self._switch.check_start(start[0, :2], float(start[0, 2]))
        # Kernel arguments as plain tuples of the live arrays (fast to pass from Python).
        self._switch_plain = plain(self._switch.tables)
        self._path_plain = plain(self._path.state)
        t_all = np.arange(setup.steps) * h
        xy, phi, vel = (np.ascontiguousarray(a, dtype=float) for a in plan.sample(t_all))
        self._lead = (xy, phi, vel, np.ascontiguousarray(plan.s_at(t_all), dtype=float))
        nf = n - 1
        self._p_now, self._q_now = np.empty(nf), np.empty(nf)
        self._prev_ref = np.zeros((nf + 1, 2))
        self._pref = np.zeros((n, 2))
        self._vel = np.zeros((n, 2))
        self._u = np.zeros((n, 2))
        self._sig = np.zeros((len(SIGNALS) + 2, n))  # + u_pref (2 rows) for the wheels
        self._names = setup.robot_names

    def step(self, obs: Observation, out: StepOutput) -> str | None:
        """Steps 1-4 of the module docstring; the new target mode on a switch."""
        meas = np.ascontiguousarray(obs.pose, dtype=float)
        if not np.isfinite(meas).all():
            bad = int(np.flatnonzero(~np.isfinite(meas).all(axis=1))[0])
            raise ValueError(f"non-finite measured pose of {self._names[bad]}: "
                             f"{meas[bad].tolist()}")
        wheels = np.ascontiguousarray(obs.wheels, dtype=float)
        xy, phi, vel, sigma = self._lead
        sig = self._sig
        switched = preferred_velocities(
            obs.k, self._h, meas, wheels, xy, phi, vel, sigma, self._path_plain,
            self._switch_plain, self._p_now, self._q_now, self._prev_ref,
            self._cfg.position_gain, self._v_max, self._r, out.reference, self._pref,
            self._vel, sig)
        u = self._u
        n = meas.shape[0]
        if self._cfg.avoidance:
            sim = self._sim
            # pyrvo takes one agent per call: lists of Python floats, bound methods.
            set_p, set_v, set_pref = (sim.set_agent_position, sim.set_agent_velocity,
                                      sim.set_agent_pref_velocity)
            for i, (p, v, w) in enumerate(zip(meas[:, :2].tolist(), self._vel.tolist(),
                                              self._pref.tolist(), strict=True)):
                set_p(i, p)
                set_v(i, v)
                set_pref(i, w)
            sim.do_step()
            agents = range(n)
            get_v = sim.get_agent_velocity
            u[:] = [get_v(i).to_tuple() for i in agents]
            sig[_NBR] = [sim.get_agent_num_agent_neighbors(i) for i in agents]
            sig[_OBS] = [sim.get_agent_num_obstacle_neighbors(i) for i in agents]
        else:
            u[:] = self._pref
        bad = nh_orca_wheels(u, meas, self._k_head, self._cfg.tracking_error,
                             self._cfg.stop_speed, self._r, self._b, self._wmax, out.cmd,
                             out.saturated, sig)
        if bad >= 0:
            raise RuntimeError(f"RVO2 gave a non-finite velocity {u[bad].tolist()} for "
                               f"{self._names[bad]}")
        out.signals[:] = sig[:len(SIGNALS)]
        lam = sig[_LAM, 0]
        out.mode[0] = 0 if lam <= 0.0 else (2 if lam >= 1.0 else 1)
        return self._switch.mode if switched else None
