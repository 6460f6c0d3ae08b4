"""``cosic2013``: the paper's control structure as one controller of the testbed.

Ćosić, Šušić, Graovac and Katić, "An Algorithm for Formation Control of
Mobile Robots", Serbian Journal of Electrical Engineering 10(1), 2013: the
leader tracks the planned trajectory with the PI trajectory-tracking
controller (TTC, eqs. 3-5) blended with the fuzzy obstacle-avoiding
controller (OAC, eq. 6, Table 1) by the combined controller (CC, eqs. 8-9);
each follower tracks its curvilinear reference of eq. (2) on the realised
leader path with the TTC, the OAC and the fuzzy vehicle-avoiding controller
(VAC, eq. 7, Table 2), its Kp scheduled by eq. (11); the formation switches
to a convoy and back (§5, :mod:`formation_mj.control.switching`). The gains
are eqs. (10)-(11) (:mod:`formation_mj.control.cosic2013.params`); every
step is one compiled call (:func:`formation_mj.control.cosic2013.step.control_step`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np

from formation_mj.control.cosic2013.combined import SATURATION_POLICIES
from formation_mj.control.cosic2013.fuzzy import ObstacleFuzzy, VehicleFuzzy
from formation_mj.control.cosic2013.params import Cosic2013Config, parse_config
from formation_mj.control.cosic2013.step import (
    SIGNALS,
    Bundles,
    Fuzzy,
    Gains,
    KpSchedule,
    LeaderReference,
    Output,
    Perceived,
    State,
    step_plain,
)
from formation_mj.control.interface import (
    ControlSetup,
    Observation,
    RobotMetric,
    Signal,
    StepOutput,
)
from formation_mj.control.references import LeaderPath
from formation_mj.control.switching import FormationSwitch
from formation_mj.world.geometry import ObstacleIndex, plain


class Cosic2013:
    """The paper's TTC + OAC + VAC + CC with formation ↔ convoy switching (Ćosić et al. 2013)."""

    description: ClassVar[str] = ("Ćosić et al. 2013: PI tracking (TTC), fuzzy obstacle and "
                                  "vehicle avoidance (OAC, VAC), combined controller, "
                                  "formation-convoy switching")
    signals: ClassVar[tuple[Signal, ...]] = SIGNALS
    modes: ClassVar[tuple[str, ...]] = ("formation", "ramp", "convoy")
    metrics: ClassVar[tuple[RobotMetric, ...]] = (
        RobotMetric("max_vac_correction_rad_s", signal="vac_term", reduce="max_abs",
                    unit="rad/s", meaning="the VAC's largest weighted wheel-speed correction, "
                    "max |K3·Δω_VAC| (eq. 8)", followers_only=True,
                    expect_key="min_vac_correction_rad_s", expect_kind="min"),
    )
    #: Keys of ``[control]`` that are older names of this controller's own keys
    #: (``[control] preset`` is ``[control.cosic2013] preset``, ...).
    #: What it can take from perception instead of the truth or the map
    #: (:class:`~formation_mj.control.interface.Observation`): the OAC's
    #: obstacle from a scan, the neighbours and the leader from the radio.
    perception: ClassVar[tuple[str, ...]] = ("lidar", "comms")
    control_aliases: ClassVar[tuple[str, ...]] = (
        "preset", "saturation", "heading_ts", "footprint", "derivative", "derivative_tau",
        "leader", "followers")

    @classmethod
    def label(cls, config: Cosic2013Config | None) -> str:
        """``"cosic2013, <preset> gains"``."""
        preset = (config or Cosic2013Config()).preset
        return f"cosic2013, {preset} gains"

    @classmethod
    def parse_config(cls, table: Mapping[str, Any], key: str) -> Cosic2013Config:
        """Validate the ``[control.cosic2013]`` table (:func:`params.parse_config`)."""
        return parse_config(table, key)

    def reset(self, setup: ControlSetup) -> None:
        """Build the gains (presets from the model's r and b), fuzzy tables, switching, path."""
        cfg: Cosic2013Config = setup.config if setup.config is not None else Cosic2013Config()
        g = setup.geometry
        n, nf = setup.n_robots, setup.n_robots - 1
        h = setup.control_period
        rows = {name: np.empty(n) for name in Gains._fields}
        # The leader has no VAC (paper §4): K_VAC = K3_max = 0, any d_kV.
        no_vac = {"k_vac": 0.0, "k3_max": 0.0, "d_kv": 1.0}
        for i in range(n):
            leader, followers = cfg.gains(float(g.wheel_radius[i]), float(g.half_track[i]))
            own = leader if i == 0 else followers
            for name, row in rows.items():
                if i == 0 and name in no_vac:
                    row[i] = no_vac[name]
                elif hasattr(own, name):
                    row[i] = getattr(own, name)
        rows["ts"][:] = h if cfg.heading_ts is None else cfg.heading_ts
        rows["wmax"][:] = g.wheel_speed_max
        # The distance the controllers subtract: the bumper, or the paper's b.
        footprint = g.footprint_radius if cfg.footprint == "bumper" else g.half_track
        rows["footprint"][:] = footprint
        rows["deriv_alpha"][:] = (1.0 if cfg.derivative == "difference"
                                  else h / (cfg.derivative_tau + h))
        self._gains = Gains(**rows)
        leader, followers = cfg.gains(float(g.wheel_radius[0]), float(g.half_track[0]))
        self._kp_schedule = KpSchedule(followers.kp_min, followers.kp_max, followers.d_c1,
                                       followers.d_c2)
        self._policy = SATURATION_POLICIES[cfg.saturation]
        self._fuzzy = Fuzzy(ObstacleFuzzy(leader.d_ko).tables,
                            ObstacleFuzzy(followers.d_ko).tables,
                            VehicleFuzzy(followers.d_kv).tables)
        self._obstacles = ObstacleIndex(g.obstacle_centers, g.obstacle_radii).tables
        start = np.asarray(setup.start, dtype=float)
        self._path = LeaderPath(start[0], capacity=setup.steps + 1,
                                sampling=setup.path_sampling)
        sw = setup.switching
        plan = setup.plan
        self._switch = FormationSwitch(
            setup.p, setup.q, footprint[1:], g.obstacle_centers, g.obstacle_radii,
            sw.convoy_spacing, sw.ramp_distance, sw.margin, sw.lookahead, sw.hold_distance,
            plan.path.s, plan.path.xy, plan.path.heading, enabled=sw.enabled,
            trigger=sw.trigger)
        self._switch.check_start(start[0, :2], float(start[0, 2]))
        self._switch_tables = self._switch.tables
        # The leader's reference at every control step, computed at once.
        t_all = np.arange(setup.steps) * h
        xy, phi, vel = (np.ascontiguousarray(a, dtype=float) for a in plan.sample(t_all))
        self._lead = LeaderReference(xy, phi, vel,
                                     np.ascontiguousarray(plan.s_at(t_all), dtype=float))
        self._state = State(np.zeros((n, 2)), np.full(n, leader.kp), start.copy(),
                            np.zeros((nf + 1, 2)), np.empty((7, n)), np.zeros((n, 2)),
                            np.zeros((n, 2)))
        self._h = h
        # The radio's states before any arrives: the start, taken at step 0 (the
        # leader's start pose is the path's first sample).
        self._perceived = Perceived(np.zeros(2, dtype=np.int64), np.zeros(n), np.zeros(n),
                                    start.copy(), np.zeros((n, 2)), np.zeros(n, np.int64),
                                    start.copy(), np.zeros(1, np.int64))
        self._args: tuple | None = None
        self._out_of: StepOutput | None = None

    def step(self, obs: Observation, out: StepOutput) -> str | None:
        """One compiled call for every robot; the new target mode on a switch."""
        if out is not self._out_of:  # the loop reuses one StepOutput: bundle it once
            self._out_of = out
            self._args = plain(Bundles(
                self._lead, self._path.state, self._switch_tables, self._obstacles,
                self._fuzzy, self._gains, self._kp_schedule, self._policy, self._state,
                Output(out.cmd, out.saturated, out.reference, out.signals, out.mode),
                self._perceived))
        if obs.obstacle_gap is not None:  # the OAC's obstacle from the scan
            self._perceived.use[0] = 1
            np.copyto(self._perceived.gap, obs.obstacle_gap)
            np.copyto(self._perceived.bearing, obs.obstacle_bearing)
        if obs.neighbours is not None:
            self._received(obs)
        if step_plain(obs.k, self._h, obs.pose, self._args):
            return self._switch.mode
        return None

    def _received(self, obs: Observation) -> None:
        """The radio's states, for the compiled step
        (:func:`~formation_mj.control.cosic2013.step.received_leader`: the
        neighbours extrapolated at their velocity, eq. (2)'s path from the
        leader states received)."""
        pc = self._perceived
        pc.use[1] = 1
        np.copyto(pc.received, obs.neighbours)
        np.copyto(pc.received_velocity, obs.neighbour_velocity)
        np.copyto(pc.received_stamp, obs.neighbour_stamp)
