"""``formation-mj paper-report``: every claim of the paper's Section 5, held against the runs.

``formation-mj paper-report [--out DIR] [--overwrite]`` runs two variants of
the paper scenario on both plants:

* ``faithful`` — ``scenarios/paper-faithful.toml``: the paper's own gains,
  robot dimension b, the literal switching rule and the closest reading of
  eq. (5)'s T_s (docs/paper-reading.md);
* ``library`` — ``scenarios/paper.toml``: the library's documented
  alternative (the ``smooth`` gains, the bumper as the footprint, the
  look-ahead switching),

and writes into DIR (default ``runs/paper-report``, replaced as a whole):

* ``paper-report.md`` — one row per claim: the paper's statement, the
  measured value per variant and plant, and whether it agrees;
* ``paper-report.json`` — the same numbers;
* ``paper-report.png`` — the paths among the obstacles inside Fig. 7's axes,
  and the leader's wheel commands inside Fig. 6's.

Every number is the run's own (``metrics.json`` of ``formation-mj run`` of
the same file on the same plant gives the same values; tested). The claims
and how each is measured (:data:`CLAIMS`):

1. *"about 40 s"*: the time axes of Figs. 5–6 end at 40 s; agrees when the
   goal is reached within 35–45 s (``goal_time_s``).
2. *"Tracking performance is satisfactory"*: the paper gives no number; the
   testbed's reading is an RMS tracking error of at most 0.1 m per robot
   after the first 5 s (while the formation forms).
3. *"collision avoidance with vehicles"* is satisfactory: no robot–robot
   contact event, the smallest robot gap > 0.
4. *"the first follower slightly touches obstacle 2"*: follower1's smallest
   footprint clearance to obstacle 2 over the run; agrees when it touches
   (clearance ≤ 0) by at most 2 cm. The obstacles of Fig. 7 are a
   reconstruction, so this row compares an outcome, not a geometry.
5. *"Formation switching is executed successively"*: at least one switch to
   the convoy and one back, in order.
6. Fig. 6's wheel speeds: each wheel's commands within the figure's axes
   (leader ω_L, ω_D in [-10, 15] rad/s; follower 1 ω_D in [-30, 30], ω_L in
   [-20, 30]; follower 2 ω_D in [-20, 30], ω_L in [-30, 30]), with the share
   of steps at a wheel limit beside it (Fig. 6 is not bang-bang).
7. Fig. 7's extent: every robot's path inside y ∈ [-3, 8] m (the axis) and
   x ∈ [-2, 11] m (the first tick, where the followers start, to the paper's
   goal x = 11: the last labelled tick is 10, so the axis runs past it),
   each with 0.2 m of slack.

Exit status: 0 written (whatever the claims say), 1 a run failed (the
report is still written), 2 invalid input or output folder.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from formation_mj.scenario import library, load_scenario

#: The variants: (name, library scenario, one line).
VARIANTS: tuple[tuple[str, str, str], ...] = (
    ("faithful", "paper-faithful", "the paper's gains, b, the literal switching, T_s = 0.0373 s"),
    ("library", "paper", "the library's paper scenario: smooth gains, bumper, look-ahead"),
)
PLANTS: tuple[str, ...] = ("mujoco", "kinematic")
#: Fig. 6's axes [rad/s], per robot and wheel ("left" = ω_L, "right" = ω_D).
FIG6_AXES: Mapping[str, Mapping[str, tuple[float, float]]] = {
    "leader": {"left": (-10.0, 15.0), "right": (-10.0, 15.0)},
    "follower1": {"left": (-20.0, 30.0), "right": (-30.0, 30.0)},
    "follower2": {"left": (-30.0, 30.0), "right": (-20.0, 30.0)},
}
#: Fig. 7's extent [m]: its y axis (-3..8), and in x its first tick (-2, where the
#: followers start) to the goal the paper's text gives, x = 11 (the last labelled
#: tick is 10, so the axis runs past it); each with 0.2 m of slack (about a
#: robot's footprint on the figure).
FIG7_SLACK_M = 0.2
FIG7_X = (-2.0 - FIG7_SLACK_M, 11.0 + FIG7_SLACK_M)
FIG7_Y = (-3.0 - FIG7_SLACK_M, 8.0 + FIG7_SLACK_M)
#: "about 40 s" [s]; the testbed's "satisfactory" tracking [m] after [s]; "slightly" [m].
GOAL_WINDOW_S = (35.0, 45.0)
TRACKING_RMS_M, TRACKING_AFTER_S = 0.1, 5.0
SLIGHT_TOUCH_M = 0.02


@dataclass(frozen=True)
class Claim:
    """One claim of Section 5: a key, the paper's words and where they come from."""

    key: str
    statement: str
    where: str


CLAIMS: tuple[Claim, ...] = (
    Claim("goal", "the formation reaches the goal in about 40 s", "Figs. 5-6 (time axes 0-40 s)"),
    Claim("tracking", "Tracking performance is satisfactory", "§5, Fig. 5"),
    Claim("vehicles", "collision avoidance with vehicles [is satisfactory]", "§5"),
    Claim("obstacle2", "the first follower slightly touches obstacle 2", "§5, Fig. 7"),
    Claim("switching", "Formation switching is executed successively", "§5, Fig. 7"),
    Claim("wheels", "wheel speeds as in Fig. 6", "Fig. 6 (axes)"),
    Claim("extent", "paths as in Fig. 7", "Fig. 7 (y axis -3..8 m; x from -2 m to the goal)"),
)


def _f(x: float | None, digits: int = 3) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"


def measure(res: Any) -> dict[str, Any]:
    """The numbers behind every claim for one run (a pipeline ``RunResult``)."""
    m = res.metrics
    rec = res.record.trimmed()
    s = rec.series
    g = res.prepared.geometry
    names = g.robot_names
    out: dict[str, Any] = {"completed": m["completed"], "failure": m["failure"]}
    gt = m["goal_time_s"]
    out["goal"] = {"goal_time_s": gt, "agrees": gt is not None
                   and GOAL_WINDOW_S[0] <= gt <= GOAL_WINDOW_S[1]}
    late = rec.t >= TRACKING_AFTER_S
    tracking = {}
    for i, name in enumerate(names):
        err = s["tracking_error"][late, i]
        err = err[~np.isnan(err)]
        tracking[name] = {
            "rms_m": float(np.sqrt(np.mean(err**2))) if err.size else None,
            "max_m": float(err.max()) if err.size else None,
            "rms_whole_run_m": m["robots"][name]["rms_tracking_error_m"],
        }
    robots = set(names)
    out["tracking"] = {"robots": tracking, "agrees": all(
        v["rms_m"] is not None and v["rms_m"] <= TRACKING_RMS_M for v in tracking.values())}
    rr = [c for c in m["contacts"] if c["a"] in robots and c["b"] in robots]
    out["vehicles"] = {"robot_robot_contacts": len(rr), "min_robot_gap_m": m["min_robot_gap_m"],
                       "agrees": not rr and m["min_robot_gap_m"] > 0.0}
    # Follower 1 against obstacle 2 (1-based, as the paper numbers them).
    f1 = names.index("follower1")
    o2 = g.obstacle_names.index("obstacle2")
    d = (np.hypot(s["x"][:, f1] - g.obstacle_centers[o2, 0],
                  s["y"][:, f1] - g.obstacle_centers[o2, 1])
         - g.obstacle_radii[o2] - g.footprint_radius[f1])
    touches = [c for c in m["contacts"] if {c["a"], c["b"]} == {"follower1", "obstacle2"}]
    clearance = float(d.min()) if d.size else None
    others = sorted({f"{c['a']}-{c['b']}" for c in m["contacts"]
                     if c["a"] not in robots or c["b"] not in robots})
    out["obstacle2"] = {
        "min_clearance_m": clearance, "contact_events": len(touches),
        "robot_obstacle_pairs_touching": others,
        "max_penetration_m": max((c["max_penetration_m"] or 0.0 for c in touches), default=0.0),
        "agrees": clearance is not None and -SLIGHT_TOUCH_M <= clearance <= 0.0,
    }
    sw = m["mode_switches"]
    kinds = [x["to"] for x in sw]
    back = "convoy" in kinds and "formation" in kinds[kinds.index("convoy"):]
    out["switching"] = {"switches": sw, "convoys": kinds.count("convoy"), "agrees": back}
    wheels: dict[str, Any] = {}
    inside = True
    for i, name in enumerate(names):
        axes = FIG6_AXES.get(name)
        entry = {"saturation_fraction": m["robots"][name]["saturation_fraction"]}
        for side, col in (("left", "cmd_left"), ("right", "cmd_right")):
            v = s[col][:, i]
            lo, hi = (float(v.min()), float(v.max())) if v.size else (None, None)
            entry[side] = {"min": lo, "max": hi}
            if v.size:
                entry[side]["p1"], entry[side]["p99"] = map(float, np.percentile(v, [1, 99]))
            if axes is not None and lo is not None:
                ok = axes[side][0] <= lo and hi <= axes[side][1]
                entry[side]["fig6"] = list(axes[side])
                entry[side]["inside"] = ok
                inside = inside and ok
        wheels[name] = entry
    out["wheels"] = {"robots": wheels, "agrees": inside}
    xs, ys = s["x"], s["y"]
    ext = {"x": [float(xs.min()), float(xs.max())], "y": [float(ys.min()), float(ys.max())]}
    out["extent"] = {**ext, "agrees": FIG7_X[0] <= ext["x"][0] and ext["x"][1] <= FIG7_X[1]
                     and FIG7_Y[0] <= ext["y"][0] and ext["y"][1] <= FIG7_Y[1]}
    return out


def _cell(key: str, v: Mapping[str, Any]) -> str:
    """The measured value of claim ``key`` for one run, in words and numbers."""
    if key == "goal":
        return f"goal at {_f(v['goal_time_s'], 2)} s" if v["goal_time_s"] is not None \
            else "goal not reached"
    if key == "tracking":
        return "; ".join(f"{n} {_f(r['rms_m'])} / {_f(r['max_m'])} m"
                         for n, r in v["robots"].items())
    if key == "vehicles":
        return (f"{v['robot_robot_contacts']} robot-robot contact events, min gap "
                f"{_f(v['min_robot_gap_m'])} m")
    if key == "obstacle2":
        pairs = ", ".join(v["robot_obstacle_pairs_touching"]) or "none"
        return (f"min clearance {_f(v['min_clearance_m'])} m, {v['contact_events']} contact "
                f"event(s) (robot-obstacle contacts of the run: {pairs})")
    if key == "switching":
        return ", ".join(f"{x['to']} {x['t']:.2f} s" for x in v["switches"]) or "none"
    if key == "wheels":
        parts = []
        for n, r in v["robots"].items():
            parts.append(f"{n} L {_f(r['left']['min'], 1)}..{_f(r['left']['max'], 1)}, "
                         f"R {_f(r['right']['min'], 1)}..{_f(r['right']['max'], 1)} rad/s "
                         f"(p1-p99 L {_f(r['left'].get('p1'), 1)}..{_f(r['left'].get('p99'), 1)},"
                         f" R {_f(r['right'].get('p1'), 1)}..{_f(r['right'].get('p99'), 1)}), "
                         f"{100 * (r['saturation_fraction'] or 0):.0f} % at a limit")
        return "; ".join(parts)
    if key == "extent":
        return (f"x {v['x'][0]:.2f}..{v['x'][1]:.2f} m, y {v['y'][0]:.2f}..{v['y'][1]:.2f} m")
    raise KeyError(key)


def markdown(numbers: Mapping[str, Any]) -> str:
    """``paper-report.md``."""
    lines = [
        "# The paper's Section 5 against the runs",
        "",
        "Ćosić, Šušić, Graovac and Katić (2013), §5 and Figs. 5-7, held against two "
        "variants of the paper scenario on both plants (`formation-mj paper-report`; "
        "definitions in `formation_mj/tools/paper_report.py`):",
        "",
    ]
    for name, scenario, what in VARIANTS:
        lines.append(f"- **{name}** (`scenarios/{scenario}.toml`): {what}")
    lines += ["", "Each cell: the measured value, then **agrees** or **differs**.", ""]
    runs = [(v, p) for v, _, _ in VARIANTS for p in PLANTS]
    lines.append("| claim | paper | " + " | ".join(f"{v}, {p}" for v, p in runs) + " |")
    lines.append("|---|---|" + "---|" * len(runs))
    for c in CLAIMS:
        cells = []
        for v, p in runs:
            r = numbers["runs"][v][p][c.key]
            cells.append(f"{_cell(c.key, r)} — **{'agrees' if r['agrees'] else 'differs'}**")
        lines.append(f"| {c.key} | \"{c.statement}\" ({c.where}) | " + " | ".join(cells) + " |")
    lines += ["", "How each is measured: tracking is the RMS / max of |e_z| after the first "
              f"{TRACKING_AFTER_S:g} s, satisfactory meaning RMS <= {TRACKING_RMS_M} m per "
              "robot (the paper gives no number); \"slightly touches\" is a clearance between "
              f"0 and -{SLIGHT_TOUCH_M} m; Fig. 6 and Fig. 7 compare the commanded wheel "
              "speeds and the paths with the figures' axes. The obstacles of Fig. 7 are a "
              "reconstruction (scenarios/paper.toml), so the obstacle-2 row compares an "
              "outcome, not a geometry."]
    failed = [(v, p, numbers["runs"][v][p]["failure"]) for v, p in runs
              if not numbers["runs"][v][p]["completed"]]
    if failed:
        lines += ["", "Runs that failed part-way:"]
        lines += [f"- {v}, {p}: {why}" for v, p, why in failed]
    return "\n".join(lines) + "\n"


def figure(path: Path, results: Mapping[str, Mapping[str, Any]]) -> None:
    """``paper-report.png``: paths in Fig. 7's axes, the leader's wheels in Fig. 6's."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = [(v, p) for v, _, _ in VARIANTS for p in PLANTS]
    fig, axes = plt.subplots(2, len(runs), figsize=(5 * len(runs), 9), dpi=90)
    colours = {"leader": "k", "follower1": "tab:blue", "follower2": "tab:red"}
    for col, (v, p) in enumerate(runs):
        res = results[v][p]
        g = res.prepared.geometry
        rec = res.record.trimmed()
        s = rec.series
        ax = axes[0, col]
        for c, r, name in zip(g.obstacle_centers, g.obstacle_radii, g.obstacle_names,
                              strict=True):
            ax.add_patch(plt.Circle(c, r, color="tab:pink", alpha=0.6))
            ax.text(c[0], c[1], name.removeprefix("obstacle"), ha="center", va="center")
        for i, name in enumerate(g.robot_names):
            ax.plot(s["x"][:, i], s["y"][:, i], color=colours.get(name, "0.4"), lw=1.2,
                    label=name)
        ax.set_xlim(*FIG7_X)
        ax.set_ylim(*FIG7_Y)
        ax.set_aspect("equal")
        ax.set_title(f"{v}, {p}: paths in Fig. 7's axes", fontsize=10)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.legend(fontsize=7, loc="upper left")
        ax = axes[1, col]
        ax.plot(rec.t, s["cmd_right"][:, 0], lw=0.6, label="ω_D (right)")
        ax.plot(rec.t, s["cmd_left"][:, 0], lw=0.6, label="ω_L (left)")
        lo, hi = FIG6_AXES["leader"]["left"]
        ax.axhspan(lo, hi, color="tab:green", alpha=0.08, label="Fig. 6's axis range")
        ax.set_xlim(0, 40)
        ax.set_title(f"{v}, {p}: the leader's wheel commands", fontsize=10)
        ax.set_xlabel("time [s]")
        ax.set_ylabel("[rad/s]")
        ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, metadata={"Software": None})
    plt.close(fig)


def run_report(out_dir: str | Path | None = None, overwrite: bool = False
               ) -> tuple[Path, dict[str, Any]]:
    """Run both variants on both plants and write the report (module docstring)."""
    from formation_mj.tools.outputs import atomic_directory, check_output_dir
    from formation_mj.tools.pipeline import run

    files = {v: library.resolve(name) for v, name, _ in VARIANTS}
    scs = {v: {p: load_scenario(files[v], plant=p) for p in PLANTS} for v in files}
    out = Path(out_dir) if out_dir else Path("runs") / "paper-report"
    check_output_dir(out, overwrite, inputs=list(files.values()), kind="paper-report")
    results = {v: {p: run(scs[v][p]) for p in PLANTS} for v in files}
    numbers = {"variants": {v: {"scenario": str(files[v]), "what": what}
                            for v, _, what in VARIANTS},
               "runs": {v: {p: measure(results[v][p]) for p in PLANTS} for v in files}}
    with atomic_directory(out, "paper-report", overwrite, inputs=list(files.values())) as tmp:
        (tmp / "paper-report.md").write_text(markdown(numbers), encoding="utf-8")
        (tmp / "paper-report.json").write_text(
            json.dumps(numbers, indent=2, allow_nan=False) + "\n", encoding="utf-8")
        figure(tmp / "paper-report.png", results)
    return out, numbers


def summary_lines(numbers: Mapping[str, Any]) -> Sequence[str]:
    runs = [(v, p) for v, _, _ in VARIANTS for p in PLANTS]
    head = f"{'claim':<10} " + " ".join(f"{v + ', ' + p:>20}" for v, p in runs)
    rows = [head]
    for c in CLAIMS:
        marks = " ".join(
            f"{'agrees' if numbers['runs'][v][p][c.key]['agrees'] else 'differs':>20}"
            for v, p in runs)
        rows.append(f"{c.key:<10} {marks}")
    return rows


def cmd_paper_report(args: argparse.Namespace) -> int:
    """``formation-mj paper-report``: see the module docstring."""
    from formation_mj.tools.outputs import OutputKept

    try:
        out, numbers = run_report(args.out, overwrite=args.overwrite)
    except OutputKept as exc:
        print(f"formation-mj: {exc}", file=sys.stderr)
        return 1
    for line in summary_lines(numbers):
        print(line)
    print(f"wrote {out}/paper-report.md, paper-report.png")
    failed = [(v, p) for v in numbers["runs"] for p in PLANTS
              if not numbers["runs"][v][p]["completed"]]
    for v, p in failed:
        print(f"formation-mj: the {v} run on the {p} plant failed: "
              f"{numbers['runs'][v][p]['failure']}", file=sys.stderr)
    return 1 if failed else 0


def add_parser(sub: Any) -> None:
    """Add ``paper-report`` to the CLI's subparsers."""
    p = sub.add_parser("paper-report", help="hold every claim of the paper's Section 5 "
                       "against the runs",
                       description="Run the paper scenario as printed (paper-faithful) and "
                       "the library's variant on both plants; write paper-report.md, "
                       "paper-report.json and paper-report.png.")
    p.add_argument("--out", help="output folder (default runs/paper-report)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace --out even if it holds files formation-mj did not write")
    p.set_defaults(func=cmd_paper_report)
