"""The closed loop: scenario → scene → plant → references → controllers → wheels.

One control step for all robots at once, one compiled call
(:func:`formation_mj.control.cosic2013.step.control_step`):

1. read poses and wheel speeds from the plant;
2. leader reference from the planned trajectory; the realised leader path
   grows; the switching logic updates (p_i, q_i); followers' references from
   the realised path (eq. 2);
3. nearest obstacle / robot (eqs. 6-7), the followers' scheduled Kp (eq. 11);
4. TTC (eqs. 3-5), OAC and VAC (fuzzy, Tables 1-2), CC (eqs. 8-9),
   saturation, anti-windup;
5. record, then the plant advances one control period.

:func:`prepare` does every check that needs the compiled model before
anything is written; :func:`simulate` runs the loop into a preallocated
:class:`Record`. Per control step Python only reads the plant, calls the
compiled step, and steps the plant: the controllers' cost is not per-call
overhead (issue 5, README "Performance").
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from formation_mj.control.cosic2013.combined import SATURATION_POLICIES
from formation_mj.control.cosic2013.fuzzy import ObstacleFuzzy, VehicleFuzzy
from formation_mj.control.cosic2013.step import GAIN_ROWS, SERIES, control_step
from formation_mj.control.planner import PlanningError, Trajectory, plan_leader_trajectory
from formation_mj.control.references import LeaderPath
from formation_mj.control.switching import FormationSwitch
from formation_mj.scenario import Scenario, ScenarioError
from formation_mj.world.contacts import ContactSamples, concat_samples, merge_events
from formation_mj.world.geometry import FleetGeometry, ObstacleIndex
from formation_mj.world.geometry import wrap_angle as wrap
from formation_mj.world.plants import PhysicsError, Plant, make_plant
from formation_mj.world.scene import PhysicalVariation, default_wheel_friction


@dataclass(frozen=True)
class Prepared:
    """A scenario with its compiled plant and planned leader trajectory."""

    scenario: Scenario
    plant: Plant
    trajectory: Trajectory
    variation: PhysicalVariation | None = None

    @property
    def geometry(self) -> FleetGeometry:
        return self.plant.geometry


def _starts(sc: Scenario) -> np.ndarray:
    return np.array([sc.leader_start, *(f.start for f in sc.followers)], dtype=float)


def _start_key(i: int) -> str:
    return "leader.start" if i == 0 else f"followers[{i}].start"


def prepare(sc: Scenario) -> Prepared:
    """Compile the scene, check the starts and the goal, plan the leader's path.

    Raises
    ------
    ScenarioError
        A start pose inside an obstacle, two robots overlapping at the start,
        the path start or goal inside an obstacle, or no collision-free path.
    """
    starts = _starts(sc)
    wmax = np.array([sc.control.leader.wheel_speed_max]
                    + [sc.control.followers.wheel_speed_max] * len(sc.followers))
    centres = np.array([o.center for o in sc.obstacles], dtype=float).reshape(-1, 2)
    radii = np.array([o.radius for o in sc.obstacles], dtype=float)
    variation = draw_variation(sc)
    plant = make_plant(sc.plant, sc.robot_names, starts, wmax, centres, radii,
                       sc.physics.timestep, sc.control.control_period,
                       variation=variation)
    g = plant.geometry
    fp = g.footprint_radius
    for i in range(g.n_robots):
        for j, o in enumerate(sc.obstacles):
            gap = float(np.hypot(*(starts[i, :2] - centres[j]))) - radii[j] - fp[i]
            if gap < 0.0:
                raise ScenarioError(sc.source, _start_key(i),
                                    f"robot {g.robot_names[i]!r} starts inside {o.name} "
                                    f"(footprint radius {fp[i]:.3f} m overlaps by "
                                    f"{-gap:.3f} m)")
        for j in range(i):
            gap = float(np.hypot(*(starts[i, :2] - starts[j, :2]))) - fp[i] - fp[j]
            if gap < 0.0:
                raise ScenarioError(sc.source, _start_key(i),
                                    f"robot {g.robot_names[i]!r} overlaps "
                                    f"{g.robot_names[j]!r} at the start by {-gap:.3f} m "
                                    f"(footprint radius {fp[i]:.3f} m)")
    inflate = float(fp[0]) + sc.path.clearance
    for key, point in (("path.start", sc.path.start), ("path.goal", sc.path.goal)):
        for j, o in enumerate(sc.obstacles):
            gap = float(np.hypot(*(np.array(point) - centres[j]))) - radii[j] - inflate
            if gap < 0.0:
                raise ScenarioError(sc.source, key,
                                    f"{point} lies inside {o.name} inflated by the leader's "
                                    f"footprint + path.clearance ({inflate:.3f} m), by "
                                    f"{-gap:.3f} m")
    waypoints = None if sc.path.waypoints is None else np.array(sc.path.waypoints)
    try:
        traj = plan_leader_trajectory(
            np.array(sc.path.start), np.array(sc.path.goal), centres, radii,
            inflate=inflate, speed=sc.path.speed, accel=sc.path.accel,
            waypoints=waypoints, corner_radius=sc.path.corner_radius)
    except PlanningError as exc:
        key = "path.waypoints" if waypoints is not None else "path"
        raise ScenarioError(sc.source, key, str(exc)) from None
    return Prepared(sc, plant, traj, variation if sc.plant == "mujoco" else None)


def _streams(seed: int) -> tuple[np.random.Generator, np.random.Generator]:
    """Independent generators for physical variation and for sensor/actuator noise."""
    phys, live = np.random.SeedSequence(seed).spawn(2)
    return np.random.default_rng(phys), np.random.default_rng(live)


def draw_variation(sc: Scenario) -> PhysicalVariation | None:
    """Per-robot wheel friction and payload of this run, from ``[noise]`` and the seed.

    A (lo, hi) range is drawn uniformly per robot; ``[noise.<robot>]``
    overrides win. Draws are made for every robot whatever the overrides, so
    adding an override does not reshuffle the other robots' values.
    """
    nz = sc.noise
    if not nz.physical:
        return None
    names = sc.robot_names
    n = len(names)
    rng, _ = _streams(sc.seed)

    def per_robot(value: float | tuple[float, float] | None, default: float) -> np.ndarray:
        if isinstance(value, tuple):
            return rng.uniform(value[0], value[1], n)
        return np.full(n, default if value is None else float(value))

    friction = per_robot(nz.friction, default_wheel_friction() if nz.friction is None else 0.0)
    payload = per_robot(nz.payload_mass, 0.0)
    for name, over in nz.robots:
        i = names.index(name)
        if over.friction is not None:
            friction[i] = over.friction
        if over.payload_mass is not None:
            payload[i] = over.payload_mass
    return PhysicalVariation(friction, payload)


class _SensorActuatorNoise:
    """Pose measurement and wheel actuation noise of ``[noise]``, seeded."""

    def __init__(self, rng: np.random.Generator, pose_std: np.ndarray,
                 wheel_std: float) -> None:
        self._rng = rng
        self._pose_std = pose_std
        self._wheel_std = wheel_std

    @classmethod
    def from_scenario(cls, sc: Scenario, n: int) -> _SensorActuatorNoise | None:
        nz = sc.noise
        if nz.position_std == 0.0 and nz.heading_std == 0.0 and nz.wheel_speed_std == 0.0:
            return None
        _, rng = _streams(sc.seed)
        return cls(rng, np.array([nz.position_std, nz.position_std, nz.heading_std]),
                   nz.wheel_speed_std)

    def measure(self, pose: np.ndarray) -> np.ndarray:
        """Measured poses (n, 3): truth + white Gaussian noise, heading wrapped."""
        if not self._pose_std.any():
            return pose
        out = pose + self._rng.standard_normal(pose.shape) * self._pose_std
        out[:, 2] = wrap(out[:, 2])
        return out

    def actuate(self, cmd: np.ndarray) -> np.ndarray:
        """Wheel commands (n, 2) with the actuation error added [rad/s]."""
        if self._wheel_std == 0.0:
            return cmd
        return cmd + self._rng.standard_normal(cmd.shape) * self._wheel_std




@dataclass
class Record:
    """Preallocated recording of a run.

    Attributes
    ----------
    t : (steps,) control-step times [s].
    series : name → (steps, robots) float arrays (see :data:`SERIES`):
        poses [m, rad], references, commanded wheel speeds after saturation
        and actual wheel speeds [rad/s], CC weights, Kp [1/s], OAC/VAC
        corrections K·Δω' [rad/s], |e_z| [m], gaps [m], formation-shape slot [m].
    saturated : (steps, robots) a wheel command exceeded its limit.
    convoy : (steps,) switching blend λ (0 formation, 1 convoy).
    steps : number of steps actually run.
    """

    t: np.ndarray
    series: dict[str, np.ndarray]
    saturated: np.ndarray
    convoy: np.ndarray
    steps: int = 0
    mode_switches: list[dict] = field(default_factory=list)
    contacts: ContactSamples | None = None
    final_pose: np.ndarray | None = None
    failure: str | None = None
    wall_time_s: float = 0.0

    table: np.ndarray | None = None

    @classmethod
    def allocate(cls, steps: int, robots: int) -> Record:
        """Zeroed arrays for ``steps`` control steps; ``series`` are views of ``table``."""
        table = np.zeros((len(SERIES), steps, robots))
        return cls(
            t=np.zeros(steps),
            series={k: table[i] for i, k in enumerate(SERIES)},
            saturated=np.zeros((steps, robots), dtype=bool),
            convoy=np.zeros(steps),
            table=table,
        )

    def trimmed(self) -> Record:
        """View of the first ``steps`` rows (after a run that stopped early)."""
        n = self.steps
        return Record(self.t[:n], {k: v[:n] for k, v in self.series.items()},
                      self.saturated[:n], self.convoy[:n], n, self.mode_switches,
                      self.contacts, self.final_pose, self.failure, self.wall_time_s,
                      None if self.table is None else self.table[:, :n])


def _gain_rows(sc: Scenario) -> dict[str, np.ndarray]:
    """Per-robot gain arrays: row 0 leader, rows 1.. followers."""
    lg, fg = sc.control.leader, sc.control.followers
    nf = len(sc.followers)

    def row(leader: float, follower: float) -> np.ndarray:
        return np.array([leader] + [follower] * nf, dtype=float)

    return {
        "ti": row(lg.ti, fg.ti), "k": row(lg.k, fg.k), "d0": row(lg.d0, fg.d0),
        "a_v": row(lg.a_v, fg.a_v), "a_phi": row(lg.a_phi, fg.a_phi),
        "k_oac": row(lg.k_oac, fg.k_oac), "k_vac": row(0.0, fg.k_vac),
        "k1_min": row(lg.k1_min, fg.k1_min), "k2_max": row(lg.k2_max, fg.k2_max),
        "k3_max": row(0.0, fg.k3_max), "d_ko": row(lg.d_ko, fg.d_ko),
        "d_kv": row(1.0, fg.d_kv),
    }


ProgressFn = Callable[[int, int], None]


class StepObserver(Protocol):
    """Something that streams a run while it happens (e.g. the MCAP sink).

    ``on_step(k, rec)`` is called after row ``k`` of ``rec`` has been written
    (``rec.steps == k + 1``); ``close(rec)`` once at the end, also after a
    physics failure or an interrupt.
    """

    def on_step(self, k: int, rec: Record) -> None: ...

    def close(self, rec: Record) -> None: ...


def simulate(prep: Prepared, progress: ProgressFn | None = None,
             observers: Sequence[StepObserver] = ()) -> Record:
    """Run the closed loop for the scenario's duration.

    A :class:`~formation_mj.world.plants.PhysicsError` ends the run early; the
    record then holds the steps done and ``failure`` says why. Observers
    see every step as it is recorded and are closed however the loop ends.
    """
    sc, plant, traj = prep.scenario, prep.plant, prep.trajectory
    g = plant.geometry
    n, nf = g.n_robots, g.n_robots - 1
    h = sc.control.control_period
    steps = sc.n_steps
    gains = _gain_rows(sc)
    fg = sc.control.followers
    fp = g.footprint_radius
    rows = {**gains, "wmax": g.wheel_speed_max, "footprint": fp}
    gain_table = np.array([rows[name] for name in GAIN_ROWS])
    kp_schedule = np.array([fg.kp_min, fg.kp_max, fg.d_c1, fg.d_c2], dtype=float)
    policy = SATURATION_POLICIES[sc.control.saturation]
    oac_leader = ObstacleFuzzy(sc.control.leader.d_ko).tables
    oac_followers = ObstacleFuzzy(fg.d_ko).tables
    vac = VehicleFuzzy(fg.d_kv).tables
    obstacles = ObstacleIndex(g.obstacle_centers, g.obstacle_radii).tables
    rec = Record.allocate(steps, n)

    pose = plant.poses()
    path = LeaderPath(pose[0], capacity=steps + 1)
    p_form = np.array([f.p for f in sc.followers], dtype=float)
    q_form = np.array([f.q for f in sc.followers], dtype=float)
    sw = sc.switching
    switch = FormationSwitch(
        p_form, q_form, fp[1:], g.obstacle_centers, g.obstacle_radii, sw.convoy_spacing,
        sw.ramp_distance, sw.margin, sw.lookahead, sw.hold_distance, traj.path.s,
        traj.path.xy, traj.path.heading, enabled=sw.enabled)
    switch.check_start(pose[0, :2], float(pose[0, 2]))
    switch_args = switch.kernel_args()

    # The leader's reference at every control step, computed at once.
    t_all = np.arange(steps) * h
    lead_xy, lead_phi, lead_vel = (np.ascontiguousarray(a, dtype=float)
                                   for a in traj.sample(t_all))
    lead_sigma = np.ascontiguousarray(traj.s_at(t_all), dtype=float)

    e_int = np.zeros((n, 2))
    kp = np.full(n, sc.control.leader.kp)
    prev_meas = np.ascontiguousarray(pose, dtype=float).copy()
    prev_ref = np.zeros((nf + 1, 2))
    scratch = np.empty((12, n))
    cmd = np.empty((n, 2))
    noise = _SensorActuatorNoise.from_scenario(sc, n)
    samples: list[ContactSamples] = []
    wall0 = time.perf_counter()
    k = 0
    try:
        for k in range(steps):
            pose = plant.poses()
            # What the controllers see: the measured pose ([noise], else the truth).
            meas = pose if noise is None else noise.measure(pose)
            rec.t[k] = k * h
            if control_step(
                    k, h, meas, pose, plant.wheel_speeds(), noise is not None,
                    lead_xy, lead_phi, lead_vel, lead_sigma,
                    path.s, path.xy, path.phi, path.count, path.heading0, path.min_step,
                    switch_args, obstacles, oac_leader, oac_followers, vac,
                    gain_table, kp_schedule, policy, e_int, kp, prev_meas, prev_ref,
                    scratch, cmd, rec.table, rec.saturated, rec.convoy):
                rec.mode_switches.append({"t": round(k * h, 9), "to": switch.mode})
            plant.step(cmd if noise is None else noise.actuate(cmd))
            samples.append(plant.contact_samples())
            rec.steps = k + 1
            for obs_ in observers:
                obs_.on_step(k, rec)
            if progress is not None and (k & 63) == 0:
                progress(k + 1, steps)
    except PhysicsError as exc:
        rec.failure = str(exc)
    finally:
        # Also on an interrupt: what was recorded, contacts included, is kept.
        rec.wall_time_s = time.perf_counter() - wall0
        rec.final_pose = plant.poses()
        rec.contacts = concat_samples(samples, geometric=plant.kind != "mujoco")
        for obs_ in observers:
            obs_.close(rec)
    if progress is not None:
        progress(rec.steps, steps)
    return rec


def contact_events(prep: Prepared, rec: Record) -> list[dict]:
    """Contact events of the run (merged per pair, see :mod:`formation_mj.world.contacts`)."""
    gap = (prep.scenario.physics.timestep if prep.plant.kind == "mujoco"
           else prep.scenario.control.control_period)
    assert rec.contacts is not None
    return merge_events(rec.contacts, prep.geometry.entity_names, gap=1.5 * gap)
