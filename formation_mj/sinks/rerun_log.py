"""``run.rrd``: the run as a Rerun recording with a blueprint, written headlessly.

One recording per run (application id ``formation-mj``, recording id
:func:`formation_mj.sinks.shapes.recording_id`), saved straight to a file; no
viewer is spawned. Time is the ``sim_time`` timeline (a duration, the
control-step times); the SDK's ``log_time``/``log_tick`` timelines are never
written (everything temporal goes through ``send_columns``) and the
recording properties are not sent (they would carry the wall-clock start
time), so the same run gives the same content.

Entity paths (``<name>`` is ``leader``, ``follower1`` ...):

==================================  =====================================================
``world``                           view coordinates, right-handed z up [m] (static)
``world/floor``                     Boxes3D: the floor under the scene (static)
``world/obstacles``                 Cylinders3D, one per obstacle, from the model (static)
``world/obstacles/inflated``        LineStrips3D: obstacle + footprint radius (static)
``world/goal``, ``world/plan``      Points3D / LineStrips3D: the leader's goal and
                                    planned path (static)
``world/robots/<name>/base``        Transform3D per step: the pose (x, y, phi)
``world/robots/<name>/base/<geom>`` the body (chassis, heading, bumper, tyres) (static)
``world/robots/<name>/path``        LineStrips3D per step: the realised path, one segment
                                    per step, shown from the start up to the cursor
``world/robots/<name>/reference``   LineStrips3D per step: the reference path, likewise
``world/robots/<name>/slot``        Points3D per step (followers): the formation slot
``world/robots/<name>/estimate``    LineStrips3D per step: the path of the pose the
                                    controllers saw (estimate or fix), with ``[sensing]``
``world/robots/<name>/scan``        Points3D every 0.1 s: the scan's returns in the
                                    world, with ``obstacles = "lidar"``
``world/mode``                      Points3D per step: label above the leader, the mode
``world/contacts``                  Points3D per contact event at its start: the point
                                    of deepest penetration, labelled pair and depth
``events``                          TextLog: mode switches and contacts
``comms/drops``                     TextLog: every lost broadcast, naming the senders
                                    (``neighbours = "comms"``)
``plots/x|y|phi/<name>``            Scalars per step: [actual, reference] (Fig. 5)
``plots/tracking_error/<name>``     Scalars per step: |e_z| [m]
``plots/wheels/<name>``             Scalars per step: commanded and actual left/right
                                    wheel speeds and ±limit [rad/s] (Fig. 6)
``plots/controller/<g>/<name>``     Scalars per step: the controller's declared signals
                                    of group ``<g>`` (one panel per group)
``plots/mode``                      Scalars per step: the controller's mode index
                                    (0 = formation shape held)
==================================  =====================================================

The controller tab of the blueprint has one panel per signal group the
controller declares (:class:`formation_mj.control.interface.Signal`); for
``cosic2013`` these are the CC weights, the OAC/VAC corrections, the wheel
terms of eq. (8), Kp and the switching blend.
"""

from __future__ import annotations

import uuid
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from formation_mj.simulation import Prepared, Record
from formation_mj.sinks import FileSink
from formation_mj.sinks.shapes import (
    SceneShapes,
    recording_id,
    robot_color,
    scene_shapes,
    yaw_quaternions,
)
from formation_mj.world.diffdrive import CHASSIS

APPLICATION_ID = "formation-mj"
TIMELINE = "sim_time"

#: z of the drawn paths, slots and contact markers above the floor [m].
_PATH_Z = 0.01
#: Segments per inflated-obstacle circle.
_CIRCLE_SEGMENTS = 96


def _blueprint_ids(node: Any, key: str) -> None:
    """Replace the random uuid4 ids of blueprint views and containers by uuid5(key)."""
    import rerun.blueprint as rrb

    node.id = uuid.uuid5(uuid.NAMESPACE_URL, f"formation-mj/{key}")
    if isinstance(node, rrb.Container):
        for i, child in enumerate(node.contents):
            _blueprint_ids(child, f"{key}/{i}")


def group_path(group: str) -> str:
    """The entity path of a signal group's panel: ``plots/controller/<group as a slug>``."""
    out = "".join(c if c.isalnum() else "_" for c in group.lower())
    return "plots/controller/" + ("_".join(p for p in out.split("_") if p) or "signals")


def signal_groups(signals: Sequence[Any]) -> dict[str, list[Any]]:
    """Declared signals by group title (a signal without a group is its own group)."""
    groups: dict[str, list[Any]] = {}
    for sig in signals:
        groups.setdefault(sig.group or sig.name, []).append(sig)
    return groups


def blueprint(robot_names: Sequence[str], title: str, signals: Sequence[Any] = (),
              modes: Sequence[str] = ("formation",)) -> Any:
    """The default layout: 3-D world and events beside Figs. 5 and 6 and the controller.

    Parameters
    ----------
    robot_names : robot names, leader first.
    title : name of the 3-D view (scenario and plant).
    signals : the controller's declared signals (one panel per group).
    modes : the controller's mode labels.

    Returns
    -------
    rerun.blueprint.Blueprint
        View and container ids are derived from their place in the layout,
        so the blueprint's content does not change from run to run.
    """
    import rerun.blueprint as rrb

    history = rrb.VisibleTimeRanges(rrb.VisibleTimeRange(
        TIMELINE, start=rrb.TimeRangeBoundary.infinite(),
        end=rrb.TimeRangeBoundary.cursor_relative(seconds=0.0)))
    overrides: dict[str, Any] = {"world/contacts": history}
    for name in robot_names:
        overrides[f"world/robots/{name}/path"] = history
        overrides[f"world/robots/{name}/reference"] = history

    def series(origin: str, name: str) -> Any:
        return rrb.TimeSeriesView(origin=origin, name=name,
                                  plot_legend=rrb.PlotLegend(corner="RightBottom"))

    root = rrb.Horizontal(
        rrb.Vertical(
            rrb.Spatial3DView(origin="world", name=title, overrides=overrides,
                              background=[250, 250, 250]),
            rrb.TextLogView(origin="events", name="events"),
            row_shares=[4, 1],
        ),
        rrb.Tabs(
            rrb.Vertical(series("plots/x", "x [m] (Fig. 5)"),
                         series("plots/y", "y [m] (Fig. 5)"),
                         series("plots/phi", "phi [rad] (Fig. 5)"),
                         series("plots/tracking_error", "tracking error |e_z| [m]"),
                         name="Fig. 5: states"),
            rrb.Vertical(*(series(f"plots/wheels/{n}", f"{n} wheel speeds [rad/s] (Fig. 6)")
                           for n in robot_names), name="Fig. 6: wheels"),
            rrb.Vertical(*(series(group_path(group),
                                  f"{group} [{', '.join(dict.fromkeys(s.unit for s in sigs))}]")
                           for group, sigs in signal_groups(signals).items()),
                         series("plots/mode", "mode: " + ", ".join(
                             f"{i} {m}" for i, m in enumerate(modes))),
                         name="controller"),
            active_tab=0,
        ),
        column_shares=[3, 2],
    )
    _blueprint_ids(root, "root")
    return rrb.Blueprint(root, rrb.TimePanel(timeline=TIMELINE), collapse_panels=False)


def _circle(center: np.ndarray, radius: float, z: float) -> np.ndarray:
    a = np.linspace(0.0, 2.0 * np.pi, _CIRCLE_SEGMENTS + 1)
    return np.stack([center[0] + radius * np.cos(a), center[1] + radius * np.sin(a),
                     np.full_like(a, z)], axis=1)


def _rgb(i: int, alpha: int = 255) -> list[int]:
    return [*robot_color(i), alpha]


def _time(t: Any) -> Any:
    """``sim_time`` column for times ``t`` [s], rounded to whole nanoseconds.

    (Rerun truncates float seconds: 2.07 s would become 2.069999999 s.)
    """
    import rerun as rr

    ns = np.round(np.asarray(t, dtype=float) * 1e9).astype(np.int64)
    return rr.TimeColumn(TIMELINE, duration=ns.astype("timedelta64[ns]"))


def _segments(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """(steps, 2, 3) segments from the previous step's point to this one's (first: a point)."""
    p = np.stack([x, y, np.full_like(x, _PATH_Z)], axis=1)
    seg = np.empty((len(x), 2, 3))
    seg[:, 1] = p
    seg[1:, 0] = p[:-1]
    seg[:1, 0] = p[:1]
    return seg


def _segment_strips(x: np.ndarray, y: np.ndarray) -> Any:
    """:func:`_segments` as a LineStrip3D Arrow array, one two-point strip per step.

    The array rerun would build from the (steps, 2, 3) segments, made at once
    (rerun's own conversion loops over the strips in Python).
    """
    import pyarrow as pa
    import rerun as rr

    seg = _segments(x, y)
    strip = rr.components.LineStrip3DBatch(seg[:0]).as_arrow_array().type
    points = pa.FixedSizeListArray.from_arrays(
        np.ascontiguousarray(seg, dtype=np.float32).reshape(-1), type=strip.value_type)
    return pa.ListArray.from_arrays(np.arange(0, 2 * len(seg) + 1, 2, dtype=np.int32), points,
                                    type=strip)


def _log_static(rec: Any, prep: Prepared, r: Record, shapes: SceneShapes) -> None:
    import rerun as rr

    g = prep.geometry
    sc = prep.scenario
    fp = float(g.footprint_radius.max())
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    # Floor: the box around obstacles, plan and driven paths, with a margin.
    xs = [g.obstacle_centers[:, 0] - g.obstacle_radii, g.obstacle_centers[:, 0] + g.obstacle_radii,
          prep.trajectory.path.xy[:, 0], r.series["x"].ravel()]
    ys = [g.obstacle_centers[:, 1] - g.obstacle_radii, g.obstacle_centers[:, 1] + g.obstacle_radii,
          prep.trajectory.path.xy[:, 1], r.series["y"].ravel()]
    lo = np.array([min(np.min(v) for v in xs if v.size), min(np.min(v) for v in ys if v.size)])
    hi = np.array([max(np.max(v) for v in xs if v.size), max(np.max(v) for v in ys if v.size)])
    lo, hi = np.floor(lo - 1.0), np.ceil(hi + 1.0)
    rec.log("world/floor", rr.Boxes3D(centers=[[*(0.5 * (lo + hi)), -0.005]],
                                      half_sizes=[[*(0.5 * (hi - lo)), 0.005]],
                                      colors=[[225, 225, 220]], fill_mode="solid"), static=True)
    if g.n_obstacles:
        h = shapes.obstacle_height
        rec.log("world/obstacles", rr.Cylinders3D(
            centers=np.column_stack([g.obstacle_centers, 0.5 * h]), lengths=h,
            radii=g.obstacle_radii, colors=(shapes.obstacle_rgba * 255).round().astype(np.uint8),
            labels=list(g.obstacle_names), show_labels=False, fill_mode="solid"), static=True)
        rec.log("world/obstacles/inflated", rr.LineStrips3D(
            [_circle(c, rad + fp, _PATH_Z) for c, rad in zip(g.obstacle_centers,
                                                             g.obstacle_radii, strict=True)],
            colors=[[90, 90, 90]], radii=rr.Radius.ui_points(1.0)), static=True)
    rec.log("world/goal", rr.Points3D([[*sc.path.goal, _PATH_Z]], colors=[[0, 0, 0]],
                                      radii=0.05, labels=["goal"]), static=True)
    plan = prep.trajectory.path.xy
    rec.log("world/plan", rr.LineStrips3D([np.column_stack([plan, np.full(len(plan), _PATH_Z)])],
                                          colors=[[150, 150, 150]],
                                          radii=rr.Radius.ui_points(1.0),
                                          labels=["planned leader path"]), static=True)
    for i, name in enumerate(g.robot_names):
        base = f"world/robots/{name}/base"
        for geom in shapes.body:
            rgba = (geom.rgba * 255).round().astype(np.uint8)
            if geom.name == CHASSIS:
                rgba = np.array(_rgb(i), dtype=np.uint8)
            if geom.kind == "cylinder":
                arch = rr.Cylinders3D(centers=[geom.center], lengths=[geom.size[1]],
                                      radii=[geom.size[0]], quaternions=[geom.quat_xyzw],
                                      colors=[rgba], fill_mode="solid")
            else:
                arch = rr.Boxes3D(centers=[geom.center], sizes=[geom.size],
                                  quaternions=[geom.quat_xyzw], colors=[rgba], fill_mode="solid")
            rec.log(f"{base}/{geom.name}", arch, static=True)
        rec.log(f"world/robots/{name}/path", rr.LineStrips3D.from_fields(
            colors=[_rgb(i)], radii=rr.Radius.ui_points(2.0)), static=True)
        rec.log(f"world/robots/{name}/reference", rr.LineStrips3D.from_fields(
            colors=[_rgb(i, 120)], radii=rr.Radius.ui_points(1.0)), static=True)
        if i > 0:
            rec.log(f"world/robots/{name}/slot", rr.Points3D.from_fields(
                colors=[_rgb(i)], radii=0.04, labels=[f"{name} slot"]), static=True)


def _series_style(rec: Any, path: str, names: list[str], colors: list[list[int]],
                  widths: list[float]) -> None:
    import rerun as rr

    rec.log(path, rr.SeriesLines(names=names, colors=colors, widths=widths), static=True)


def _log_scalars(rec: Any, time: Any, path: str, values: np.ndarray) -> None:
    """Send (steps, k) values as one row of k scalars per step."""
    import rerun as rr

    values = np.ascontiguousarray(values, dtype=np.float64)
    k = values.shape[1]
    rec.send_columns(path, indexes=[time],
                     columns=rr.Scalars.columns(scalars=values.ravel()).partition(
                         np.full(values.shape[0], k)))


def _log_temporal(rec: Any, prep: Prepared, r: Record, metrics: dict[str, Any],
                  signals: Sequence[Any]) -> None:
    import rerun as rr

    g = prep.geometry
    s = r.series
    n = r.steps
    time = _time(r.t)
    z = np.zeros(n)
    for i, name in enumerate(g.robot_names):
        rec.send_columns(f"world/robots/{name}/base", indexes=[time],
                         columns=rr.Transform3D.columns(
                             translation=np.column_stack([s["x"][:, i], s["y"][:, i], z]),
                             quaternion=yaw_quaternions(s["phi"][:, i])))
        rec.send_columns(f"world/robots/{name}/path", indexes=[time],
                         columns=rr.LineStrips3D.columns(
                             strips=_segment_strips(s["x"][:, i], s["y"][:, i])))
        rec.send_columns(f"world/robots/{name}/reference", indexes=[time],
                         columns=rr.LineStrips3D.columns(
                             strips=_segment_strips(s["ref_x"][:, i], s["ref_y"][:, i])))
        if i > 0:
            rec.send_columns(f"world/robots/{name}/slot", indexes=[time],
                             columns=rr.Points3D.columns(positions=np.column_stack(
                                 [s["formation_x"][:, i], s["formation_y"][:, i],
                                  np.full(n, _PATH_Z)])))
        if "seen_x" in s:  # the pose the controllers saw, beside the truth
            rec.send_columns(f"world/robots/{name}/estimate", indexes=[time],
                             columns=rr.LineStrips3D.columns(
                                 strips=_segment_strips(s["seen_x"][:, i], s["seen_y"][:, i]),
                                 colors=np.tile(_rgb(i, 110), (n, 1))))
    _log_scans(rec, prep, r)
    # The mode, as a label above the leader.
    labels = r.mode_labels().tolist()
    rec.send_columns("world/mode", indexes=[time], columns=rr.Points3D.columns(
        positions=np.column_stack([s["x"][:, 0], s["y"][:, 0], np.full(n, 0.45)]),
        labels=labels))
    # Contact events at their start, and the event log.
    events = metrics.get("contacts", [])
    if events:
        t0 = np.array([e["t_start"] for e in events])
        rec.send_columns("world/contacts", indexes=[_time(t0)],
                         columns=rr.Points3D.columns(
                             positions=np.array([e["point"] for e in events]),
                             labels=[f"{e['a']}–{e['b']} {1000 * e['max_penetration_m']:.1f} mm"
                                     for e in events],
                             colors=np.tile([220, 0, 0], (len(events), 1)),
                             radii=np.full(len(events), 0.05)))
    log = [(float(m["t"]), f"mode → {m['to']}", "INFO") for m in metrics.get("mode_switches", [])]
    log += [(float(e["t_start"]),
             f"contact {e['a']}–{e['b']} {e['t_start']:.3f}-{e['t_end']:.3f} s, "
             f"max depth {1000 * e['max_penetration_m']:.1f} mm", "WARN") for e in events]
    if r.failure is not None:
        log.append((float(r.t[-1]) if n else 0.0, f"run stopped: {r.failure}", "ERROR"))
    if log:
        log.sort(key=lambda e: e[0])
        rec.send_columns("events", indexes=[_time([e[0] for e in log])],
                         columns=rr.TextLog.columns(text=[e[1] for e in log],
                                                    level=[e[2] for e in log]))
    if r.drops:  # the radio's lost broadcasts: a log of their own (not to drown the events)
        h = prep.scenario.control.control_period
        rec.send_columns("comms/drops", indexes=[_time([k * h for k, _ in r.drops])],
                         columns=rr.TextLog.columns(
                             text=["broadcast lost: " + ", ".join(g.robot_names[j] for j in lost)
                                   for _, lost in r.drops],
                             level=["WARN"] * len(r.drops)))
    # Time series (Figs. 5, 6 and the controller).
    wmax = g.wheel_speed_max
    for i, name in enumerate(g.robot_names):
        c, c_ref = _rgb(i), _rgb(i, 140)
        for var, unit in (("x", "m"), ("y", "m"), ("phi", "rad")):
            _series_style(rec, f"plots/{var}/{name}", [f"{name} {var} [{unit}]",
                                                        f"{name} {var} reference"],
                          [c, c_ref], [2.0, 1.0])
            _log_scalars(rec, time, f"plots/{var}/{name}",
                         np.column_stack([s[var][:, i], s[f"ref_{var}"][:, i]]))
        _series_style(rec, f"plots/tracking_error/{name}", [f"{name} |e_z| [m]"], [c], [1.5])
        _log_scalars(rec, time, f"plots/tracking_error/{name}", s["tracking_error"][:, i:i + 1])
        _series_style(rec, f"plots/wheels/{name}",
                      ["left command", "right command", "left actual", "right actual",
                       "+limit", "-limit"],
                      [[31, 119, 180], [214, 39, 40], [120, 170, 220], [240, 140, 140],
                       [0, 0, 0], [0, 0, 0]], [1.5, 1.5, 1.0, 1.0, 1.0, 1.0])
        _log_scalars(rec, time, f"plots/wheels/{name}", np.column_stack(
            [s["cmd_left"][:, i], s["cmd_right"][:, i], s["wheel_left"][:, i],
             s["wheel_right"][:, i], np.full(n, wmax[i]), np.full(n, -wmax[i])]))
        for group, sigs in signal_groups(signals).items():
            path = f"{group_path(group)}/{name}"
            alphas = np.linspace(255, 90, len(sigs)).round().astype(int).tolist()
            _series_style(rec, path, [f"{name} {sig.name} [{sig.unit}]" for sig in sigs],
                          [_rgb(i, a) for a in alphas],
                          [max(2.0 - 0.5 * j, 1.0) for j in range(len(sigs))])
            _log_scalars(rec, time, path, np.column_stack([s[sig.name][:, i] for sig in sigs]))
    _series_style(rec, "plots/mode", ["mode index (0 = formation)"], [[0, 0, 0]], [1.5])
    _log_scalars(rec, time, "plots/mode", r.mode[:, None].astype(np.float64))


def _log_scans(rec: Any, prep: Prepared, r: Record) -> None:
    """Each robot's kept scans as world points (its returns, from where it really was)."""
    import rerun as rr

    if not r.scans:
        return
    g = prep.geometry
    s = r.series
    h = prep.scenario.control.control_period
    steps = np.array([k for k, _ in r.scans if k < r.steps], dtype=np.int64)
    if not len(steps):
        return
    rays = r.scans[0][1].shape[1]
    angles = -np.pi + 2.0 * np.pi * np.arange(rays) / rays
    for i, name in enumerate(g.robot_names):
        points, lengths = [], []
        for k, ranges in r.scans[:len(steps)]:
            rng = ranges[i].astype(float)
            hit = np.isfinite(rng)
            a = s["phi"][k, i] + angles[hit]
            points.append(np.column_stack([s["x"][k, i] + rng[hit] * np.cos(a),
                                           s["y"][k, i] + rng[hit] * np.sin(a),
                                           np.full(hit.sum(), 0.135)]))
            lengths.append(int(hit.sum()))
        rec.send_columns(f"world/robots/{name}/scan", indexes=[_time(steps * h)],
                         columns=rr.Points3D.columns(
                             positions=np.concatenate(points),
                             colors=np.tile(_rgb(i, 200), (int(sum(lengths)), 1)),
                             radii=np.full(int(sum(lengths)), 0.015)).partition(lengths))


def write_rrd(path: Path, prep: Prepared, rec: Record, metrics: dict[str, Any]) -> None:
    """Write the run to ``path`` as a Rerun recording with the default blueprint.

    Parameters
    ----------
    path : the ``.rrd`` file to write.
    prep : the prepared scenario (geometry, plan, model).
    rec : the run's record (trimmed to the steps done here).
    metrics : :func:`formation_mj.metrics.compute_metrics` of the run (contact
        events and mode switches).
    """
    import rerun as rr

    sc = prep.scenario
    r = rec.trimmed()
    shapes = scene_shapes(prep)
    signals, modes, _ = prep.declared()
    stream = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id(sc),
                                send_properties=False,
                                batcher_config=rr.ChunkBatcherConfig.NEVER())
    try:
        stream.save(path, default_blueprint=blueprint(
            prep.geometry.robot_names, f"{sc.name} on the {sc.plant} plant", signals, modes))
        stream.send_recording_name(f"{sc.name} ({sc.plant}, seed {sc.seed})")
        _log_static(stream, prep, r, shapes)
        stream.flush()
        _log_temporal(stream, prep, r, metrics, signals)
        stream.flush()
    finally:
        stream.disconnect()


class RerunSink(FileSink):
    """``run.rrd``."""

    name = "rrd"

    def write(self, rec: Record, metrics: dict[str, Any]) -> None:
        write_rrd(self.folder / "run.rrd", self.prep, rec, metrics)
