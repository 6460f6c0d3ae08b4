"""``formation-mj compare``: the same scenario on the MuJoCo and the kinematic plant.

``formation-mj compare SCENARIO [--out DIR] [--duration S] [--seed N]
[--set KEY=VALUE ...]`` runs the scenario on both plants with the same
controllers, gains, overrides and seed, and writes into DIR (default
``runs/<name>-compare``, replaced atomically as a whole):

* ``compare.md`` — the report (definitions below);
* ``compare.json`` — the same numbers, machine-readable;
* ``compare.png`` — both plants' paths per robot among the obstacles, with
  the same-step offset drawn every :data:`TICK_PERIOD` seconds, and the
  same-step distance over time;
* ``mujoco/`` and ``kinematic/`` — each run's ``metrics.json`` and
  ``timeseries.parquet``.

Definitions, per robot, with p_i^M(t_k) and p_i^K(t_k) its position (x, y)
[m] on the MuJoCo and the kinematic plant at control step k (t_k = k·h, the
pose the controllers read at the start of the step, the ``x``/``y`` columns
of ``timeseries.parquet``), over the K control steps both runs have (all of
them unless a run failed early):

* **same-step distance** d_i(k) = ||p_i^M(t_k) − p_i^K(t_k)||;
  ``path_rms_m`` = sqrt(mean_k d_i(k)²), ``path_max_m`` = max_k d_i(k),
  ``path_final_m`` = d_i(K−1). This counts lag along the path as well as
  lateral deviation.
* **shape deviation** ``shape_rms_m``: the RMS, over the samples of both
  paths, of the distance from each sample to the *other* path (the polyline
  through its samples, nearest point anywhere): how far apart the two
  drawn curves are, whatever the timing.
* tracking (``rms_tracking_error_m``), formation (``rms_formation_error_m``,
  followers), ``saturation_fraction``, ``min_obstacle_clearance_m`` and
  ``path_length_m``: the robot's values in each run's ``metrics.json``
  (:mod:`formation_mj.metrics`).
* contacts: the number of contact events of each plant (``contacts`` of its
  metrics.json) in which the robot takes part (robot–robot events count for
  both robots).

Exit status: 0 both runs completed, 1 a run failed (physics error; the
report is still written), 2 invalid input (nothing written).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from formation_mj.scenario import load_scenario

#: Plant order in the report: the physics first, the paper's ideal kinematics second.
ORDER: tuple[str, ...] = ("mujoco", "kinematic")
#: Time between the same-step offset ticks in compare.png [s].
TICK_PERIOD = 5.0
#: Per-robot metrics copied from each run's metrics.json.
ROBOT_METRICS: tuple[str, ...] = (
    "rms_tracking_error_m", "max_tracking_error_m", "rms_formation_error_m",
    "saturation_fraction", "min_obstacle_clearance_m", "path_length_m",
)
SIZE_PX = (1500, 1000)
DPI = 100


def _point_to_segments(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from points ``p`` to segments ``a``-``b`` (row by row, all (n, 2)) [m]."""
    ab = b - a
    ab2 = np.einsum("ij,ij->i", ab, ab)
    t = np.divide(np.einsum("ij,ij->i", p - a, ab), ab2, out=np.zeros(len(p)), where=ab2 > 0)
    nearest = a + np.clip(t, 0.0, 1.0)[:, None] * ab
    return np.hypot(p[:, 0] - nearest[:, 0], p[:, 1] - nearest[:, 1])


def point_to_polyline(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Exact distance from each point (n, 2) to the polyline through ``poly`` (m, 2) [m].

    A k-d tree over the vertices gives each point its nearest vertex at r;
    the nearest point of the polyline then lies on a segment with an end
    within r + (longest segment), so only those segments are measured.
    """
    from scipy.spatial import cKDTree

    points = np.asarray(points, dtype=float)
    poly = np.asarray(poly, dtype=float)
    # Repeated vertices (a robot standing still) add nothing to the polyline.
    keep = np.ones(len(poly), dtype=bool)
    keep[1:] = (np.diff(poly, axis=0) != 0.0).any(axis=1)
    poly = poly[keep]
    if len(poly) == 1 or len(points) == 0:
        return np.hypot(points[:, 0] - poly[0, 0], points[:, 1] - poly[0, 1])
    seg_len = np.hypot(*np.diff(poly, axis=0).T)
    tree = cKDTree(poly)
    r, _ = tree.query(points)
    near = tree.query_ball_point(points, r + seg_len.max() + 1e-9)
    counts = np.array([len(v) for v in near])
    pi = np.repeat(np.arange(len(points)), counts)
    vi = np.concatenate([np.asarray(v, dtype=np.intp) for v in near])
    # A vertex j ends segments j - 1 and j.
    pi = np.concatenate([pi, pi])
    si = np.clip(np.concatenate([vi - 1, vi]), 0, len(poly) - 2)
    d = _point_to_segments(points[pi], poly[si], poly[si + 1])
    out = np.full(len(points), np.inf)
    np.minimum.at(out, pi, d)
    return np.minimum(out, r)


def path_difference(xy_m: np.ndarray, xy_k: np.ndarray) -> dict[str, float | int]:
    """Same-step and shape distances between two sampled paths of one robot.

    Parameters
    ----------
    xy_m, xy_k : (steps, 2) positions [m] at the control steps of the two
        runs (MuJoCo, kinematic); the first min(len) steps are compared.

    Returns
    -------
    dict
        ``steps`` (K), ``path_rms_m``, ``path_max_m``, ``path_final_m``,
        ``shape_rms_m`` [m] (see the module docstring); NaN-free, None when
        K is 0.
    """
    k = min(len(xy_m), len(xy_k))
    if k == 0:
        return {"steps": 0, "path_rms_m": None, "path_max_m": None, "path_final_m": None,
                "shape_rms_m": None}  # type: ignore[dict-item]
    a, b = np.asarray(xy_m[:k], float), np.asarray(xy_k[:k], float)
    d = np.hypot(a[:, 0] - b[:, 0], a[:, 1] - b[:, 1])
    shape = np.concatenate([point_to_polyline(a, b), point_to_polyline(b, a)])
    return {"steps": int(k), "path_rms_m": float(np.sqrt(np.mean(d**2))),
            "path_max_m": float(d.max()), "path_final_m": float(d[-1]),
            "shape_rms_m": float(np.sqrt(np.mean(shape**2)))}


def robot_contacts(metrics: Mapping[str, Any], robot: str) -> int:
    """Contact events of a run in which ``robot`` takes part."""
    return sum(1 for e in metrics["contacts"] if robot in (e["a"], e["b"]))


def positions(series: Mapping[str, np.ndarray], i: int) -> np.ndarray:
    """(steps, 2) positions of robot ``i`` from per-robot ``x``/``y`` series."""
    return np.stack([series["x"][:, i], series["y"][:, i]], axis=1)


def compare_numbers(robot_names: Sequence[str], xy: Mapping[str, Sequence[np.ndarray]],
                    metrics: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """The numbers of the report (``compare.json``).

    Parameters
    ----------
    robot_names : leader first.
    xy : plant → per robot (steps, 2) positions [m] at the control steps.
    metrics : plant → that run's metrics.json dictionary.
    """
    robots: dict[str, Any] = {}
    for i, name in enumerate(robot_names):
        entry: dict[str, Any] = path_difference(xy["mujoco"][i], xy["kinematic"][i])
        for plant in ORDER:
            m = metrics[plant]["robots"][name]
            entry[plant] = {k: m.get(k) for k in ROBOT_METRICS}
            entry[plant]["contacts"] = robot_contacts(metrics[plant], name)
        robots[name] = entry
    runs = {}
    for plant in ORDER:
        m = metrics[plant]
        runs[plant] = {k: m.get(k) for k in (
            "completed", "failure", "reached_goal", "goal_time_s", "min_robot_gap_m",
            "control_steps", "wall_time_s")}
        runs[plant]["contacts"] = len(m["contacts"])
        runs[plant]["mode_switches"] = m.get("mode_switches", [])
    m0 = metrics["mujoco"]
    return {"scenario": m0["scenario"], "seed": m0["seed"],
            "controller": m0["controller_label"],
            "robots": robots, "runs": runs}


# --------------------------------------------------------------------------
# compare.md


def _f(x: Any, digits: int = 4) -> str:
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, int):
        return str(x)
    return f"{x:.{digits}f}"


def _pct(x: Any) -> str:
    return "-" if x is None else f"{100 * x:.1f} %"


def compare_markdown(numbers: Mapping[str, Any], source: str) -> str:
    """The text of ``compare.md``."""
    r = numbers["robots"]
    runs = numbers["runs"]
    lines = [
        f"# Physics vs ideal kinematics: `{numbers['scenario']}`",
        "",
        f"Scenario `{source}`, {numbers['controller']}, seed {numbers['seed']}, run on the "
        "MuJoCo plant (M) and on the paper's ideal kinematic plant (K) with the same "
        "controllers. Distances in metres.",
        "",
        "## How far apart the two realised paths are",
        "",
        "Same-step distance d(k) = |p_M(t_k) − p_K(t_k)| between the robot's positions on "
        "the two plants at the same control step; RMS and max over the K common steps, "
        "final at the last one. Shape: RMS over the samples of both paths of the distance "
        "to the other path's polyline (nearest point, any time): the curves' separation "
        "without the timing.",
        "",
        "| robot | steps K | RMS same-step [m] | max same-step [m] | final [m] | "
        "shape RMS [m] |",
        "|---|---|---|---|---|---|",
    ]
    for name, e in r.items():
        lines.append(f"| {name} | {e['steps']} | {_f(e['path_rms_m'])} | {_f(e['path_max_m'])} "
                     f"| {_f(e['path_final_m'])} | {_f(e['shape_rms_m'])} |")
    lines += [
        "",
        "## Each plant (from its metrics.json)",
        "",
        "Tracking: RMS |e_z| against the robot's reference; formation: RMS distance to the "
        "formation slot while the formation is held (followers); contacts: contact events "
        "the robot takes part in; saturation: fraction of control steps with a wheel "
        "command over the limit; clearance: smallest footprint-to-obstacle gap.",
        "",
        "| robot | tracking M [m] | tracking K [m] | formation M [m] | formation K [m] | "
        "contacts M | contacts K | saturation M | saturation K | clearance M [m] | "
        "clearance K [m] | path M [m] | path K [m] |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, e in r.items():
        m, k = e["mujoco"], e["kinematic"]
        lines.append(
            f"| {name} | {_f(m['rms_tracking_error_m'])} | {_f(k['rms_tracking_error_m'])} | "
            f"{_f(m['rms_formation_error_m'])} | {_f(k['rms_formation_error_m'])} | "
            f"{m['contacts']} | {k['contacts']} | {_pct(m['saturation_fraction'])} | "
            f"{_pct(k['saturation_fraction'])} | {_f(m['min_obstacle_clearance_m'])} | "
            f"{_f(k['min_obstacle_clearance_m'])} | {_f(m['path_length_m'], 3)} | "
            f"{_f(k['path_length_m'], 3)} |")
    lines += ["", "## Runs", "",
              "| | MuJoCo | kinematic |", "|---|---|---|"]

    def both(fn: Any) -> str:
        return " | ".join(fn(runs[p]) for p in ORDER)

    def switches(u: Mapping[str, Any]) -> str:
        return ", ".join(f"{s['to']} {s['t']:.2f} s" for s in u["mode_switches"]) or "none"

    def goal(u: Mapping[str, Any]) -> str:
        return f"{u['goal_time_s']:.2f} s" if u["reached_goal"] else "not reached"

    lines += [
        "| completed | " + both(lambda u: "yes" if u["completed"]
                                else f"no: {u['failure']}") + " |",
        "| goal reached | " + both(goal) + " |",
        "| contact events | " + both(lambda u: str(u["contacts"])) + " |",
        "| min robot gap [m] | " + both(lambda u: _f(u["min_robot_gap_m"])) + " |",
        "| mode switches | " + both(switches) + " |",
        "| control steps | " + both(lambda u: str(u["control_steps"])) + " |",
        "",
    ]
    return "\n".join(lines)


# --------------------------------------------------------------------------
# compare.png


def draw_compare(robot_names: Sequence[str], t: np.ndarray,
                 xy: Mapping[str, Sequence[np.ndarray]], metrics: Mapping[str, Any],
                 title: str) -> Any:
    """Both plants' paths over the obstacles, and the same-step distance over time."""
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    from formation_mj.sinks.figures import draw_obstacles
    from formation_mj.sinks.shapes import robot_color

    w, h = SIZE_PX
    fig = Figure(figsize=(w / DPI, h / DPI), dpi=DPI)
    gs = fig.add_gridspec(2, 1, height_ratios=(3.0, 1.1), left=0.06, right=0.98,
                          bottom=0.06, top=0.95, hspace=0.22)
    ax = fig.add_subplot(gs[0])
    ax_d = fig.add_subplot(gs[1])
    m = metrics["mujoco"]
    fp = float(m["footprint_radius_m"])
    draw_obstacles(ax, m, border=":", border_colour="0.45")
    h_t = float(t[1] - t[0]) if len(t) > 1 else 1.0
    for i, _name in enumerate(robot_names):
        col = tuple(c / 255.0 for c in robot_color(i))
        pm, pk = xy["mujoco"][i], xy["kinematic"][i]
        ax.plot(pm[:, 0], pm[:, 1], "-", color=col, linewidth=2.0, zorder=5)
        ax.plot(pk[:, 0], pk[:, 1], "--", color=col, linewidth=1.4, zorder=5)
        if len(pm):
            ax.plot(pm[0, 0], pm[0, 1], "o", color=col, markersize=6, zorder=6)
        n = min(len(pm), len(pk))
        ticks = np.arange(0, n, max(1, round(TICK_PERIOD / h_t)))[1:]
        for k in ticks:
            ax.plot([pm[k, 0], pk[k, 0]], [pm[k, 1], pk[k, 1]], "-", color="black",
                    linewidth=1.0, zorder=7)
            ax.plot(pm[k, 0], pm[k, 1], "o", color=col, markersize=4, zorder=7)
            ax.plot(pk[k, 0], pk[k, 1], "o", markerfacecolor="white", markeredgecolor=col,
                    markersize=4, zorder=7)
            if i == 0:
                ax.annotate(f"{t[k]:.0f} s", (pm[k, 0], pm[k, 1]), xytext=(0, 6),
                            textcoords="offset points", ha="center", fontsize=8, color="0.2",
                            zorder=8)
        if n:
            d = np.hypot(pm[:n, 0] - pk[:n, 0], pm[:n, 1] - pk[:n, 1])
            ax_d.plot(t[:n], d, "-", color=col, linewidth=1.5)
    gx, gy = m["goal"]
    ax.plot(gx, gy, marker="*", color="black", markersize=14, zorder=8)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, color="0.9", zorder=0)
    ax.set_title(title, fontsize=11)
    handles = [Line2D([], [], color=tuple(c / 255.0 for c in robot_color(i)), linewidth=2.0,
                      label=name) for i, name in enumerate(robot_names)]
    handles += [Line2D([], [], color="0.3", linewidth=2.0, label="MuJoCo plant"),
                Line2D([], [], color="0.3", linewidth=1.4, linestyle="--",
                       label="kinematic plant"),
                Line2D([], [], color="black", linewidth=1.0, marker="o", markersize=4,
                       markerfacecolor="white",
                       label=f"same-step offset every {TICK_PERIOD:g} s"),
                Line2D([], [], color="0.45", linestyle=":", label=f"obstacle + footprint "
                       f"{fp:.2f} m"),
                Line2D([], [], color="black", marker="*", linestyle="none", markersize=12,
                       label="goal")]
    ax.legend(handles=handles, loc="lower right", fontsize=9, framealpha=0.9)
    ax_d.set_xlabel("t [s]")
    ax_d.set_ylabel("|p_M − p_K| [m]")
    ax_d.set_title("same-step distance between the two plants' positions", fontsize=10)
    ax_d.grid(True, color="0.9")
    return fig


# --------------------------------------------------------------------------
# The command.


def run_compare(scenario: str | Path, out_dir: str | Path | None = None,
                overrides: Mapping[str, Any] | None = None,
                overwrite: bool = False) -> tuple[Path, dict[str, Any]]:
    """Run ``scenario`` on both plants and write the report into ``out_dir``.

    Returns
    -------
    (Path, dict)
        The output folder and the report's numbers (``compare.json``).

    Raises
    ------
    ScenarioError
        Invalid scenario or overrides on either plant (nothing is written).
    UsageError
        ``out_dir`` may not be replaced (:func:`formation_mj.tools.outputs.check_output_dir`;
        ``overwrite`` replaces a folder formation-mj did not write).
    """
    from formation_mj.sinks import make
    from formation_mj.tools.outputs import atomic_directory, check_output_dir
    from formation_mj.tools.pipeline import run

    ov = dict(overrides or {})
    scs = {p: load_scenario(scenario, plant=p, overrides=ov) for p in ORDER}
    out = Path(out_dir) if out_dir else Path("runs") / f"{scs['mujoco'].name}-compare"
    check_output_dir(out, overwrite, inputs=[scenario])
    runs = {p: run(scs[p]) for p in ORDER}
    recs = {p: runs[p].record for p in ORDER}
    metrics = {p: json.loads(json.dumps(runs[p].metrics, allow_nan=False)) for p in ORDER}
    names = runs["mujoco"].prepared.geometry.robot_names
    xy = {p: [positions(recs[p].trimmed().series, i) for i in range(len(names))]
          for p in ORDER}
    numbers = compare_numbers(names, xy, metrics)
    longest = max(ORDER, key=lambda p: recs[p].steps)
    t = recs[longest].trimmed().t
    sc = scs["mujoco"]
    title = (f"Scenario '{sc.name}' on the MuJoCo plant (solid) and the kinematic plant "
             f"(dashed): {metrics['mujoco']['controller_label']}, seed {sc.seed}")
    with atomic_directory(out, "compare", overwrite, inputs=[scenario]) as tmp:
        for p in ORDER:
            (tmp / p).mkdir()
            for sink in make(["metrics", "timeseries"]):
                sink.open(tmp / p, runs[p].prepared)
                sink.write(recs[p], metrics[p])
        (tmp / "compare.json").write_text(
            json.dumps(numbers, indent=2, sort_keys=True, allow_nan=False) + "\n")
        (tmp / "compare.md").write_text(compare_markdown(numbers, str(scenario)) + "\n",
                                        encoding="utf-8")
        fig = draw_compare(names, t, xy, metrics, title)
        fig.savefig(tmp / "compare.png", format="png", dpi=DPI, metadata={"Software": None})
    return out, numbers


def cmd_compare(args: argparse.Namespace) -> int:
    """``formation-mj compare``: see the module docstring."""
    from formation_mj.tools.options import cli_overrides
    from formation_mj.tools.outputs import OutputKept

    try:
        out, numbers = run_compare(args.scenario, args.out, cli_overrides(args),
                                   overwrite=args.overwrite)
    except OutputKept as exc:
        print(f"formation-mj: {exc}", file=sys.stderr)
        return 1
    print(f"{'robot':<12} {'RMS same-step':>14} {'shape RMS':>10} {'track M':>8} "
          f"{'track K':>8} {'contacts M/K':>13}")
    for name, e in numbers["robots"].items():
        print(f"{name:<12} {_f(e['path_rms_m']):>12} m {_f(e['shape_rms_m']):>8} m "
              f"{_f(e['mujoco']['rms_tracking_error_m']):>8} "
              f"{_f(e['kinematic']['rms_tracking_error_m']):>8} "
              f"{e['mujoco']['contacts']:>6}/{e['kinematic']['contacts']}")
    print(f"wrote {out}/compare.md, compare.png")
    failed = [p for p in ORDER if not numbers["runs"][p]["completed"]]
    for p in failed:
        print(f"formation-mj: the {p} run failed: {numbers['runs'][p]['failure']}",
              file=sys.stderr)
    return 1 if failed else 0


def add_parser(sub: Any) -> None:
    """Add ``compare`` to the CLI's subparsers."""
    p = sub.add_parser("compare", help="run a scenario on both plants and report the "
                       "difference physics makes",
                       description="Run SCENARIO on the MuJoCo and the kinematic plant (same "
                       "controllers and seed); write compare.md, compare.json, compare.png "
                       "and both runs' metrics.json and timeseries.parquet.")
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("--out", help="output folder (default runs/<name>-compare)")
    p.add_argument("--duration", type=float, help="simulated time [s]")
    p.add_argument("--seed", type=int, help="random seed (the same on both plants)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a scenario key on both plants (repeatable)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace --out even if it holds files formation-mj did not write")
    p.set_defaults(func=cmd_compare)
