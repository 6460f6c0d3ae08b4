"""Everything a run needs before its first step, checked before anything is written.

:func:`prepare` compiles the scene (both plants read their geometry from the
compiled MJCF model), checks the starts and the goal against the obstacles,
plans the leader's trajectory and loads the scenario's controller class. Every
problem is a :class:`~formation_mj.scenario.ScenarioError` naming the key.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from formation_mj.control.path import PlanningError
from formation_mj.control.trajectory import Trajectory, plan_leader_trajectory
from formation_mj.scenario import Scenario, ScenarioError
from formation_mj.scenario.params import NO_FILTER
from formation_mj.scenario.registry import SAFETY, declarations, load, missing_perception
from formation_mj.scenario.validation import Invalid
from formation_mj.sensing.layer import declared as sensing_declared
from formation_mj.world.geometry import FleetGeometry
from formation_mj.world.plants import Plant, make_plant
from formation_mj.world.scene import PhysicalVariation, default_wheel_friction


@dataclass(frozen=True)
class Prepared:
    """A scenario with its compiled plant, planned leader trajectory and controller class.

    Attributes
    ----------
    scenario : the validated scenario.
    plant : the plant, at the start poses.
    trajectory : the leader's planned trajectory.
    controller : the registered controller class (:mod:`formation_mj.scenario.registry`).
    variation : per-robot friction and payload applied to the MuJoCo model, if any.
    safety : the registered safety filter class (``[safety] filter``), or None.
    """

    scenario: Scenario
    plant: Plant
    trajectory: Trajectory
    controller: type
    variation: PhysicalVariation | None = None
    safety: type | None = None

    @property
    def geometry(self) -> FleetGeometry:
        return self.plant.geometry

    def declared(self) -> tuple[tuple[Any, ...], tuple[str, ...], tuple[Any, ...]]:
        """(signals, modes, metrics) of the run: the controller's, then the filter's.

        The record's signal columns, every sink's channels and the metrics'
        own reductions come from here.
        """
        signals, modes, metrics = declarations(self.controller)
        if self.safety is not None:
            f_signals, _, f_metrics = declarations(self.safety)
            signals, metrics = (*signals, *f_signals), (*metrics, *f_metrics)
        s_signals, s_metrics = sensing_declared(self.scenario)
        return (*signals, *s_signals), modes, (*metrics, *s_metrics)

    @property
    def n_filter_signals(self) -> int:
        """How many of :meth:`declared`'s signals, after the controller's, are the filter's
        (the sensing layer's follow)."""
        return 0 if self.safety is None else len(declarations(self.safety)[0])

    @property
    def n_controller_signals(self) -> int:
        """How many of :meth:`declared`'s signals are the controller's (the rest: the filter's)."""
        return len(declarations(self.controller)[0])


def _start_key(i: int) -> str:
    return "leader.start" if i == 0 else f"followers[{i}].start"


#: The run's independent random streams, in :func:`streams` order.
STREAMS: tuple[str, ...] = ("variation", "noise", "controller", "sensors", "lidar", "comms")


def streams(seed: int) -> tuple[np.random.Generator, ...]:
    """Independent seeded generators, named by :data:`STREAMS`: physical variation, the
    pose fixes and actuation error, the controller's own, the encoders and gyro, the
    scanner, the radio (appending a stream keeps the others' draws)."""
    return tuple(np.random.default_rng(s)
                 for s in np.random.SeedSequence(seed).spawn(len(STREAMS)))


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
    rng = streams(sc.seed)[0]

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


def _safety_filter(sc: Scenario, controller: type) -> type | None:
    """The scenario's safety filter class (None for ``"none"``), its signals checked
    against the controller's (one namespace)."""
    if sc.safety.filter == NO_FILTER:
        return None
    cls = load(sc.safety.filter, "safety.filter", SAFETY)
    mine = {s.name for s in declarations(controller)[0]}
    mine |= {s.name for s in sensing_declared(sc)[0]}
    clash = sorted(mine & {s.name for s in declarations(cls)[0]})
    if clash:
        raise Invalid("safety.filter", f"safety filter {sc.safety.filter!r} declares signals "
                      f"that controller {sc.control.controller!r} declares too: "
                      f"{', '.join(clash)}")
    return cls


def _check_perception(sc: Scenario, controller: type) -> None:
    """A controller must read what the scenario's perception gives it."""
    missing = missing_perception(sc, controller)
    if missing is not None:
        raise Invalid(*missing)


def prepare(sc: Scenario) -> Prepared:
    """Compile the scene, check the starts and the goal, plan the leader's path.

    Raises
    ------
    ScenarioError
        A start pose inside an obstacle, two robots overlapping at the start,
        the path start or goal inside an obstacle, no collision-free path, or
        a controller that cannot be loaded.
    """
    try:
        controller = load(sc.control.controller)
        _check_perception(sc, controller)
        safety = _safety_filter(sc, controller)
    except Invalid as bad:
        raise ScenarioError(sc.source, bad.key, bad.problem) from None
    starts = np.array([sc.leader_start, *(f.start for f in sc.followers)], dtype=float)
    centres = np.array([o.center for o in sc.obstacles], dtype=float).reshape(-1, 2)
    radii = np.array([o.radius for o in sc.obstacles], dtype=float)
    variation = draw_variation(sc)
    plant = make_plant(sc.plant, sc.robot_names, starts, sc.wheel_speed_max, centres, radii,
                       sc.physics.timestep, sc.control.control_period, variation=variation)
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
    return Prepared(sc, plant, traj, controller, variation if sc.plant == "mujoco" else None,
                    safety)
