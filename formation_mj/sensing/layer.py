"""The sensing layer of the loop: what the controllers know of the world, and when.

Between the plant and the controllers (docs/sensing.md). Each control step,
:meth:`Sensing.observe` turns the plant's state into the controllers'
:class:`~formation_mj.control.interface.Observation`:

* **pose** — with ``[sensing] estimator = "none"`` the latest pose fix that
  has arrived (``[sensing.pose]``: noise, rate, latency; the truth without
  fixes; the start pose before the first fix arrives); with ``"ekf"`` a
  per-robot EKF (:mod:`formation_mj.sensing.ekf`) predicting from the
  quantised wheel encoders and the gyro (read from the model's sensors,
  :meth:`formation_mj.world.plants.Plant.wheel_angles`) and corrected by the
  fixes as they arrive, latency replayed exactly;
* **wheels** — the actual wheel speeds (the truth);
* **obstacles** — with ``obstacles = "lidar"`` the nearest obstacle return of
  each robot's scan (:mod:`formation_mj.sensing.lidar`) instead of the map;
* **neighbours** — with ``neighbours = "comms"`` the states the robots
  broadcast over the radio (:mod:`formation_mj.sensing.comms`), as received;

and :meth:`Sensing.actuate` delays the commands by ``[actuation] latency_s``
(the robots hold still until the first command arrives) and adds the older
``[noise] wheel_speed_std`` error.

What the layer adds to the record is declared like a controller's signals
(:func:`declared`): the pose the controllers saw (``seen_x``, ``seen_y``,
``seen_phi``), its error against the truth (``pose_error`` [m],
``heading_error`` [rad]) and the age of the newest fix it rests on
(``fix_age`` [s]), the scan's obstacle gap (``scan_gap`` [m]) and the age of
each robot's state as the others hold it (``state_age`` [s]); the metrics
reduce them per robot (RMS and largest estimation error, mean and largest
state age). Runs without any of these keys get no layer at all: the
controllers see the truth, as before.

Random draws: the pose fixes and the actuation error from the run's noise
stream (as the older ``[noise]`` did, so those runs are unchanged), the
gyro, the scanner and the radio each from a stream of its own.

On the MuJoCo plant the encoders and the gyro are MuJoCo sensors, computed
before the last physics step of a period: their readings, and the EKF's
estimate, describe the robot one timestep (2 ms) before the control instant.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np

from formation_mj.control.interface import Observation, RobotMetric, Signal
from formation_mj.scenario import Scenario
from formation_mj.scenario.params import SCAN_REVIEW_PERIOD_S
from formation_mj.scenario.sensing_schema import latency_steps, period_steps
from formation_mj.sensing.comms import Radio, wheel_velocity_into
from formation_mj.sensing.ekf import FusedPoseLayer, PoseEKF
from formation_mj.sensing.lidar import Scanner, nearest_obstacle_return
from formation_mj.sensing.sensors import Encoders, Gyro, PoseFixes, pose_rows
from formation_mj.world.geometry import FleetGeometry, wrap_angle

#: The layer's signals about the pose the controllers saw.
POSE_SIGNALS: tuple[Signal, ...] = (
    Signal("seen_x", "m", "x the controllers saw (estimate or latest fix)", "pose seen"),
    Signal("seen_y", "m", "y the controllers saw", "pose seen"),
    Signal("seen_phi", "rad", "heading the controllers saw", "pose seen"),
    Signal("pose_error", "m", "distance from the pose the controllers saw to the truth",
           "estimation error"),
    Signal("heading_error", "rad", "heading the controllers saw minus the truth, wrapped",
           "estimation error"),
    Signal("fix_age", "s", "age of the newest pose fix the pose rests on (0: the truth)",
           "estimation error"),
)
#: The scan's nearest obstacle, as the OAC gets it.
LIDAR_SIGNALS: tuple[Signal, ...] = (
    Signal("scan_gap", "m", "gap to the nearest obstacle return of the robot's scan (eq. 6; "
           "nan: none in range)", "perception"),
)
#: The radio's: how old each robot's state is where the others hold it.
COMMS_SIGNALS: tuple[Signal, ...] = (
    Signal("state_age", "s", "age of this robot's state as the others hold it (radio)",
           "communication"),
)
COMMS_METRICS: tuple[RobotMetric, ...] = (
    RobotMetric("mean_state_age_s", "state_age", "mean", "s",
                "mean age of this robot's state as the others held it"),
    RobotMetric("max_state_age_s", "state_age", "max", "s",
                "largest age of this robot's state as the others held it"),
)
#: (``[expect]`` limits ``max_pose_error_m`` and ``max_state_age_s``:
#: :mod:`formation_mj.scenario.expect`.)
POSE_METRICS: tuple[RobotMetric, ...] = (
    RobotMetric("rms_pose_error_m", "pose_error", "rms", "m",
                "RMS distance from the pose the controllers saw to the truth"),
    RobotMetric("max_pose_error_m", "pose_error", "max", "m",
                "largest distance from the pose the controllers saw to the truth"),
    RobotMetric("rms_heading_error_rad", "heading_error", "rms", "rad",
                "RMS heading error of what the controllers saw"),
)


def sees_truth(sc: Scenario) -> bool:
    """Whether the controllers of ``sc`` see the true poses at once (no pose layer)."""
    s = sc.sensing
    return (s.estimator == "none" and s.pose.std_m == 0.0 and s.pose.heading_std_rad == 0.0
            and s.pose.rate_hz is None and s.pose.latency_s == 0.0)


def active(sc: Scenario) -> bool:
    """Whether ``sc`` needs the sensing layer at all."""
    return (not sees_truth(sc) or sc.actuation.latency_s > 0.0
            or sc.noise.wheel_speed_std > 0.0 or sc.sensing.obstacles != "map"
            or sc.sensing.neighbours != "truth")


def declared(sc: Scenario) -> tuple[tuple[Signal, ...], tuple[RobotMetric, ...]]:
    """The signals and metrics the layer adds to a run of ``sc`` (none for the ideal one)."""
    signals: tuple[Signal, ...] = ()
    metrics: tuple[RobotMetric, ...] = ()
    if not sees_truth(sc):
        signals, metrics = POSE_SIGNALS, POSE_METRICS
    if sc.sensing.obstacles == "lidar":
        signals = (*signals, *LIDAR_SIGNALS)
    if sc.sensing.neighbours == "comms":
        signals, metrics = (*signals, *COMMS_SIGNALS), (*metrics, *COMMS_METRICS)
    return signals, metrics


class Sensing:
    """The sensing layer of one run (module docstring).

    Parameters
    ----------
    sc : the scenario.
    geometry : the compiled model's geometry (wheel radius for the odometry).
    start : (n, 3) the true start poses.
    noise_rng : the run's noise stream (pose fixes, actuation error).
    sensor_rng : the stream of the gyro.
    lidar_rng : the stream of the scanner's noise and dropouts.
    comms_rng : the stream of the radio's losses.
    """


    def __init__(self, sc: Scenario, geometry: FleetGeometry, start: np.ndarray,
                 noise_rng: np.random.Generator, sensor_rng: np.random.Generator,
                 lidar_rng: np.random.Generator | None = None,
                 comms_rng: np.random.Generator | None = None) -> None:
        self._sc = sc
        cfg = sc.sensing
        h = sc.control.control_period
        self._h = h
        n = geometry.n_robots
        self._n = n
        self._noise_rng, self._sensor_rng = noise_rng, sensor_rng
        self._truth_only = sees_truth(sc)
        p = cfg.pose
        self._fixes = PoseFixes(n, period_steps(p.rate_hz, h, "sensing.pose.rate_hz"),
                                latency_steps(p.latency_s, h, "sensing.pose.latency_s"),
                                p.std_m, p.heading_std_rad, p.heading)
        self._seen = np.array(start, dtype=float)
        self._seen[:, 2] = wrap_angle(self._seen[:, 2])
        self._fix_stamp = np.zeros(n, dtype=np.int64)  # the start pose counts as a fix at 0
        self._wheel_std = sc.noise.wheel_speed_std
        delay = latency_steps(sc.actuation.latency_s, h, "actuation.latency_s")
        self._queue: deque[np.ndarray] = deque(np.zeros((n, 2)) for _ in range(delay))
        self._ekf: PoseEKF | None = None
        self._fused: FusedPoseLayer | None = None
        self._velocity = np.empty((n, 2))
        self._r = np.asarray(geometry.wheel_radius, dtype=float)
        if cfg.estimator == "ekf":
            self._encoders = Encoders(cfg.encoders.ticks_per_rev)
            self._gyro = Gyro(cfg.gyro.std_rad_s, cfg.gyro.bias_rad_s)
            q = np.array([cfg.ekf.q_xy, cfg.ekf.q_xy, cfg.ekf.q_phi])
            self._ekf = PoseEKF(self._seen, np.diag([1e-6, 1e-6, 1e-4]), q,
                                buffer_steps=self._fixes.latency_steps + 2)
        self._footprint = np.ascontiguousarray(geometry.footprint_radius, dtype=float)
        self._scanner: Scanner | None = None
        if cfg.obstacles == "lidar":
            li = cfg.lidar
            self._scanner = Scanner(geometry, li.rays, li.range_m, li.std_m, li.dropout)
            self._lidar_rng = lidar_rng
            self._gap, self._bearing = np.empty(n), np.empty(n)
            self._scan_every = max(1, round(SCAN_REVIEW_PERIOD_S / h))
        #: (step, ranges (n, R) float32) of the scans kept for review.
        self.scans: list[tuple[int, np.ndarray]] = []
        self._radio: Radio | None = None
        if cfg.neighbours == "comms":
            c = sc.comms
            self._radio = Radio(self._seen, period_steps(c.rate_hz, h, "comms.rate_hz"),
                                latency_steps(c.latency_s, h, "comms.latency_s"), c.loss,
                                comms_rng)
        self._rows = (len(POSE_SIGNALS) if not self._truth_only else 0,
                      (len(POSE_SIGNALS) if not self._truth_only else 0)
                      + (len(LIDAR_SIGNALS) if self._scanner is not None else 0))

    def reset(self, plant: Any) -> None:
        """Start the odometry from the plant's sensors (the EKF needs them)."""
        if self._ekf is None:
            return
        plant.enable_sensors()
        enc = self._encoders
        gyro = self._gyro
        self._fused = FusedPoseLayer(
            self._ekf, self._fixes, enc.read(plant.wheel_angles()),
            gyro.read(plant.yaw_rates(), self._sensor_rng), enc.resolution, gyro.bias,
            gyro.noise_std, enc.increment_variance, self._r, self._h)

    def observe(self, k: int, truth: np.ndarray, plant: Any, obs: Observation,
                signals: np.ndarray) -> None:
        """Fill ``obs.pose`` with what the controllers know at step k, ``signals`` with
        the layer's rows (:data:`POSE_SIGNALS`); ``truth`` (n, 3) the true poses."""
        if self._truth_only:
            obs.pose = truth
            self._perceive(k, truth, truth, obs, signals)
            return
        if self._fused is not None:  # the EKF: fixes, odometry, filter in one call
            self._seen = self._fused.step(k, truth, plant.wheel_angles(), plant.yaw_rates(),
                                          self._noise_rng, self._sensor_rng, signals)
            obs.pose = self._seen
            self._perceive(k, truth, self._seen, obs, signals)
            return
        fixes = self._fixes
        fixes.sample(k, truth, self._noise_rng)
        for fix in fixes.deliver(k):
            self._seen = fix.z
            self._fix_stamp[:] = fix.stamp
        obs.pose = self._seen
        pose_rows(self._seen, truth, self._fix_stamp, k, self._h, signals)
        self._perceive(k, truth, self._seen, obs, signals)

    def _perceive(self, k: int, truth: np.ndarray, seen: np.ndarray, obs: Observation,
                  signals: np.ndarray) -> None:
        """The radio's neighbours (``neighbours = "comms"``) and the scan's nearest
        obstacle (``obstacles = "lidar"``) into ``obs``."""
        shared = seen
        radio = self._radio
        if radio is not None:
            wheel_velocity_into(seen, obs.wheels, self._r, self._velocity)
            radio.broadcast(k, seen, self._velocity)
            radio.deliver(k)
            obs.neighbours, obs.neighbour_velocity = radio.pose, radio.velocity
            obs.neighbour_stamp = radio.stamp
            radio.age_s(k, self._h, out=signals[self._rows[1]])
            shared = radio.pose
        scanner = self._scanner
        if scanner is None:
            return
        ranges = scanner.scan(truth, self._lidar_rng)
        li = self._sc.sensing.lidar
        nearest_obstacle_return(ranges, scanner.angles, seen, shared, self._footprint,
                                li.margin_m, li.range_m, self._gap, self._bearing)
        obs.obstacle_gap, obs.obstacle_bearing = self._gap, self._bearing
        signals[self._rows[0]] = np.where(np.isfinite(self._gap), self._gap, np.nan)
        if k % self._scan_every == 0:
            self.scans.append((k, ranges.astype(np.float32)))

    @property
    def drops(self) -> list[tuple[int, np.ndarray]]:
        """The radio's lost broadcasts: (step, senders) (none without the radio)."""
        return [] if self._radio is None else self._radio.drops

    def actuate(self, cmd: np.ndarray) -> np.ndarray:
        """The command the plant gets now: ``cmd`` after the actuation latency, with the
        actuation error."""
        if self._queue:
            self._queue.append(cmd.copy())
            cmd = self._queue.popleft()
        if self._wheel_std > 0.0:
            cmd = cmd + self._noise_rng.standard_normal(cmd.shape) * self._wheel_std
        return cmd

    def summary(self) -> dict[str, Any]:
        """Run-level numbers for ``metrics.json`` ``sensing``."""
        cfg = self._sc.sensing
        out: dict[str, Any] = {
            "estimator": cfg.estimator, "obstacles": cfg.obstacles,
            "neighbours": cfg.neighbours, "path_sampling": cfg.sampling,
            "pose_fixes_taken": (self._fixes.taken if self._fused is None
                                 else self._fused.taken),
        }
        if self._ekf is not None:
            out["pose_fixes_dropped"] = int(self._ekf.dropped.sum())
        if self._radio is not None:
            out["messages_sent"] = self._radio.sent
            out["messages_lost"] = self._radio.lost
        return out
