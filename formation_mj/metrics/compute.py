"""Run metrics (``metrics.json``) computed from a :class:`~formation_mj.simulation.Record`.

Definitions (all per robot unless said otherwise):

- ``rms_tracking_error_m`` / ``max_tracking_error_m``: |e_z| (eq. 3) against
  the reference the controller gave the robot at that step (mode-aware for
  followers), over the steps where it gave one (None if never).
- ``rms_formation_error_m`` (followers): distance to the *formation-shape*
  slot (p_i, q_i) of eq. (2) on the leader's realised path, over the steps
  where the controller reports the formation shape held (its mode 0); a
  convoy is excluded by design.
- ``min_obstacle_clearance_m``: smallest footprint-to-obstacle gap d_TO over
  the run (negative = penetration, footprint = bumper radius).
- ``saturation_fraction``: fraction of control steps on which a wheel
  command exceeded the wheel limit before clipping.
- ``path_length_m``: driven distance.
- ``wheel_cmd_min_rad_s``, ``wheel_cmd_p1_rad_s``, ``wheel_cmd_p99_rad_s``,
  ``wheel_cmd_max_rad_s``: the range of the wheel commands sent (both
  wheels, every step; the paper's Fig. 6 shows them).
- ``min_robot_gap_m`` (run, and per robot): smallest footprint gap between
  any two robots (per robot: between it and any other), at control steps.
- ``closest_obstacle`` / ``closest_robot``: where that smallest gap happened,
  ``{"name", "t_s", "clearance_m"}`` / ``{"name", "t_s", "gap_m"}`` (None
  without obstacles / other robots).
- the controller's own per-robot metrics, reduced from its declared
  signals (:class:`formation_mj.control.interface.RobotMetric`), e.g.
  ``max_vac_correction_rad_s`` of ``cosic2013``.
- ``contacts`` (run): the plant's contact events (:func:`formation_mj.world.contacts.merge_events`):
  MuJoCo contacts classified at every physics step on the MuJoCo plant,
  geometric footprint overlaps after every control step on the kinematic
  plant (``"geometric": true``).
- ``geometric_overlaps`` (run, both plants): footprint overlaps of robots
  with obstacles and each other, computed geometrically from the poses at
  every control step (and the final pose) and merged the same way, marked
  ``"geometric": true``. On the kinematic plant they equal ``contacts``.
- ``safety`` (run): with ``[safety] filter``, the filter's name, label and
  settings and its run summary (``infeasible_steps`` and the filter's own
  counts); None without. ``safety_infeasible_steps`` repeats its
  ``infeasible_steps`` at the top level; the filter's per-robot metrics are
  in ``robots`` like the controller's.
- ``sensing`` (run): the sensing layer's summary (estimator, perception,
  pose fixes taken, radio messages sent and lost), None without the layer.
- ``controller_us_per_step`` / ``safety_us_per_step`` / ``sensing_us_per_step``
  (run): mean wall time of the controller's, the filter's and the sensing
  layer's step calls [µs]; with
  ``wall_time_s`` these are the timings (:data:`TIMING_KEYS`), which differ
  between reruns.
- ``reached_goal`` / ``goal_time_s``: the first control step at which the
  leader is within ``goal_tolerance`` of the goal and every follower within
  2·``goal_tolerance`` of its current reference (of its formation-shape slot
  where the controller gives none).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from formation_mj.scenario.registry import label
from formation_mj.simulation.loop import Prepared, Record, contact_events
from formation_mj.world.contacts import ContactSamples, merge_events
from formation_mj.world.geometry import ObstacleIndex


def _f(x: float) -> float | None:
    """JSON-safe float: inf/nan become None; rounded to 1e-9 for stable text."""
    x = float(x)
    return round(x, 9) if np.isfinite(x) else None


def _event_json(ev: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in ev.items():
        if isinstance(v, float | np.floating):
            out[k] = _f(v)
        elif isinstance(v, list | tuple | np.ndarray):
            out[k] = [_f(x) for x in v]
        else:
            out[k] = v
    return out


def config_json(config: Any) -> Any:
    """A controller's config as plain data: its ``as_dict()``, a dataclass's fields, or None."""
    if config is None:
        return None
    if callable(getattr(config, "as_dict", None)):
        return config.as_dict()
    if dataclasses.is_dataclass(config) and not isinstance(config, type):
        return dataclasses.asdict(config)
    return repr(config)


#: The keys of ``metrics.json`` that are wall-clock timings: they differ between
#: reruns of the same scenario and seed, and are left out when runs are compared.
TIMING_KEYS: tuple[str, ...] = ("wall_time_s", "controller_us_per_step", "safety_us_per_step",
                                 "sensing_us_per_step")


def _command_range(left: np.ndarray, right: np.ndarray) -> dict[str, float | None]:
    """The robot's wheel commands over the run, both wheels: min, 1st and 99th
    percentile, max [rad/s] (None before the first step)."""
    both = np.concatenate([left, right])
    keys = ("wheel_cmd_min_rad_s", "wheel_cmd_p1_rad_s", "wheel_cmd_p99_rad_s",
            "wheel_cmd_max_rad_s")
    if not both.size:
        return dict.fromkeys(keys)
    values = (both.min(), *np.percentile(both, [1.0, 99.0]), both.max())
    return {k: _f(v) for k, v in zip(keys, values, strict=True)}


def _us(seconds: float, steps: int) -> float | None:
    """Mean wall time per control step [µs] (timing: it differs between reruns)."""
    return round(1e6 * seconds / steps, 2) if steps else None


def _safety_json(prep: Prepared, r: Record) -> dict[str, Any] | None:
    """``safety``: the filter, its label and settings, and its run summary; None without."""
    sc = prep.scenario
    if prep.safety is None:
        return None
    return {"filter": sc.safety.filter,
            "label": label(sc.safety.filter, prep.safety, sc.safety.config),
            "config": config_json(sc.safety.config), **(r.safety or {})}


def _noise_json(prep: Prepared) -> dict[str, Any]:
    """The run's [noise] settings and the physical variation actually applied."""
    nz = prep.scenario.noise
    out: dict[str, Any] = {
        "position_std_m": nz.position_std,
        "heading_std_rad": nz.heading_std,
        "wheel_speed_std_rad_s": nz.wheel_speed_std,
    }
    v = prep.variation
    if v is not None:
        names = prep.geometry.robot_names
        out["wheel_friction"] = {n: _f(x) for n, x in zip(names, v.wheel_friction, strict=True)}
        out["payload_mass_kg"] = {n: _f(x) for n, x in zip(names, v.payload_mass, strict=True)}
    return out


def _poses_with_final(rec: Record, period: float) -> tuple[np.ndarray, np.ndarray]:
    """Times (k,) [s] and planar positions (k, n, 2) [m] at every control step + the end."""
    xy = np.stack([rec.series["x"], rec.series["y"]], axis=-1)
    t = rec.t
    if rec.final_pose is not None:
        xy = np.concatenate([xy, np.asarray(rec.final_pose)[None, :, :2]])
        t = np.append(t, rec.steps * period)
    return t, xy


def bumper_height(prep: Prepared | None = None) -> float:
    """z of the robots' bumper centre [m], read from the compiled robot model.

    With ``prep``, from its geometry (:func:`formation_mj.world.scene.fleet_geometry`
    read it from the scene both plants compile); without, from a one-robot
    scene compiled for the purpose.
    """
    if prep is not None:
        return float(prep.geometry.bumper_height[0])
    from formation_mj.world.scene import compile_scene, fleet_geometry

    model, _ = compile_scene(["r"], np.zeros((1, 3)), np.ones(1), np.zeros((0, 2)),
                             np.zeros(0), 0.002)
    return float(fleet_geometry(model, ["r"], []).bumper_height[0])


def geometric_overlap_samples(t: np.ndarray, xy: np.ndarray, footprint: np.ndarray,
                              obstacle_centers: np.ndarray, obstacle_radii: np.ndarray,
                              height: float) -> ContactSamples:
    """Footprint overlaps at the given instants, vectorised over time and pairs.

    The same definition as :class:`formation_mj.world.contacts.GeometricOverlaps`:
    depth = sum of radii - centre distance > 0, point = middle of the overlap
    on the line of centres at z = ``height``.

    Parameters
    ----------
    t : (k,) times [s].
    xy : (k, n, 2) robot centres [m].
    footprint : (n,) footprint radii [m].
    obstacle_centers, obstacle_radii : (m, 2), (m,) [m].
    height : z of the reported points [m].
    """
    from scipy.spatial import cKDTree

    k, n = xy.shape[0], xy.shape[1]
    m = obstacle_radii.shape[0]
    if k == 0 or (n < 2 and m == 0):
        return ContactSamples.empty(geometric=True)
    radii = np.concatenate([footprint, obstacle_radii]).astype(float)
    pts = xy.reshape(-1, 2)  # point p = step * n + robot
    # Candidate pairs from k-d trees (anything within the largest possible
    # sum of radii), then the exact depth below: the same numbers as checking
    # every pair at every step, at a fraction of the cost for large scenes.
    fmax = float(footprint.max())
    steps, pa, pb = [], [], []
    if m:
        found = cKDTree(pts).sparse_distance_matrix(
            cKDTree(obstacle_centers), fmax + float(obstacle_radii.max()),
            output_type="ndarray")
        steps.append(found["i"] // n)
        pa.append(found["i"] % n)
        pb.append(n + found["j"])
    if n > 1:
        # Embed time as a third axis far apart, so only same-step pairs are found.
        sep = 10.0 * (2.0 * fmax + 1.0)
        emb = np.column_stack([pts, np.repeat(np.arange(k) * sep, n)])
        found = cKDTree(emb).query_pairs(2.0 * fmax, output_type="ndarray")
        if len(found):
            lo, hi = np.minimum(found[:, 0], found[:, 1]), np.maximum(found[:, 0], found[:, 1])
            steps.append(lo // n)
            pa.append(lo % n)
            pb.append(hi % n)
    if not steps:
        return ContactSamples.empty(geometric=True)
    ti = np.concatenate(steps).astype(np.intp)
    a = np.concatenate(pa).astype(np.intp)
    b = np.concatenate(pb).astype(np.intp)
    # Step by step; robot pairs before robot-obstacle pairs, each in index order.
    order = np.lexsort((b, a, b >= n, ti))
    ti, a, b = ti[order], a[order], b[order]
    ca = xy[ti, a]
    cb = np.where((b < n)[:, None], xy[ti, np.minimum(b, n - 1)],
                  obstacle_centers[np.maximum(b - n, 0)] if m else 0.0)
    diff = cb - ca
    dist = np.hypot(diff[:, 0], diff[:, 1])
    depth = radii[a] + radii[b] - dist
    hit = depth > 0.0
    ti, a, b, diff, dist, depth = ti[hit], a[hit], b[hit], diff[hit], dist[hit], depth[hit]
    if ti.shape[0] == 0:
        return ContactSamples.empty(geometric=True)
    u = diff / np.where(dist > 0.0, dist, 1.0)[:, None]
    u[dist == 0.0] = (1.0, 0.0)
    near_a = ca[hit] + radii[a, None] * u
    near_b = cb[hit] - radii[b, None] * u
    point = np.empty((ti.shape[0], 3))
    point[:, :2] = 0.5 * (near_a + near_b)
    point[:, 2] = height
    return ContactSamples(t=t[ti], pair=np.stack([a, b], axis=1), depth=depth,
                          point=point, geometric=True)


def geometric_overlap_events(prep: Prepared, rec: Record) -> list[dict]:
    """Footprint overlap events from the recorded poses, for either plant.

    Poses at every control step and the final pose; merged per pair with a
    gap of 1.5 control periods (as the kinematic plant's contacts).
    """
    g = prep.geometry
    period = prep.scenario.control.control_period
    t, xy = _poses_with_final(rec, period)
    samples = geometric_overlap_samples(
        t, xy, np.asarray(g.footprint_radius, dtype=float),
        np.asarray(g.obstacle_centers, dtype=float).reshape(-1, 2),
        np.asarray(g.obstacle_radii, dtype=float), bumper_height(prep))
    return merge_events(samples, g.entity_names, gap=1.5 * period)


def _closest(prep: Prepared, rec: Record) -> tuple[list[dict | None], list[dict | None],
                                                    np.ndarray]:
    """Per robot: closest obstacle and closest robot over the control steps,
    and each robot's smallest gap to another robot (n,) [m].

    The gaps are the recorded ``d_to`` / ``d_tv`` series (eqs. 6-7 on the
    true poses, by gap, exact at every step); only the step where a robot's
    minimum occurs is searched again for the object's name: O(steps x robots).
    """
    g = prep.geometry
    s = rec.series
    n = g.n_robots
    fp = np.asarray(g.footprint_radius, dtype=float)
    obst: list[dict | None] = [None] * n
    robot: list[dict | None] = [None] * n
    min_gap = np.full(n, np.inf)
    if rec.steps == 0:
        return obst, robot, min_gap
    xy = np.stack([s["x"], s["y"]], axis=-1)  # (k, n, 2)
    idx = np.arange(n)
    if g.n_obstacles:
        kk = np.argmin(s["d_to"], axis=0)
        index = ObstacleIndex(g.obstacle_centers, g.obstacle_radii)
        _, j = index.nearest(xy[kk, idx])
        for i in range(n):
            obst[i] = {"name": g.obstacle_names[j[i]], "t_s": _f(rec.t[kk[i]]),
                       "clearance_m": _f(s["d_to"][kk[i], i])}
    if n > 1:
        kk = np.argmin(s["d_tv"], axis=0)
        min_gap = s["d_tv"][kk, idx].copy()
        for i in range(n):
            d = xy[kk[i]] - xy[kk[i], i]
            gap = np.hypot(d[:, 0], d[:, 1]) - fp - fp[i]
            gap[i] = np.inf
            robot[i] = {"name": g.robot_names[int(np.argmin(gap))], "t_s": _f(rec.t[kk[i]]),
                        "gap_m": _f(min_gap[i])}
    return obst, robot, min_gap


def goal_time(prep: Prepared, rec: Record) -> float | None:
    """First time [s] the formation is at the goal (see module docstring)."""
    sc = prep.scenario
    tol = sc.path.goal_tolerance
    s = rec.series
    lead = np.hypot(s["x"][:, 0] - sc.path.goal[0], s["y"][:, 0] - sc.path.goal[1]) <= tol
    slot = np.hypot(s["x"] - s["formation_x"], s["y"] - s["formation_y"])
    err = np.where(np.isnan(s["tracking_error"]), slot, s["tracking_error"])
    fol = np.all(err[:, 1:] <= 2.0 * tol, axis=1)
    ok = np.flatnonzero(lead & fol & (rec.t >= prep.trajectory.duration - 1e-9))
    return float(rec.t[ok[0]]) if len(ok) else None


def compute_metrics(prep: Prepared, rec: Record) -> dict[str, Any]:
    """The ``metrics.json`` dictionary for a finished (or failed) run."""
    sc = prep.scenario
    g = prep.geometry
    r = rec.trimmed()
    s = r.series
    held = r.mode == 0
    closest_obst, closest_robot, robot_gap = _closest(prep, r)
    own = [(m, m.value(s[m.signal])) for m in prep.declared()[2]]
    robots: dict[str, Any] = {}
    for i, name in enumerate(g.robot_names):
        err = s["tracking_error"][:, i]
        err = err[~np.isnan(err)]
        dx = np.diff(s["x"][:, i])
        dy = np.diff(s["y"][:, i])
        entry: dict[str, Any] = {
            "rms_tracking_error_m": _f(np.sqrt(np.mean(err**2))) if len(err) else None,
            "max_tracking_error_m": _f(err.max()) if len(err) else None,
            "min_obstacle_clearance_m": _f(s["d_to"][:, i].min()) if r.steps else None,
            "saturation_fraction": _f(r.saturated[:, i].mean()) if r.steps else None,
            "path_length_m": _f(np.hypot(dx, dy).sum()),
            **_command_range(s["cmd_left"][:, i], s["cmd_right"][:, i]),
            "min_robot_gap_m": _f(robot_gap[i]),
            "closest_obstacle": closest_obst[i],
            "closest_robot": closest_robot[i],
        }
        for m, values in own:
            if i > 0 or not m.followers_only:
                entry[m.name] = _f(values[i]) if r.steps else None
        if i > 0:
            fe = np.hypot(s["x"][:, i] - s["formation_x"][:, i],
                          s["y"][:, i] - s["formation_y"][:, i])[held]
            entry["rms_formation_error_m"] = _f(np.sqrt(np.mean(fe**2))) if len(fe) else None
        robots[name] = entry
    gt = goal_time(prep, r) if r.steps else None
    return {
        "scenario": sc.name,
        "source": sc.source,
        "plant": sc.plant,
        "seed": sc.seed,
        "controller": sc.control.controller,
        "controller_label": label(sc.control.controller, prep.controller, sc.control.config),
        "controller_config": config_json(sc.control.config),
        "modes": list(r.modes),
        "completed": r.failure is None,
        "failure": r.failure,
        "reached_goal": gt is not None,
        "goal_time_s": _f(gt) if gt is not None else None,
        "sim_time_s": _f(r.steps * sc.control.control_period),
        "wall_time_s": round(r.wall_time_s, 3),
        "control_steps": r.steps,
        "physics_steps": r.steps * sc.n_substeps if sc.plant == "mujoco" else 0,
        "planned_path_length_m": _f(prep.trajectory.path.length),
        "planned_duration_s": _f(prep.trajectory.duration),
        "robots": robots,
        "min_robot_gap_m": _f(float(robot_gap.min()) if len(robot_gap) else np.inf),
        "footprint_radius_m": _f(float(g.footprint_radius[0])),
        "wheel_speed_max_rad_s": {n: _f(w) for n, w in zip(g.robot_names, g.wheel_speed_max,
                                                            strict=True)},
        "obstacles": [
            {"name": n, "center": [_f(c[0]), _f(c[1])], "radius": _f(r)}
            for n, c, r in zip(g.obstacle_names, g.obstacle_centers, g.obstacle_radii,
                               strict=True)
        ],
        "goal": [_f(sc.path.goal[0]), _f(sc.path.goal[1])],
        "contacts": [_event_json(ev) for ev in contact_events(prep, r)],
        "geometric_overlaps": [_event_json(ev) for ev in geometric_overlap_events(prep, r)],
        "mode_switches": r.mode_switches,
        "noise": _noise_json(prep),
        "safety": _safety_json(prep, r),
        "sensing": r.sensing,
        "safety_infeasible_steps": (None if r.safety is None
                                    else r.safety.get("infeasible_steps")),
        "controller_us_per_step": _us(r.controller_s, r.steps),
        "safety_us_per_step": _us(r.safety_s, r.steps) if prep.safety is not None else None,
        "sensing_us_per_step": _us(r.sensing_s, r.steps) if r.sensing is not None else None,
    }
