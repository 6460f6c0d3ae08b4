"""Run metrics (``metrics.json``) computed from a :class:`~formation_mj.simulation.Record`.

Definitions (all per robot unless said otherwise):

- ``rms_tracking_error_m`` / ``max_tracking_error_m``: |e_z| (eq. 3) against
  the reference the robot was given at that step (mode-aware for followers).
- ``rms_formation_error_m`` (followers): distance to the *formation-shape*
  slot (p_i, q_i) of eq. (2), over the steps where the formation is fully
  held (switching blend λ = 0); the convoy is excluded by design.
- ``min_obstacle_clearance_m``: smallest footprint-to-obstacle gap d_TO over
  the run (negative = penetration, footprint = bumper radius).
- ``saturation_fraction``: fraction of control steps on which a wheel
  command exceeded the wheel limit before clipping.
- ``path_length_m``: driven distance.
- ``min_robot_gap_m`` (run): smallest footprint gap between any two robots.
- ``reached_goal`` / ``goal_time_s``: the first control step at which the
  leader is within ``goal_tolerance`` of the goal and every follower within
  2·``goal_tolerance`` of its current slot.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from formation_mj.simulation import Prepared, Record, contact_events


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


def min_robot_gap(rec: Record, footprint: np.ndarray) -> float:
    """Smallest footprint gap between any two robots over the run [m]."""
    x, y = rec.series["x"], rec.series["y"]
    n = x.shape[1]
    if n < 2 or rec.steps == 0:
        return float("inf")
    i, j = np.triu_indices(n, 1)
    d = np.hypot(x[:, i] - x[:, j], y[:, i] - y[:, j]) - footprint[i] - footprint[j]
    return float(d.min())


def goal_time(prep: Prepared, rec: Record) -> float | None:
    """First time [s] the formation is at the goal (see module docstring)."""
    sc = prep.scenario
    tol = sc.path.goal_tolerance
    s = rec.series
    lead = np.hypot(s["x"][:, 0] - sc.path.goal[0], s["y"][:, 0] - sc.path.goal[1]) <= tol
    fol = np.all(s["tracking_error"][:, 1:] <= 2.0 * tol, axis=1)
    ok = np.flatnonzero(lead & fol & (rec.t >= prep.trajectory.duration - 1e-9))
    return float(rec.t[ok[0]]) if len(ok) else None


def compute_metrics(prep: Prepared, rec: Record) -> dict[str, Any]:
    """The ``metrics.json`` dictionary for a finished (or failed) run."""
    sc = prep.scenario
    g = prep.geometry
    r = rec.trimmed()
    s = r.series
    held = r.convoy <= 0.0
    robots: dict[str, Any] = {}
    for i, name in enumerate(g.robot_names):
        err = s["tracking_error"][:, i]
        dx = np.diff(s["x"][:, i])
        dy = np.diff(s["y"][:, i])
        entry: dict[str, Any] = {
            "rms_tracking_error_m": _f(np.sqrt(np.mean(err**2))) if r.steps else None,
            "max_tracking_error_m": _f(err.max()) if r.steps else None,
            "min_obstacle_clearance_m": _f(s["d_to"][:, i].min()) if r.steps else None,
            "saturation_fraction": _f(r.saturated[:, i].mean()) if r.steps else None,
            "path_length_m": _f(np.hypot(dx, dy).sum()),
        }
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
        "preset": sc.control.preset,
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
        "min_robot_gap_m": _f(min_robot_gap(r, g.footprint_radius)),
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
        "mode_switches": r.mode_switches,
    }
