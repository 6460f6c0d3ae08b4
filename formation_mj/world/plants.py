"""Two plants behind one interface: MuJoCo physics and the ideal kinematics.

The controllers only see :class:`Plant`: poses in, wheel commands out, one
control period per :meth:`Plant.step`. Both plants clip the commands to the
same limits, ``±wheel_speed_max`` read from the compiled model's actuator
ctrlrange (:func:`formation_mj.world.scene.fleet_geometry`), and both take their
geometry from that model (:func:`make_plant` compiles the scene for both).

* :class:`MujocoPlant`: ``control_period / timestep`` calls of
  ``mujoco.mj_step`` per control period; the wheel velocity actuators'
  ctrlrange does the clipping. Contacts are classified at every physics step.
* :class:`KinematicPlant`: eq. 1 of Cosic et al. (2013),

  .. math::

     \\dot x = \\tfrac{r}{2}\\cos\\varphi\\,(\\omega_L+\\omega_D),\\quad
     \\dot y = \\tfrac{r}{2}\\sin\\varphi\\,(\\omega_L+\\omega_D),\\quad
     \\dot\\varphi = \\tfrac{r}{2b}(\\omega_D-\\omega_L),

  integrated exactly over the control period with the wheel speeds held:
  an arc of a circle, or a straight line when the yaw rate is 0.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol, runtime_checkable

import mujoco
import numpy as np
from numba import njit

from formation_mj.world.contacts import (
    ContactCollector,
    ContactSamples,
    GeometricOverlaps,
    classify_contacts,
)
from formation_mj.world.diffdrive import BUMPER, ENCODERS, GYRO, scoped
from formation_mj.world.geometry import (
    FleetGeometry,
    GridTables,
    ObstacleIndex,
    grid_tables,
    nearest_by_gap,
    wrap1,
    wrap_angle,
)
from formation_mj.world.scene import (
    FleetIndex,
    PhysicalVariation,
    compile_scene,
    fleet_geometry,
    obstacle_names,
)

PLANT_KINDS = ("mujoco", "kinematic")

_WARNING_NAMES = tuple(mujoco.mjtWarning(i).name for i in range(int(mujoco.mjtWarning.mjNWARNING)))


class PhysicsError(RuntimeError):
    """The simulated state became non-finite or MuJoCo raised a warning."""


@runtime_checkable
class Plant(Protocol):
    """What the controllers may use of a plant.

    Attributes
    ----------
    geometry : FleetGeometry
        Geometry and wheel limits, read from the compiled model.
    control_period : float
        Time advanced by one :meth:`step` [s].
    kind : str
        ``"mujoco"`` or ``"kinematic"``.
    time : float
        Simulated time since the start [s] (read-only).
    """

    geometry: FleetGeometry
    control_period: float
    kind: str

    @property
    def time(self) -> float: ...

    def poses(self) -> np.ndarray:
        """Poses (n, 3): x [m], y [m], phi [rad] in (-pi, pi]."""
        ...

    def wheel_speeds(self) -> np.ndarray:
        """Actual [left, right] wheel angular speeds (n, 2) [rad/s]."""
        ...

    def step(self, wheel_cmd: np.ndarray) -> None:
        """Apply [left, right] wheel commands (n, 2) [rad/s] for one control period."""
        ...

    def contact_samples(self) -> ContactSamples:
        """Contact samples since the last call (then cleared)."""
        ...

    def enable_sensors(self) -> None:
        """Compute the robots' sensors from now on (off by default: a run without
        sensing does not pay for them)."""
        ...

    def wheel_angles(self) -> np.ndarray:
        """The wheel encoders' angles (n, 2) [rad], [left, right], unquantised."""
        ...

    def yaw_rates(self) -> np.ndarray:
        """The gyros' yaw rates (n,) [rad/s]."""
        ...


@njit(cache=True)
def _all_finite(a: np.ndarray) -> bool:
    """No NaN or inf in ``a`` (one compiled pass, no temporary)."""
    for v in a.flat:
        if not np.isfinite(v):
            return False
    return True


@njit(cache=True)
def _gather_poses(qpos: np.ndarray, index: np.ndarray, out: np.ndarray) -> None:
    """out[i] = qpos[index[i]] (x [m], y [m], yaw [rad]), the yaw wrapped to (-pi, pi]."""
    for i in range(index.shape[0]):
        out[i, 0] = qpos[index[i, 0]]
        out[i, 1] = qpos[index[i, 1]]
        out[i, 2] = wrap1(qpos[index[i, 2]])


@njit(cache=True)
def _safe_periods(qpos: np.ndarray, qvel: np.ndarray, qpos_pose: np.ndarray,
                  qvel_xy: np.ndarray, footprint: np.ndarray, plain_obstacles: tuple,
                  accel: float, period: float, slack: float) -> int:
    """:meth:`MujocoPlant._safe_periods` on the raw arrays (see there); ``slack`` [m].

    ``plain_obstacles``: the obstacles' :class:`GridTables` as a plain tuple
    (:func:`~formation_mj.world.geometry.plain`).
    """
    obstacles = GridTables(*plain_obstacles)
    n = qpos_pose.shape[0]
    x, y, speed = np.empty(n), np.empty(n), np.empty(n)
    for i in range(n):
        x[i], y[i] = qpos[qpos_pose[i, 0]], qpos[qpos_pose[i, 1]]
        speed[i] = np.hypot(qvel[qvel_xy[i, 0]], qvel[qvel_xy[i, 1]])
    horizon = np.inf
    if obstacles.x.size:
        for i in range(n):
            gap, _ = nearest_by_gap(obstacles, x[i], y[i])
            gap = max(gap - footprint[i] - slack, 0.0)
            # (v + a T) T = gap  ->  T = (-v + sqrt(v^2 + 4 a gap)) / (2 a)
            t = (np.sqrt(speed[i] * speed[i] + 4.0 * accel * gap) - speed[i]) / (2.0 * accel)
            horizon = min(horizon, t)
    if n >= 2:
        # Centre distances to the nearest other robot, against the largest
        # footprint and speed (only more conservative).
        robots = grid_tables(x, y, np.zeros(n), n <= 32, 0.0)
        fp_max, v_max = footprint.max(), speed.max()
        for i in range(n):
            dist, _ = nearest_by_gap(robots, x[i], y[i], i, 0.0)
            gap = max(dist - footprint[i] - fp_max - slack, 0.0)
            # (v_i + v_max) T + 2 a T^2 = gap
            v = speed[i] + v_max
            t = (np.sqrt(v * v + 8.0 * accel * gap) - v) / (4.0 * accel)
            horizon = min(horizon, t)
    if not np.isfinite(horizon):
        return 1 << 30
    return int(horizon // period)


def _checked_command(wheel_cmd: np.ndarray, n: int) -> np.ndarray:
    cmd = np.asarray(wheel_cmd, dtype=float)
    if cmd.shape != (n, 2):
        raise ValueError(f"wheel_cmd must have shape ({n}, 2), got {cmd.shape}")
    if not _all_finite(cmd):
        raise ValueError(f"wheel_cmd must be finite, got {cmd}")
    return cmd


def _check_period(control_period: float) -> float:
    if not (np.isfinite(control_period) and control_period > 0):
        raise ValueError(f"control_period must be positive, got {control_period}")
    return float(control_period)


class MujocoPlant:
    """MuJoCo physics plant.

    Parameters
    ----------
    model : mujoco.MjModel
        Scene compiled by :func:`formation_mj.world.scene.compile_scene`.
    data : mujoco.MjData
        Its data at the start state; the plant owns it from now on.
    index : FleetIndex
        Index arrays of ``model``.
    geometry : FleetGeometry
        :func:`formation_mj.world.scene.fleet_geometry` of ``model``.
    control_period : float
        Control period [s]; a whole multiple of ``model.opt.timestep``.
    contact_screen : bool, optional
        Skip contact classification while no two entities can touch
        (default True). The test is conservative: footprint gaps are
        compared with the distance each robot can travel from its current
        planar speed with its acceleration bounded by twice the wheels'
        traction limit (2·mu_max·g, mu_max the largest wheel friction in the
        compiled model), so the samples are the same as without the screen.
        It gives the number of whole control periods during which no contact
        is possible and is not evaluated again before they have passed
        (without contacts nothing else can accelerate a robot faster).

    Raises
    ------
    ValueError
        If ``control_period`` is not a whole multiple of the timestep.
    """

    kind = "mujoco"

    def __init__(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        index: FleetIndex,
        geometry: FleetGeometry,
        control_period: float,
        contact_screen: bool = True,
    ) -> None:
        control_period = _check_period(control_period)
        dt = float(model.opt.timestep)
        ratio = control_period / dt
        nsub = round(ratio)
        if nsub < 1 or abs(ratio - nsub) > 1e-9 * ratio:
            raise ValueError(
                f"control_period {control_period} s is not a whole multiple of the "
                f"physics timestep {dt} s (ratio {ratio})"
            )
        self.model = model
        self.data = data
        self.index = index
        self.geometry = geometry
        self.control_period = control_period
        self.n_substeps = nsub
        self.contact_screen = contact_screen
        self._dt = dt
        self._periods = 0
        self._act = index.actuator.reshape(-1)
        self._collector = ContactCollector(geometric=False)
        self._warnings = self._warning_counts()
        self._warning_total = int(data.warning.number.sum())
        self._obstacles = ObstacleIndex(geometry.obstacle_centers, geometry.obstacle_radii)
        self._screen_until = 0
        wheels = index.geom_entity < 0  # not a bumper / obstacle: floor, wheels, visuals
        mu_max = float(model.geom_friction[wheels, 0].max()) if wheels.any() else 0.0
        #: Bound on a robot's planar acceleration without contacts [m/s^2]:
        #: twice the traction limit mu_max * g.
        self.accel_bound = 2.0 * max(mu_max, 1e-3) * float(np.linalg.norm(model.opt.gravity))
        self._qpos_pose = np.ascontiguousarray(index.qpos_pose, dtype=np.int64)
        self._qvel_xy = np.ascontiguousarray(index.qvel_pose[:, :2], dtype=np.int64)
        # The robots' sensors are computed only once a run asks for them.
        model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
        names = geometry.robot_names

        def adr(robot: str, sensor: str) -> int:
            return int(model.sensor_adr[model.sensor(scoped(robot, sensor)).id])

        self._encoder_adr = np.array([[adr(r, e) for e in ENCODERS] for r in names],
                                     dtype=np.int64).reshape(-1, 2)
        # The gyro's three components: z (the third) is the yaw rate.
        self._gyro_adr = np.array([adr(r, GYRO) + 2 for r in names], dtype=np.int64)

    @property
    def time(self) -> float:
        """Simulated time since the plant was created [s]."""
        return self._periods * self.control_period

    def poses(self) -> np.ndarray:
        """Poses (n, 3) from qpos: x [m], y [m], phi [rad] wrapped to (-pi, pi]."""
        q = np.empty((self.geometry.n_robots, 3))
        _gather_poses(self.data.qpos, self._qpos_pose, q)
        return q

    def wheel_speeds(self) -> np.ndarray:
        """Wheel joint speeds (n, 2) [rad/s], [left, right]."""
        return self.data.qvel[self.index.qvel_wheel]

    def enable_sensors(self) -> None:
        """Compute the sensors of ``diffdrive.xml`` in every physics step from now on."""
        self.model.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
        mujoco.mj_forward(self.model, self.data)  # readings at the current state

    def wheel_angles(self) -> np.ndarray:
        """The ``jointpos`` encoders (n, 2) [rad]: after a period, the state one physics
        step before its end (MuJoCo computes sensors before integrating)."""
        return self.data.sensordata[self._encoder_adr]

    def yaw_rates(self) -> np.ndarray:
        """The gyros' z components (n,) [rad/s], at the encoders' instant."""
        return self.data.sensordata[self._gyro_adr]

    def _warning_counts(self) -> tuple[int, ...]:
        return tuple(self.data.warning.number[: len(_WARNING_NAMES)].tolist())

    def _safe_periods(self) -> int:
        """Whole control periods from now during which no two entities can touch.

        Each robot travels at most (v + A·T)·T in a time T (a robot's planar
        speed grows by at most A = :attr:`accel_bound` per second without
        contacts); a pair can touch only once its gap is within the sum of
        the two reaches. The nearest obstacle and the nearest other robot come
        from the grid index (:func:`formation_mj.world.geometry.nearest_by_gap`);
        robot pairs are checked against the largest speed and footprint,
        which only makes the screen more conservative.
        0 means a contact is possible within the next period.
        """
        d = self.data
        return _safe_periods(d.qpos, d.qvel, self._qpos_pose, self._qvel_xy,
                             self.geometry.footprint_radius, self._obstacles.plain_tables,
                             self.accel_bound, self.control_period, 1e-3)

    def step(self, wheel_cmd: np.ndarray) -> None:
        """Apply wheel commands and advance one control period.

        Parameters
        ----------
        wheel_cmd : ndarray, shape (n, 2)
            [left, right] wheel speed commands [rad/s]; the actuators'
            ctrlrange clips them to ±wheel_speed_max.

        Raises
        ------
        ValueError
            If the command has the wrong shape or is not finite.
        PhysicsError
            If MuJoCo raised a warning or the state is not finite after the
            period.
        """
        m, d = self.model, self.data
        cmd = _checked_command(wheel_cmd, self.geometry.n_robots)
        d.ctrl[self._act] = cmd.reshape(-1)
        if not self.contact_screen:
            watch = True
        elif self._periods >= self._screen_until:
            safe = self._safe_periods()
            watch = safe == 0
            self._screen_until = self._periods + max(safe, 1)
        else:
            watch = False
        base = self._periods * self.n_substeps
        dt = self._dt
        geom_entity = self.index.geom_entity
        collector = self._collector
        step = mujoco.mj_step
        if not watch:  # the screen proved no contact possible: one call for the period
            step(m, d, self.n_substeps)
        else:
            for j in range(self.n_substeps):
                step(m, d)
                if d.ncon:
                    con = d.contact
                    found = classify_contacts(con.geom, con.dist, con.pos, geom_entity)
                    if found is not None:
                        collector.add((base + j) * dt, *found)
        t0, t1 = self.time, (self._periods + 1) * self.control_period
        self._periods += 1
        self._check_state(t0, t1)

    def _check_state(self, t0: float, t1: float) -> None:
        if int(self.data.warning.number.sum()) != self._warning_total:
            self._raise_warnings(t0, t1)
        d = self.data
        if not (_all_finite(d.qpos) and _all_finite(d.qvel)):
            raise PhysicsError(f"non-finite state at t = {t1:.6g} s (qpos or qvel)")

    def _raise_warnings(self, t0: float, t1: float) -> None:
        counts = self._warning_counts()
        self._warning_total = int(self.data.warning.number.sum())
        if counts != self._warnings:
            fired = [
                f"{_WARNING_NAMES[i]} x{new - old} ({self._describe(i)})"
                for i, (new, old) in enumerate(zip(counts, self._warnings, strict=True))
                if new != old
            ]
            self._warnings = counts
            raise PhysicsError(
                f"MuJoCo warning during the control period t = [{t0:.6g}, {t1:.6g}] s: "
                + ", ".join(fired)
                + " (MuJoCo has reset the data; the run is invalid)"
            )

    def _describe(self, warning: int) -> str:
        """Where a warning points: joint of the dof / qpos index it reports."""
        m = self.model
        info = int(self.data.warning[warning].lastinfo)
        kind = mujoco.mjtWarning
        if warning in (kind.mjWARN_BADQVEL, kind.mjWARN_BADQACC) and 0 <= info < m.nv:
            return f"dof {info}, joint {m.joint(int(m.dof_jntid[info])).name}"
        if warning == kind.mjWARN_BADQPOS and 0 <= info < m.nq:
            jnt = int(np.searchsorted(m.jnt_qposadr, info, side="right") - 1)
            return f"qpos {info}, joint {m.joint(jnt).name}"
        return f"info {info}"

    def contact_samples(self) -> ContactSamples:
        """MuJoCo contact samples since the last call (then cleared)."""
        return self._collector.take()


class KinematicPlant:
    """Ideal plant: eq. 1 integrated exactly, vectorised over robots.

    Parameters
    ----------
    geometry : FleetGeometry
        Wheel radius r [m], half track b [m], limits [rad/s], footprints and
        obstacles [m], read from the compiled model.
    starts : ndarray, shape (n, 3)
        Start poses [x m, y m, phi rad].
    control_period : float
        Control period T [s].
    contact_height : float, optional
        z of the geometric contact points [m] (default 0; :func:`make_plant`
        passes the bumper centre height).

    Notes
    -----
    With v = r/2 (wL + wD) and w = r/(2b) (wD - wL) held over T, h = w T::

        phi(T) = phi + h
        x(T)   = x + v T sinc(h/2) cos(phi + h/2)
        y(T)   = y + v T sinc(h/2) sin(phi + h/2)

    with sinc(u) = sin(u)/u, which is the chord of the arc of radius v/w and
    tends to the straight line v T without cancellation as h -> 0 (numpy's
    ``sinc`` is exactly 1 at 0).
    """

    kind = "kinematic"

    def __init__(
        self,
        geometry: FleetGeometry,
        starts: np.ndarray,
        control_period: float,
        contact_height: float = 0.0,
    ) -> None:
        n = geometry.n_robots
        starts = np.asarray(starts, dtype=float)
        if starts.shape != (n, 3) or not np.isfinite(starts).all():
            raise ValueError(f"starts must be finite with shape ({n}, 3), got {starts.shape}")
        self.geometry = geometry
        self.control_period = _check_period(control_period)
        self._pose = starts.copy()
        self._pose[:, 2] = wrap_angle(self._pose[:, 2])
        self._wheels = np.zeros((n, 2))
        self._angles = np.zeros((n, 2))
        self._periods = 0
        self._r = np.asarray(geometry.wheel_radius, dtype=float)
        self._b = np.asarray(geometry.half_track, dtype=float)
        self._wmax = np.asarray(geometry.wheel_speed_max, dtype=float)[:, None]
        self._collector = ContactCollector(geometric=True)
        self._overlaps = GeometricOverlaps(
            np.asarray(geometry.footprint_radius, dtype=float),
            np.asarray(geometry.obstacle_centers, dtype=float).reshape(-1, 2),
            np.asarray(geometry.obstacle_radii, dtype=float),
            height=contact_height,
        )

    @property
    def time(self) -> float:
        """Simulated time since the start [s]."""
        return self._periods * self.control_period

    def poses(self) -> np.ndarray:
        """Poses (n, 3): x [m], y [m], phi [rad] in (-pi, pi]."""
        return self._pose.copy()

    def wheel_speeds(self) -> np.ndarray:
        """The last clipped command (n, 2) [rad/s] (zeros before the first step)."""
        return self._wheels.copy()

    def enable_sensors(self) -> None:
        """The ideal plant's sensors are exact and always available."""

    def wheel_angles(self) -> np.ndarray:
        """Wheel angles (n, 2) [rad]: the applied commands integrated over the periods."""
        return self._angles.copy()

    def yaw_rates(self) -> np.ndarray:
        """Yaw rates (n,) [rad/s] of the last period, r (ω_R − ω_L) / (2b) (eq. 1)."""
        return self._r / (2.0 * self._b) * (self._wheels[:, 1] - self._wheels[:, 0])

    def step(self, wheel_cmd: np.ndarray) -> None:
        """Clip the commands to ±wheel_speed_max, move along eq. 1 for one period.

        Parameters
        ----------
        wheel_cmd : ndarray, shape (n, 2)
            [left, right] wheel speed commands [rad/s].

        Raises
        ------
        ValueError
            If the command has the wrong shape or is not finite.
        """
        cmd = _checked_command(wheel_cmd, self.geometry.n_robots)
        w = np.clip(cmd, -self._wmax, self._wmax)
        wl, wd = w[:, 0], w[:, 1]
        period = self.control_period
        v = 0.5 * self._r * (wl + wd)
        h = self._r / (2.0 * self._b) * (wd - wl) * period
        chord = v * period * np.sinc(h / (2.0 * np.pi))  # np.sinc(x) = sin(pi x)/(pi x)
        mid = self._pose[:, 2] + 0.5 * h
        self._pose[:, 0] += chord * np.cos(mid)
        self._pose[:, 1] += chord * np.sin(mid)
        self._pose[:, 2] = wrap_angle(self._pose[:, 2] + h)
        self._wheels = w
        self._angles += w * period
        self._periods += 1
        found = self._overlaps(self._pose[:, :2])
        if found is not None:
            self._collector.add(self.time, *found)

    def contact_samples(self) -> ContactSamples:
        """Geometric footprint overlaps after each step since the last call (then cleared)."""
        return self._collector.take()


def make_plant(
    kind: str,
    robot_names: Sequence[str],
    starts: np.ndarray,
    wheel_speed_max: np.ndarray,
    obstacle_centers: np.ndarray,
    obstacle_radii: np.ndarray,
    timestep: float,
    control_period: float,
    obstacle_height: float = 0.3,
    variation: PhysicalVariation | None = None,
) -> MujocoPlant | KinematicPlant:
    """Compile the scene and return the plant of the given kind.

    Both kinds compile the MJCF scene and read their geometry and limits
    from it (:func:`formation_mj.world.scene.fleet_geometry`).

    Parameters
    ----------
    kind : str
        ``"mujoco"`` or ``"kinematic"``.
    robot_names, starts, wheel_speed_max, obstacle_centers, obstacle_radii, timestep,
    obstacle_height
        As in :func:`formation_mj.world.scene.build_scene` (m, rad, rad/s, s).
    control_period : float
        Control period [s]; for ``"mujoco"`` a whole multiple of ``timestep``.
    variation : PhysicalVariation, optional
        Per-robot wheel friction and payload (MuJoCo only: the kinematic
        plant has neither friction nor mass).

    Raises
    ------
    ValueError
        For an unknown ``kind`` or invalid scene parameters.
    """
    if kind not in PLANT_KINDS:
        raise ValueError(f"unknown plant kind {kind!r}; expected one of {PLANT_KINDS}")
    model, data = compile_scene(
        robot_names,
        starts,
        wheel_speed_max,
        obstacle_centers,
        obstacle_radii,
        timestep,
        obstacle_height,
        variation if kind == "mujoco" else None,
    )
    obstacles = obstacle_names(len(np.asarray(obstacle_radii).reshape(-1)))
    geometry = fleet_geometry(model, robot_names, obstacles)
    if kind == "mujoco":
        index = FleetIndex.from_model(model, robot_names, obstacles)
        return MujocoPlant(model, data, index, geometry, control_period)
    bumper_z = float(data.geom_xpos[model.geom(scoped(geometry.robot_names[0], BUMPER)).id, 2])
    return KinematicPlant(geometry, starts, control_period, contact_height=bumper_z)
