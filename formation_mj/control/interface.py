"""The controller seam: what every controller gets, does and declares.

A controller is a class (found by name through the registry,
:mod:`formation_mj.scenario.registry`, which also checks the declarations
and parses the config table) with this shape, modelled on
dm_control's ``Task`` and python-control's named signals:

.. code-block:: python

    class MyController:
        description = "one line for `formation-mj controllers`"
        signals = (Signal("u", "rad/s", "what it is", group="panel title"),)
        modes = ("formation",)            # labels of StepOutput.mode; 0 = formation held
        metrics = ()                      # RobotMetric reductions of its signals

        @classmethod
        def parse_config(cls, table, key):   # optional: its [control.<name>] table
            ...                              # raise Invalid(key path, problem)

        def reset(self, setup: ControlSetup) -> None: ...
        def step(self, obs: Observation, out: StepOutput) -> str | None: ...

The loop (:func:`formation_mj.simulation.simulate`) builds one instance per
run with no arguments, calls :meth:`Controller.reset` once and then
:meth:`Controller.step` once per control period. ``step`` reads the measured
poses and wheel speeds and fills ``out``: the wheel commands (which the loop
limits to the wheel speeds of the model, flagging any command it had to
clip), the flags of the robots whose command the controller itself had to
limit, the reference each robot tracks where it has one, its declared
signals, and the mode. It may return the name of a mode it switches to on
this step (recorded in ``metrics.json`` as ``mode_switches``); a
controller that raises ends the run as a failure, with the steps done
written.

Everything a controller may know about the world comes in
:class:`ControlSetup`, read from the compiled model and the scenario. This
module, like every controller, never imports mujoco.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np

from formation_mj.control.trajectory import Trajectory
from formation_mj.scenario.params import SwitchingConfig
from formation_mj.world.geometry import FleetGeometry

#: A signal or metric name: a lower-case identifier (a parquet column, a JSON key).
NAME = re.compile(r"[a-z][a-z0-9_]*")
#: Reductions a :class:`RobotMetric` may apply to its signal over the run.
REDUCTIONS: tuple[str, ...] = ("max_abs", "max", "min", "mean", "rms")


@dataclass(frozen=True)
class Signal:
    """One per-robot time series a controller declares and fills each step.

    Attributes
    ----------
    name : column of ``timeseries.parquet`` and the MCAP/Rerun channel name.
    unit : its unit (``"m"``, ``"rad/s"``, ``"1"`` ...).
    description : one line, with the paper's equation where there is one.
    group : the panel it is drawn in (signals with the same group share one).
    """

    name: str
    unit: str
    description: str
    group: str = ""

    def __post_init__(self) -> None:
        if not NAME.fullmatch(self.name):
            raise ValueError(f"signal name {self.name!r} is not a lower-case identifier")


@dataclass(frozen=True)
class RobotMetric:
    """A per-robot number a controller adds to ``metrics.json``, reduced from a signal.

    Attributes
    ----------
    name : key in ``metrics.json`` ``robots.<robot>``.
    signal : the declared signal it reduces.
    reduce : one of :data:`REDUCTIONS`, over the control steps run.
    unit : unit of the value (an ``[expect]`` unit: ``"m"``, ``"rad/s"``,
        ``"s"``, ``"fraction"`` or ``"count"``).
    meaning : one line for messages and docs.
    followers_only : the leader has no such value.
    expect_key : the ``[expect]`` key that limits it (None: none).
    expect_kind : ``"min"`` (measured >= limit passes) or ``"max"``.
    """

    name: str
    signal: str
    reduce: str
    unit: str
    meaning: str
    followers_only: bool = False
    expect_key: str | None = None
    expect_kind: str = "max"

    def __post_init__(self) -> None:
        if self.reduce not in REDUCTIONS:
            raise ValueError(f"metric {self.name!r}: reduce must be one of {REDUCTIONS}")
        if self.expect_kind not in ("min", "max"):
            raise ValueError(f"metric {self.name!r}: expect_kind must be 'min' or 'max'")

    def value(self, series: np.ndarray) -> np.ndarray:
        """The reduction of ``series`` (steps, robots) over the steps, shape (robots,).

        NaN for every robot when no step was run.
        """
        x = np.asarray(series, dtype=float)
        if x.shape[0] == 0:
            return np.full(x.shape[1:], np.nan)
        if self.reduce == "max_abs":
            return np.abs(x).max(axis=0)
        if self.reduce == "max":
            return x.max(axis=0)
        if self.reduce == "min":
            return x.min(axis=0)
        if self.reduce == "mean":
            return x.mean(axis=0)
        return np.sqrt(np.mean(x * x, axis=0))


@dataclass(frozen=True)
class ControlSetup:
    """Everything a controller gets at reset.

    Attributes
    ----------
    robot_names : ``("leader", "follower1", ...)``; index 0 is the leader.
    roles : ``"leader"`` or ``"follower"`` per robot.
    geometry : wheel radius r, half track b, footprint (bumper) radius,
        wheel speed limits and the obstacles, read from the compiled model.
    plan : the leader's time-parameterised planned trajectory
        (:class:`~formation_mj.control.trajectory.Trajectory`:
        ``sample(t)`` → position [m], heading [rad], velocity [m/s];
        ``s_at(t)`` → arc length [m]; ``path`` the geometric path).
    p, q : (followers,) the formation shape of eq. (2): arc length behind the
        leader along its driven path [m], normal offset (+ = right) [m].
    switching : the scenario's formation ↔ convoy settings (paper §5).
    control_period : the controller's period T_s [s].
    steps : control steps in the run (for preallocation).
    start : (robots, 3) start poses x [m], y [m], φ [rad], as placed.
    rng : the controller's own seeded generator (from the scenario's seed).
    config : the validated ``[control.<name>]`` table (what ``parse_config``
        returned; None for a controller without one).
    path_sampling : how a controller that follows the realised leader path
        (eq. 2) samples it: ``"distance"`` or ``"progress"``
        (:class:`~formation_mj.control.references.LeaderPath`; ``[sensing]``).
    """

    robot_names: tuple[str, ...]
    roles: tuple[str, ...]
    geometry: FleetGeometry
    plan: Trajectory
    p: np.ndarray
    q: np.ndarray
    switching: SwitchingConfig
    control_period: float
    steps: int
    start: np.ndarray
    rng: np.random.Generator
    config: Any = None
    path_sampling: str = "distance"

    @property
    def n_robots(self) -> int:
        return len(self.robot_names)


@dataclass
class Observation:
    """What a controller sees at one control step (the loop updates it in place).

    Attributes
    ----------
    k : control step index.
    t : its time [s].
    pose : (robots, 3) each robot's own pose as it knows it, x [m], y [m],
        φ [rad] in (-π, π]: the truth, the latest pose fix or the estimate
        (``[sensing]``).
    wheels : (robots, 2) actual [left, right] wheel speeds [rad/s].
    obstacle_gap, obstacle_bearing : (robots,) the nearest obstacle from each
        robot's scan (eq. 6's gap to the footprint [m], ``inf`` none, and its
        angle from the heading [rad]), with ``[sensing] obstacles = "lidar"``;
        None: use the map (``ControlSetup.geometry``).
    neighbours, neighbour_velocity, neighbour_stamp : (robots, 3), (robots, 2),
        (robots,) each robot's last state received over the radio — pose
        x, y [m], φ [rad], velocity [m/s] and the control step it was taken at
        — with ``[sensing] neighbours = "comms"`` (one broadcast medium: every
        receiver holds the same); None: ``pose`` is what the robots know of
        each other too. Before a robot's first message arrives, its start
        state (taken at step 0, at rest).

    A controller that reads the optional fields lists them in its class
    attribute ``perception`` (``"lidar"``, ``"comms"``); a scenario that asks for
    one a controller does not read is refused.
    """

    k: int
    t: float
    pose: np.ndarray
    wheels: np.ndarray
    obstacle_gap: np.ndarray | None = None
    obstacle_bearing: np.ndarray | None = None
    neighbours: np.ndarray | None = None
    neighbour_velocity: np.ndarray | None = None
    neighbour_stamp: np.ndarray | None = None


@dataclass
class StepOutput:
    """What a controller fills at each step (arrays reused from step to step).

    Attributes
    ----------
    cmd : (robots, 2) [left, right] wheel commands [rad/s]. The loop clips
        them to ±``wheel_speed_max`` (and flags the robot as saturated).
    saturated : (robots,) the controller limited this robot's command itself
        (e.g. its own saturation policy); reset to False before every step.
    reference : (robots, 3) the pose each robot tracks, x* [m], y* [m], φ*
        [rad] (any branch; it is recorded wrapped), NaN where it has none.
    signals : (len(signals), robots) this step's values of the declared
        signals, in declaration order.
    mode : (1,) int64, index into the controller's ``modes`` (0 = the
        formation shape is held).
    """

    cmd: np.ndarray
    saturated: np.ndarray
    reference: np.ndarray
    signals: np.ndarray
    mode: np.ndarray

    @classmethod
    def allocate(cls, n_robots: int, n_signals: int) -> StepOutput:
        return cls(np.zeros((n_robots, 2)), np.zeros(n_robots, dtype=bool),
                   np.full((n_robots, 3), np.nan), np.zeros((n_signals, n_robots)),
                   np.zeros(1, dtype=np.int64))


@runtime_checkable
class Controller(Protocol):
    """The protocol every controller implements (see the module docstring)."""

    description: ClassVar[str]
    signals: ClassVar[tuple[Signal, ...]]
    modes: ClassVar[tuple[str, ...]]
    metrics: ClassVar[tuple[RobotMetric, ...]]

    def reset(self, setup: ControlSetup) -> None:
        """Start a run: build the controller's state from the setup."""
        ...

    def step(self, obs: Observation, out: StepOutput) -> str | None:
        """One control period: fill ``out``; return a mode switched to, or None."""
        ...
