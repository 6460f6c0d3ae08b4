"""The scenario's settings and their defaults, in one place.

Every default of a scenario's tables lives here, as frozen dataclasses built
fresh for each scenario (no shared mutable default): the clock, the path,
the physics, the switching, the noise and the robots' wheel limits. The
gains of the paper's controllers belong to that controller:
:mod:`formation_mj.control.cosic2013.params`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any

#: Plausibility bounds. A value outside them is refused naming its key (exit 2):
#: beyond them a run would overflow, allocate without bound or take unbounded time,
#: and no mobile-robot scenario needs them.
#: |x|, |y| of every position (starts, path, waypoints, obstacle centres) [m].
WORLD_EXTENT_M = 10_000.0
#: Lengths: radii, slot offsets p and q, switching distances [m].
MAX_LENGTH_M = 1_000.0
#: Simulated time [s] (one day).
MAX_DURATION_S = 86_400.0
#: Control steps times robots of one run (the record holds ~30 doubles per cell).
MAX_RECORD_CELLS = 10_000_000
#: Scan ranges one run keeps for review (a scan of every robot every
#: :data:`SCAN_REVIEW_PERIOD_S`).
MAX_SCAN_VALUES = 50_000_000
#: The scans a run keeps for review (record, MCAP, rrd): one every this long [s].
SCAN_REVIEW_PERIOD_S = 0.1
#: Robots and obstacles in one scenario.
MAX_ROBOTS = 1_000
MAX_OBSTACLES = 10_000
#: Physics timestep and control period ranges [s], and physics steps per control period.
TIMESTEP_RANGE_S = (1e-5, 0.05)
CONTROL_PERIOD_RANGE_S = (1e-4, 1.0)
MAX_SUBSTEPS = 1_000
#: Path speed [m/s], acceleration [m/s²], wheel speed limit [rad/s].
MAX_SPEED_M_S = 100.0
MAX_ACCEL_M_S2 = 1_000.0
MAX_WHEEL_SPEED_RAD_S = 1_000.0
#: Noise: position [m], heading [rad], wheel speed [rad/s] standard deviations;
#: friction coefficient; payload [kg].
MAX_POSITION_STD_M = 10.0
MAX_HEADING_STD_RAD = 6.283185307179586
MAX_WHEEL_SPEED_STD_RAD_S = 1_000.0
MAX_FRICTION = 100.0
MAX_PAYLOAD_KG = 10_000.0
#: The formation-to-convoy triggers of ``[switching] trigger``.
SWITCH_TRIGGERS = ("lookahead", "paper")
#: Scenario and robot names (the default output folder is ``runs/<name>``).
MAX_NAME_LENGTH = 100

#: The paper's wheel speed limits (Section 5): leader ω_max^L, followers ω_max^F [rad/s],
#: the defaults of ``[leader] wheel_speed_max`` and ``[[followers]] wheel_speed_max``.
LEADER_WHEEL_SPEED_MAX = 15.0
FOLLOWER_WHEEL_SPEED_MAX = 27.0


@dataclass(frozen=True)
class ControlConfig:
    """``[control]``: the controller, its clock and its settings.

    Attributes
    ----------
    controller : the registered controller's name (default ``"cosic2013"``).
    control_period : controller period T_s [s]; a whole multiple of the
        physics timestep.
    config : the selected controller's validated ``[control.<controller>]``
        table (what its ``parse_config`` returned).
    tables : every controller table the scenario gives, validated by its
        controller, as (name, config) pairs (the selected one among them if
        given): a scenario may carry settings for several controllers.
    """

    controller: str = "cosic2013"
    control_period: float = 0.01
    config: Any = None
    tables: tuple[tuple[str, Any], ...] = ()


#: The ``[safety] filter`` value that means no filter.
NO_FILTER = "none"


@dataclass(frozen=True)
class SafetyConfig:
    """``[safety]``: the safety filter between the controller's commands and the plant.

    Attributes
    ----------
    filter : the registered safety filter's name, or ``"none"`` (the default:
        the controller's commands go to the plant unchanged).
    config : its validated ``[safety.<filter>]`` table.
    tables : every filter table the scenario gives, validated, as (name, config).
    """

    filter: str = NO_FILTER
    config: Any = None
    tables: tuple[tuple[str, Any], ...] = ()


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
    trigger : ``"lookahead"`` (a slot is checked where its follower is going
        to be: along the realised path ahead of it and ``lookahead`` metres of
        the plan) or ``"paper"`` (§5 literally: the convoy forms when the
        current eq. (2) pose of any virtual follower, a disc of the
        controllers' footprint plus ``margin``, overlaps an obstacle).
    """

    enabled: bool = True
    convoy_spacing: float = 0.8
    ramp_distance: float = 1.0
    margin: float = 0.05
    lookahead: float = 1.0
    hold_distance: float = 0.5
    trigger: str = "lookahead"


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
    """``[noise]``: uncertainty, drawn from the scenario's seed.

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


#: ``[sensing]`` choices: what the controllers' pose comes from, where the OAC's
#: obstacle comes from, where the VAC's neighbours and eq. (2)'s leader come from.
ESTIMATORS: tuple[str, ...] = ("none", "ekf")
OBSTACLE_SOURCES: tuple[str, ...] = ("map", "lidar")
NEIGHBOUR_SOURCES: tuple[str, ...] = ("truth", "comms")


@dataclass(frozen=True)
class PoseSensing:
    """``[sensing.pose]``: an external pose fix (motion capture, UWB).

    Attributes
    ----------
    std_m : white noise on the fixed x and y [m].
    heading_std_rad : white noise on the fixed heading [rad].
    heading : the fix measures the heading too (motion capture); false: position
        only (UWB).
    rate_hz : fixes per second; None: one every control step. 1 / rate_hz must
        be a whole number of control periods.
    latency_s : a fix taken at t arrives at t + latency_s; a whole number of
        control periods.
    """

    std_m: float = 0.0
    heading_std_rad: float = 0.0
    heading: bool = True
    rate_hz: float | None = None
    latency_s: float = 0.0


@dataclass(frozen=True)
class EncoderSensing:
    """``[sensing.encoders]``: ``ticks_per_rev`` counts per wheel revolution (0: exact)."""

    ticks_per_rev: int = 1024


@dataclass(frozen=True)
class GyroSensing:
    """``[sensing.gyro]``: white noise ``std_rad_s`` and a constant ``bias_rad_s`` [rad/s]
    on the yaw rate (the estimator does not know the bias)."""

    std_rad_s: float = 0.01
    bias_rad_s: float = 0.0


@dataclass(frozen=True)
class EkfSettings:
    """``[sensing.ekf]``: the additive process noise per control step, Q₀ =
    diag(q_xy, q_xy, q_phi) [m², m², rad²]. It must trust odometry: with larger
    q_xy the estimate follows the fixes' noise (docs/sensing.md)."""

    q_xy: float = 1e-8
    q_phi: float = 1e-6


@dataclass(frozen=True)
class LidarSensing:
    """``[sensing.lidar]``: a planar range scanner on each robot.

    Attributes
    ----------
    rays : rays per scan, evenly spaced over 360°.
    range_m : maximum range [m] (no return beyond).
    std_m : white noise on each range [m].
    dropout : probability that a ray returns nothing.
    margin_m : a return within a neighbour's footprint plus this of its
        (shared) position is that robot's, not an obstacle's [m].
    """

    rays: int = 180
    range_m: float = 3.0
    std_m: float = 0.01
    dropout: float = 0.0
    margin_m: float = 0.05


@dataclass(frozen=True)
class SensingConfig:
    """``[sensing]``: what the controllers know, and how they know it.

    Attributes
    ----------
    estimator : ``"none"`` (the controllers see the latest pose fix, or the
        truth without one) or ``"ekf"`` (a per-robot EKF from the encoders and
        the gyro, corrected by the fixes).
    obstacles : ``"map"`` (the known cylinders) or ``"lidar"`` (the OAC's
        nearest obstacle from the scan).
    neighbours : ``"truth"`` or ``"comms"`` (the VAC's neighbours and eq. (2)'s
        leader path from the states the robots broadcast, ``[comms]``).
    path_sampling : how eq. (2)'s realised leader path is sampled,
        ``"distance"`` or ``"progress"`` (:mod:`formation_mj.control.references`);
        None: ``"progress"`` with an estimator, else ``"distance"``.
    pose, encoders, gyro, ekf, lidar : the sensors' and the estimator's settings.
    given : the scenario has a ``[sensing]`` table (else: the ideal testbed, or
        the older ``[noise]`` pose noise, which is a fix every step).
    """

    estimator: str = "none"
    obstacles: str = "map"
    neighbours: str = "truth"
    path_sampling: str | None = None
    pose: PoseSensing = field(default_factory=PoseSensing)
    encoders: EncoderSensing = field(default_factory=EncoderSensing)
    gyro: GyroSensing = field(default_factory=GyroSensing)
    ekf: EkfSettings = field(default_factory=EkfSettings)
    lidar: LidarSensing = field(default_factory=LidarSensing)
    given: bool = False

    @property
    def sampling(self) -> str:
        """The realised-path sampling in effect."""
        if self.path_sampling is not None:
            return self.path_sampling
        return "progress" if self.estimator != "none" else "distance"


@dataclass(frozen=True)
class CommsConfig:
    """``[comms]``: what each robot broadcasts (its pose as the controllers see it).

    Attributes
    ----------
    rate_hz : broadcasts per second per robot; None: every control step.
    latency_s : a message sent at t arrives at t + latency_s (a whole number of
        control periods).
    loss : probability that a message is lost (for every receiver: one
        broadcast medium).
    """

    rate_hz: float | None = None
    latency_s: float = 0.0
    loss: float = 0.0


@dataclass(frozen=True)
class ActuationConfig:
    """``[actuation]``: ``latency_s``, the delay between a command's computation and its
    application (a whole number of control periods; the robots hold still before
    the first command arrives)."""

    latency_s: float = 0.0
