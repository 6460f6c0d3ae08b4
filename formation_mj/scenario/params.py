"""The paper's parameter values, in one place.

Every default of the testbed lives here, as frozen dataclasses built fresh
for each scenario (no shared mutable default). Names follow the paper's
notation (Ćosić et al. 2013, eqs. 3-11) so a scenario's
``[control.followers] k_oac = 21`` reads like the paper's
``K_ΔOAC = 21``.

Two gain presets are defined, selected by ``[control] preset``:

``"paper"``
    Eqs. (10)-(11) verbatim: a_v = 66.68, a_phi = 9.33. a_v is four times the
    kinematic value 1/r = 16.67 rad/m and a_phi 3.7 times b/r = 2.5, so the
    unsaturated heading loop of eq. (5) has a per-period gain of
    (r/b)·a_phi = 3.73 > 2: it is only held by wheel saturation (bang-bang).
``"smooth"``
    The documented well-behaved alternative: a_v = 1/r (eq. (4) inverts
    eq. (1) exactly for the speed) and a_phi = 0.2·b/r = 0.5, so the heading
    error of eq. (5) closes by 20 % per control period (a time constant of
    about 45 ms at Ts = 0.01 s, which the wheels can follow without sitting
    on their limits). Everything else as the paper.

See README "Gain presets" for what each does on both plants, measured.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any

#: Names of the selectable gain presets.
PRESETS: tuple[str, ...] = ("paper", "smooth")


@dataclass(frozen=True)
class LeaderGains:
    """Leader controller parameters, eq. (10).

    Attributes
    ----------
    kp : TTC proportional gain Kp [1/s].
    ti : TTC integral time constant Ti [s].
    k : dead-zone shrink gain k [s/m]: d = min(d0, d0 / (k |v*|)).
    d0 : dead-zone size at rest d0 [m].
    a_v : weight of |v_z| in the wheel command, eq. (4) [rad/m].
    a_phi : weight of Δφ_z in the wheel command, eq. (4) [rad/rad] (wheel rad/s per rad/s).
    k_oac : OAC output gain K_ΔOAC [rad/s], eq. (6).
    k1_min : minimum TTC weight K1_min, eq. (9).
    k2_max : maximum OAC weight K2_max, eq. (9).
    d_ko : OAC activation distance d_kO [m], eq. (9).
    wheel_speed_max : wheel limit ω_max^L [rad/s] (written into the actuator ctrlrange).
    """

    kp: float = 5.0
    ti: float = 0.5
    k: float = 10.0
    d0: float = 0.05
    a_v: float = 66.68
    a_phi: float = 9.33
    k_oac: float = 7.5
    k1_min: float = 0.5
    k2_max: float = 0.7
    d_ko: float = 0.6
    wheel_speed_max: float = 15.0


@dataclass(frozen=True)
class FollowerGains:
    """Followers' controller parameters, eq. (11).

    The paper prints only Kp's schedule, the OAC/VAC gains and the CC
    weights for the followers; **choice**: the other TTC gains (Ti, k, d0,
    a_v, a_phi) are the leader's.

    Attributes
    ----------
    kp_min, kp_max : scheduled Kp range [1/s]; Kp = kp_max at d_min <= d_c1,
        kp_min at d_min >= d_c2, linear between (eq. 11).
    d_c1, d_c2 : Kp schedule distances [m].
    ti, k, d0, a_v, a_phi : as :class:`LeaderGains`.
    k_oac : OAC output gain [rad/s].
    k_vac : VAC output gain K_ΔVAC [rad/s], eq. (7).
    k1_min, k2_max, k3_max : CC weights, eq. (9).
    d_ko, d_kv : OAC / VAC activation distances [m].
    wheel_speed_max : wheel limit ω_max^F [rad/s].
    """

    kp_min: float = 2.0
    kp_max: float = 8.0
    d_c1: float = 0.225
    d_c2: float = 0.6
    ti: float = 0.5
    k: float = 10.0
    d0: float = 0.05
    a_v: float = 66.68
    a_phi: float = 9.33
    k_oac: float = 21.0
    k_vac: float = 27.0
    k1_min: float = 0.5
    k2_max: float = 0.8
    k3_max: float = 0.8
    d_ko: float = 0.4
    d_kv: float = 0.6
    wheel_speed_max: float = 27.0


#: Preset overrides applied on top of the paper's values (before user keys).
#: r = 0.06 m and b = 0.15 m are the paper's; the compiled model has the same.
_SMOOTH = {"a_v": 1.0 / 0.06, "a_phi": 0.2 * 0.15 / 0.06}
PRESET_OVERRIDES: dict[str, dict[str, float]] = {"paper": {}, "smooth": _SMOOTH}


@dataclass(frozen=True)
class ControlConfig:
    """``[control]``: the controller clock and saturation policy.

    Attributes
    ----------
    control_period : controller period Ts [s]; also the Ts of eq. (5). Must be
        a whole multiple of the physics timestep.
    saturation : ``"clip"`` each wheel to ±ω_max (what a motor driver does) or
        ``"scale"`` both wheels by one factor (keeps the curvature).
    preset : gain preset the leader/follower defaults start from.
    leader, followers : gains.
    """

    control_period: float = 0.01
    saturation: str = "clip"
    preset: str = "paper"
    leader: LeaderGains = field(default_factory=LeaderGains)
    followers: FollowerGains = field(default_factory=FollowerGains)


@dataclass(frozen=True)
class PhysicsConfig:
    """``[physics]``: MuJoCo options.

    Attributes
    ----------
    timestep : physics timestep [s] (MJCF default 0.002).
    """

    timestep: float = 0.002


@dataclass(frozen=True)
class PathConfig:
    """``[path]``: the virtual leader's trajectory.

    Attributes
    ----------
    start, goal : virtual leader start and goal [m].
    waypoints : optional intermediate points [m]; without them the planner
        finds the shortest path among the inflated obstacles.
    speed : cruise speed of the virtual leader [m/s].
    accel : acceleration limit of the speed profile [m/s²].
    clearance : margin added to the robot footprint when inflating
        obstacles for the planner [m].
    corner_radius : fillet radius at waypoint corners [m].
    goal_tolerance : the leader has reached the goal within this distance,
        the followers their slots within twice it [m].
    """

    start: tuple[float, float] = (-1.0, 1.0)
    goal: tuple[float, float] = (11.0, 3.0)
    waypoints: tuple[tuple[float, float], ...] | None = None
    speed: float = 0.35
    accel: float = 0.2
    clearance: float = 0.12
    corner_radius: float = 0.3
    goal_tolerance: float = 0.1


@dataclass(frozen=True)
class SwitchingConfig:
    """``[switching]``: formation ↔ convoy (paper §5; the rule is the paper's,
    the mechanics are **choices**, see docs/paper-choices.md).

    Attributes
    ----------
    enabled : switch to convoy at all.
    convoy_spacing : arc-length spacing of the convoy, p_i = rank·spacing [m].
    ramp_distance : leader arc length over which (p_i, q_i) blend between the
        two shapes [m]; ramping in arc length keeps a slot from running
        backwards faster than the leader drives forwards.
    margin : a formation slot "collides" when its footprint comes within this
        distance of an obstacle [m].
    lookahead : how far ahead of the virtual leader, along the planned path,
        the formation slots are checked [m].
    hold_distance : leader arc length every formation slot must have been
        clear before the formation returns (hysteresis) [m].
    """

    enabled: bool = True
    convoy_spacing: float = 0.8
    ramp_distance: float = 1.0
    margin: float = 0.05
    lookahead: float = 1.0
    hold_distance: float = 0.5


@dataclass(frozen=True)
class RobotVariation:
    """``[noise.<robot>]``: one robot's physical variation, overriding ``[noise]``.

    Attributes
    ----------
    friction : wheel-floor sliding friction, or None for the run-wide value.
    payload_mass : chassis payload [kg], or None for the run-wide value.
    """

    friction: float | None = None
    payload_mass: float | None = None


@dataclass(frozen=True)
class NoiseConfig:
    """``[noise]``: uncertainty, drawn from the scenario's seed (issue 6).

    The paper: "due to uncertainties and measurement noise, tracking is
    never perfect". All defaults are zero / the model's own values, so a
    scenario without ``[noise]`` is the noise-free testbed.

    Attributes
    ----------
    position_std : standard deviation of the measured x and y [m], white,
        per control step and robot. The controllers (references, TTC,
        OAC/VAC inputs) see measured poses; the record keeps the true ones.
    heading_std : standard deviation of the measured heading [rad].
    wheel_speed_std : standard deviation of an additive actuation error on
        each wheel command [rad/s], per control step (before the limits).
    friction : wheel-floor sliding friction: None (the model's 2.0), a number
        for every robot, or (lo, hi) drawn uniformly per robot per run.
        MuJoCo plant only.
    payload_mass : mass added to each chassis [kg]: a number or (lo, hi)
        drawn uniformly per robot per run. MuJoCo plant only.
    robots : per-robot overrides of ``friction`` / ``payload_mass``.
    """

    position_std: float = 0.0
    heading_std: float = 0.0
    wheel_speed_std: float = 0.0
    friction: float | tuple[float, float] | None = None
    payload_mass: float | tuple[float, float] = 0.0
    robots: tuple[tuple[str, RobotVariation], ...] = ()

    @property
    def physical(self) -> bool:
        """Whether the MuJoCo model is changed at all."""
        return (self.friction is not None or self.payload_mass != 0.0
                or any(v.friction is not None or v.payload_mass is not None
                       for _, v in self.robots))


def field_names(cls: type) -> tuple[str, ...]:
    """Names of a config dataclass's fields, in declaration order."""
    return tuple(f.name for f in fields(cls))


def as_dict(obj: Any) -> dict[str, Any]:
    """Nested plain-dict view of a config dataclass (for metrics.json)."""
    out: dict[str, Any] = {}
    for f in fields(obj):
        v = getattr(obj, f.name)
        out[f.name] = as_dict(v) if hasattr(v, "__dataclass_fields__") else v
    return out
