"""``formation-mj bench --lidar``: which planar scan is cheapest, measured.

Three ways to give every robot a 360° planar scan of R rays, on the bench's
scaling scenes (:func:`formation_mj.tools.scaling.scaling_scenario`: a leader
and N − 1 followers in a grid among 2N cylinders), robots driving at 5 rad/s
on both wheels, 5 physics steps per 10 ms control period:

``rangefinder``
    R MuJoCo ``rangefinder`` sensors per robot, one per site on the robot's
    base at the ``lidar`` site's position, rotated about z (a site's +z is
    its ray). MuJoCo evaluates sensors in every ``mj_step`` whether anyone
    reads them or not: the cost is the extra physics time per control period
    (``rangefinder_extra_us``), and with ``mjDSBL_SENSOR`` set for the first
    four steps of a period, the scan of the last step only
    (``rangefinder_last_extra_us``; that also disables every other sensor).
``multiray``
    One ``mj_multiRay`` per robot per control period from its ``lidar`` site
    (:class:`formation_mj.sensing.lidar.MultiRayScanner`).
``analytic``
    The exact ray–circle scan the sensing layer uses
    (:class:`formation_mj.sensing.lidar.Scanner`; the scan plane of this
    world cuts only upright cylinders).

Each row also checks that the three agree on the same state (largest range
difference over the rays all three hit, and the same misses). Costs are
medians over ``reps`` repetitions in µs per control period; compare them
within a row (the machine is noisy).
"""

from __future__ import annotations

import statistics
import time
from typing import Any

import numpy as np

#: Physics steps per control period of the scaling scenes (10 ms / 2 ms).
SUBSTEPS = 5


def _scene(n: int):
    """(spec, robot names, geometry) of the scaling scene with ``n`` robots."""
    from formation_mj.simulation import prepare
    from formation_mj.tools.scaling import scaling_scenario
    from formation_mj.world.scene import build_scene

    sc = scaling_scenario(n, 20.0)
    g = prepare(sc).geometry
    starts = np.array([sc.leader_start, *(f.start for f in sc.followers)], dtype=float)
    spec = build_scene(sc.robot_names, starts, g.wheel_speed_max, g.obstacle_centers,
                       g.obstacle_radii, sc.physics.timestep)
    return spec, sc.robot_names, g


def _ray_quat(theta: float) -> list[float]:
    """The rotation taking +z to (cos θ, sin θ, 0): 90° about (−sin θ, cos θ, 0)."""
    h = np.sqrt(0.5)
    return [h, -h * np.sin(theta), h * np.cos(theta), 0.0]


def add_rangefinders(spec: Any, names: tuple[str, ...], n_rays: int) -> None:
    """R ``rangefinder`` sensors on each robot's base at its ``lidar`` site."""
    import mujoco

    from formation_mj.sensing.lidar import ray_angles
    from formation_mj.world.diffdrive import BASE, LIDAR_SITE, scoped

    for name in names:
        body = spec.body(scoped(name, BASE))
        pos = list(spec.site(scoped(name, LIDAR_SITE)).pos)
        for j, th in enumerate(ray_angles(n_rays)):
            site = body.add_site(name=f"{name}/ray{j}", pos=pos, quat=_ray_quat(th))
            spec.add_sensor(name=f"{name}/range{j}", type=mujoco.mjtSensor.mjSENS_RANGEFINDER,
                            objtype=mujoco.mjtObj.mjOBJ_SITE, objname=site.name,
                            intprm=[1 << int(mujoco.mjtRayDataField.mjRAYDATA_DIST), 0, 0])


def _compiled(spec: Any) -> tuple[Any, Any]:
    import mujoco

    from formation_mj.world.diffdrive import START_KEY

    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key(START_KEY).id)
    mujoco.mj_forward(model, data)
    data.ctrl[:] = 5.0
    return model, data


def _periods(trial_s: float, budget_s: float) -> int:
    """Control periods that fill ``budget_s`` at ``trial_s`` each (3 to 200)."""
    return int(min(200, max(3, budget_s / max(trial_s, 1e-9))))


def _period_us(model: Any, data: Any, budget_s: float, reps: int, last_only: bool) -> float:
    """Median µs per control period (sensors in every step, or with ``last_only`` in
    the last step of each period only), over ``budget_s`` of periods per repetition."""
    import mujoco

    flag = int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
    opt = model.opt
    t0 = time.perf_counter()
    mujoco.mj_step(model, data, SUBSTEPS)
    periods = _periods(time.perf_counter() - t0, budget_s)

    def one() -> float:
        t0 = time.perf_counter()
        for _ in range(periods):
            if last_only:
                opt.disableflags |= flag
                mujoco.mj_step(model, data, SUBSTEPS - 1)
                opt.disableflags &= ~flag
                mujoco.mj_step(model, data)
            else:
                mujoco.mj_step(model, data, SUBSTEPS)
        return (time.perf_counter() - t0) / periods * 1e6

    return statistics.median(one() for _ in range(reps))


def _scan_us(model: Any, data: Any, scan: Any, budget_s: float, reps: int) -> float:
    """Median µs of ``scan()`` after each control period of physics."""
    import mujoco

    scan()  # kernels loaded outside the timing
    t0 = time.perf_counter()
    mujoco.mj_step(model, data, SUBSTEPS)
    scan()
    periods = _periods(time.perf_counter() - t0, budget_s)

    def one() -> float:
        total = 0.0
        for _ in range(periods):
            mujoco.mj_step(model, data, SUBSTEPS)
            t0 = time.perf_counter()
            scan()
            total += time.perf_counter() - t0
        return total / periods * 1e6

    return statistics.median(one() for _ in range(reps))


def _pose_index(model: Any, names: tuple[str, ...]) -> np.ndarray:
    """qpos addresses (n, 3) of the robots' x, y, yaw."""
    from formation_mj.world.scene import FleetIndex, obstacle_names

    return FleetIndex.from_model(model, names, obstacle_names(2 * len(names))).qpos_pose


def lidar_methods(ns: tuple[int, ...], rays: tuple[int, ...], budget_s: float = 0.3,
                  reps: int = 3, max_range: float = 3.0) -> list[dict[str, Any]]:
    """One row per (N, R): the three methods' cost and their agreement (module docstring)."""
    import mujoco

    from formation_mj.sensing.lidar import MultiRayScanner, Scanner

    out = []
    for n in ns:
        spec, names, g = _scene(n)
        model0, data0 = _compiled(spec)
        bare = _period_us(model0, data0, budget_s, reps, last_only=False)
        bare_last = _period_us(model0, data0, budget_s, reps, last_only=True)
        for r in rays:
            s, _, _ = _scene(n)
            add_rangefinders(s, names, r)
            m, d = _compiled(s)
            rf = _period_us(m, d, budget_s, reps, last_only=False)
            rf_last = _period_us(m, d, budget_s, reps, last_only=True)
            # Agreement on one state: the rangefinders' last readings are of the state
            # before the last step, so recompute the sensors at the current state.
            mujoco.mj_forward(m, d)
            adr = np.array([[m.sensor_adr[m.sensor(f"{nm}/range{j}").id] for j in range(r)]
                            for nm in names])
            from_rf = d.sensordata[adr].copy()
            from_rf = np.where((from_rf < 0) | (from_rf > max_range), np.inf, from_rf)
            multi = MultiRayScanner(m, names, r, max_range)
            from_multi = multi.scan(d)
            analytic = Scanner(g, r, max_range)
            from_circles = analytic.scan(np.ascontiguousarray(
                d.qpos[_pose_index(m, names)])).copy()
            hit = np.isfinite(from_rf) & np.isfinite(from_multi) & np.isfinite(from_circles)
            same = bool((np.isfinite(from_rf) == np.isfinite(from_multi)).all()
                        and (np.isfinite(from_multi) == np.isfinite(from_circles)).all())
            diff = max(float(np.abs(from_rf[hit] - from_multi[hit]).max(initial=0.0)),
                       float(np.abs(from_circles[hit] - from_multi[hit]).max(initial=0.0)))
            m0, d0 = _compiled(spec)
            multi0 = MultiRayScanner(m0, names, r, max_range)
            multiray = _scan_us(m0, d0, lambda mm=multi0, dd=d0: mm.scan(dd), budget_s, reps)
            m0, d0 = _compiled(spec)
            scanner, qpos = Scanner(g, r, max_range), _pose_index(m0, names)
            circles = _scan_us(m0, d0, lambda sc=scanner, dd=d0, q=qpos:
                               sc.scan(np.ascontiguousarray(dd.qpos[q])), budget_s, reps)
            out.append({
                "n_robots": n, "n_obstacles": 2 * n, "rays": r,
                "bare_period_us": bare,
                "rangefinder_extra_us": rf - bare,
                "rangefinder_last_extra_us": rf_last - bare_last,
                "multiray_us": multiray, "analytic_us": circles,
                "rangefinder_over_multiray": (rf - bare) / multiray,
                "multiray_over_analytic": multiray / circles,
                "max_range_difference_m": diff, "same_misses": same, "hits": int(hit.sum()),
            })
            del m, d
    return out
