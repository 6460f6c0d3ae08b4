"""``formation-mj leaderboard``: controllers × safety filters × scenarios × plants × seeds.

A leaderboard file (``BENCH.toml``: controllers, safety filters, scenarios,
plants, seeds and an optional ``[set]``; its format and validation in
:mod:`formation_mj.tools.leaderboard_spec`) names what to hold against each
other; every configuration (one controller with one filter) runs every
scenario on every plant with every seed.

The runs go through the machinery of ``formation-mj sweep``
(:mod:`formation_mj.tools.sweep`): dask.distributed workers (``--workers``
or ``--scheduler``), one durable part per finished run keyed by its content
(re-running resumes; results do not depend on the number of workers), and a
failed run is a row with its error, not the end of the board.

Outputs in ``--out``:

* ``results.parquet``: one row per run: ``run_id``, ``run_key``,
  ``config`` (index), ``label``, ``controller``, ``safety``, ``scenario``
  (file stem), ``seed``, ``plant``, ``status``, ``error``, ``success``,
  ``robot_robot_contacts``, ``robot_obstacle_contacts`` and every metric
  flattened as in a sweep (``worst.*`` columns included).
* ``leaderboard.md``: one row per configuration (:func:`summarise`).
* ``tradeoff.png``: RMS formation error against the smallest robot gap, one
  marker per configuration and plant.
* ``leaderboard.json``: the resolved file: configurations, scenarios, runs.

A run *succeeds* when it completed, reached the goal and had no robot–robot
and no robot–obstacle contact event (MuJoCo contacts on the MuJoCo plant,
footprint overlaps on the kinematic one).

Exit status: 0 every run ok (completed; success is what the table reports),
1 some run failed or was invalid, 2 an invalid leaderboard file or option
(naming the file and the key; nothing is written), 128 + signal number when
interrupted.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from formation_mj.scenario import library
from formation_mj.scenario.params import NO_FILTER
from formation_mj.tools.leaderboard_spec import BoardRun, Leaderboard, load_leaderboard
from formation_mj.tools.outputs import atomic_write
from formation_mj.tools.sweep import (
    add_batch_options,
    batch_exit,
    batch_output,
    flatten_metrics,
    open_batch_dir,
    results_table,
    run_batch,
)

__all__ = ["load_leaderboard", "markdown", "run_leaderboard", "summarise"]

#: Leading columns of ``results.parquet``.
ID_COLUMNS: tuple[str, ...] = ("run_id", "run_key")
CONFIG_COLUMNS: tuple[str, ...] = ("config", "label", "controller", "safety", "scenario")


# --------------------------------------------------------------------------
# Rows and the summary.


def _contacts(metrics: Mapping[str, Any]) -> tuple[int, int]:
    robots = set(metrics.get("robots", {}))
    events = metrics.get("contacts", [])
    rr = sum(1 for c in events if c["a"] in robots and c["b"] in robots)
    return rr, len(events) - rr


def make_row(board: Leaderboard, run: BoardRun, outcome: Mapping[str, Any]) -> dict[str, Any]:
    """One ``results.parquet`` row (see the module docstring)."""
    c = board.configs[run.config]
    row: dict[str, Any] = {
        "run_id": run.run_id, "run_key": run.key, "config": c.index, "label": c.label,
        "controller": c.controller.name, "safety": c.safety.name,
        "scenario": board.scenarios[run.scenario].name, "seed": run.seed, "plant": run.plant,
        "status": outcome["status"], "error": outcome["error"],
    }
    m = outcome.get("metrics")
    if m:
        rr, ro = _contacts(m)
        row.update({"robot_robot_contacts": rr, "robot_obstacle_contacts": ro,
                    "success": bool(m["completed"] and m["reached_goal"] and rr == 0
                                    and ro == 0)})
        for k, v in flatten_metrics(m).items():
            row[f"metrics.{k}" if k in row else k] = v
    else:
        row["success"] = False
    return row


#: The leaderboard's columns: (key, header, how it is formatted).
COLUMNS: tuple[tuple[str, str], ...] = (
    ("label", "configuration"), ("plant", "plant"), ("runs", "runs"),
    ("success_rate", "success"), ("contacts_per_run", "contacts / run"),
    ("min_robot_gap_m", "min robot gap [m]"),
    ("min_obstacle_clearance_m", "min obstacle clearance [m]"),
    ("rms_tracking_error_m", "RMS tracking [m]"), ("rms_formation_error_m", "RMS formation [m]"),
    ("goal_time_s", "time to goal [s]"), ("saturation_fraction", "saturated"),
    ("controller_us_per_step", "controller [µs/step]"),
    ("safety_us_per_step", "filter [µs/step]"),
    ("safety_infeasible_steps", "infeasible steps"),
)


def _mean(values: Sequence[float | None]) -> float | None:
    xs = [v for v in values if v is not None]
    return statistics.fmean(xs) if xs else None


def summarise(board: Leaderboard, rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """One entry per configuration and plant, over its runs (all scenarios and seeds).

    ``success_rate`` and ``contacts_per_run`` (robot–robot plus robot–obstacle
    events) are over every run, a failed one counting as no success; the
    rest over the runs with metrics: the smallest ``min_robot_gap_m`` and
    worst-robot obstacle clearance of any run, the mean over runs of the
    worst robot's RMS tracking and RMS formation error, the median time to
    goal of the runs that reached it (with how many did), the mean of the
    worst robot's saturation fraction, the median controller and filter
    wall time per control step, and the total infeasible filter steps.
    """
    out = []
    for c in board.configs:
        for plant in board.plants:
            mine = [r for r in rows if r["config"] == c.index and r["plant"] == plant]
            if not mine:
                continue
            measured = [r for r in mine if r.get("control_steps") is not None]

            def col(name: str, rs: Sequence[Mapping[str, Any]] = measured) -> list[Any]:
                return [r.get(name) for r in rs if r.get(name) is not None]

            gaps, clear = col("min_robot_gap_m"), col("worst.min_obstacle_clearance_m")
            goals = col("goal_time_s")
            us, fus = col("controller_us_per_step"), col("safety_us_per_step")
            infeasible = col("safety_infeasible_steps")
            out.append({
                "config": c.index, "label": c.label, "plant": plant, "runs": len(mine),
                "ok": sum(1 for r in mine if r["status"] == "ok"),
                "success": sum(1 for r in mine if r.get("success")),
                "success_rate": sum(1 for r in mine if r.get("success")) / len(mine),
                "contacts_per_run": statistics.fmean(
                    (r.get("robot_robot_contacts") or 0) + (r.get("robot_obstacle_contacts") or 0)
                    for r in mine),
                "min_robot_gap_m": min(gaps) if gaps else None,
                "min_obstacle_clearance_m": min(clear) if clear else None,
                "rms_tracking_error_m": _mean(col("worst.rms_tracking_error_m")),
                "rms_formation_error_m": _mean(col("worst.rms_formation_error_m")),
                "goal_time_s": statistics.median(goals) if goals else None,
                "reached_goal": len(goals),
                "saturation_fraction": _mean(col("worst.saturation_fraction")),
                "controller_us_per_step": statistics.median(us) if us else None,
                "safety_us_per_step": statistics.median(fus) if fus else None,
                "safety_infeasible_steps": sum(infeasible) if c.safety.name != NO_FILTER
                else None,
            })
    return out


def _fmt(key: str, v: Any, entry: Mapping[str, Any]) -> str:
    if v is None:
        return "-"
    if key == "success_rate":
        return f"{100 * v:.0f} % ({entry['success']}/{entry['runs']})"
    if key == "saturation_fraction":
        return f"{100 * v:.1f} %"
    if key == "goal_time_s":
        return f"{v:.2f} ({entry['reached_goal']}/{entry['runs']})"
    if key in ("contacts_per_run",):
        return f"{v:.1f}"
    if key.endswith("_us_per_step"):
        return f"{v:.0f}"
    if isinstance(v, float):
        return f"{v:.3f}"
    return str(v)


def markdown(board: Leaderboard, rows: Sequence[Mapping[str, Any]]) -> str:
    """``leaderboard.md``: the table of :func:`summarise` and what was run."""
    entries = summarise(board, rows)
    head = [h for _, h in COLUMNS]
    na = len(board.not_applicable) * len(board.plants) * len(board.seeds)
    lines = [f"# Leaderboard: {board.source}", "",
             f"{len(board.configs)} configuration(s) x {len(board.scenarios)} scenario(s) x "
             f"{len(board.plants)} plant(s) x {len(board.seeds)} seed(s)"
             + (f" less {na} not applicable (below)" if na else "") + f" = {len(rows)} runs "
             f"(scenarios: {', '.join(s.name for s in board.scenarios)}; seeds: "
             f"{', '.join(map(str, board.seeds))}"
             + (f"; set: {', '.join(f'{k} = {v!r}' for k, v in board.fixed)}"
                if board.fixed else "") + ").", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for e in entries:
        lines.append("| " + " | ".join(_fmt(k, e.get(k), e) for k, _ in COLUMNS) + " |")
    lines += ["", "Success: completed, reached the goal, no robot-robot and no robot-obstacle "
              "contact event. Errors, saturation: the worst robot of each run, averaged over "
              "runs; gaps and clearance: the smallest of any run; time to goal: median of the "
              "runs that reached it (how many did); µs per control step: median over runs "
              "(wall time of the controller's and the filter's calls, machine-dependent)."]
    failed = [r for r in rows if r["status"] != "ok"]
    if failed:
        lines += ["", "## Runs that did not complete", ""]
        for r in failed:
            why = str(r.get("error") or "").splitlines()[0] if r.get("error") else ""
            lines.append(f"- `{r['run_id']}` ({r['label']}, {r['scenario']}, {r['plant']}, "
                         f"seed {r['seed']}): {r['status']}: {why}")
    if board.not_applicable:
        lines += ["", "## Not applicable (not run)", ""]
        lines += [f"- {board.configs[c].label} on {board.scenarios[si].name}: {why}"
                  for c, si, why in board.not_applicable]
    if board.left_out:
        lines += ["", "## Left out", ""]
        lines += [f"- {e}: {why}" for e, why in board.left_out]
    return "\n".join(lines) + "\n"


def tradeoff_png(board: Leaderboard, rows: Sequence[Mapping[str, Any]], path: Path) -> None:
    """RMS formation error against the smallest robot gap, a marker per configuration."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    entries = summarise(board, rows)
    fig, ax = plt.subplots(figsize=(9, 6), dpi=100)
    markers = {"mujoco": "o", "kinematic": "s"}
    cmap = plt.get_cmap("tab10")
    for e in entries:
        x, y = e["min_robot_gap_m"], e["rms_formation_error_m"]
        if x is None or y is None:
            continue
        filled = e["success_rate"] == 1.0
        colour = cmap(e["config"] % 10)
        ax.scatter([x], [y], s=60 + 140 * e["success_rate"], marker=markers[e["plant"]],
                   facecolors=colour if filled else "none", edgecolors=colour, linewidths=1.5,
                   label=f"{e['label']} ({e['plant']}): success {100 * e['success_rate']:.0f} %")
    ax.axvline(0.0, color="0.5", lw=0.8, ls="--")
    ax.set_xlabel("smallest robot-robot footprint gap over the runs [m] (< 0: overlap)")
    ax.set_ylabel("worst follower's RMS formation error, mean over runs [m]")
    ax.set_title("Safety against formation keeping (filled: every run succeeded; "
                 "size: success rate)", fontsize=10)
    ax.grid(alpha=0.3)
    if ax.collections:
        ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    fig.savefig(path, metadata={"Software": None})
    plt.close(fig)


def write_report(out: Path, board: Leaderboard, rows: Sequence[Mapping[str, Any]]) -> None:
    """``leaderboard.md`` and ``tradeoff.png`` (atomically)."""
    atomic_write(out / "leaderboard.md", markdown(board, rows).encode())
    tmp = out / f".tradeoff.{os.getpid()}.png"
    tradeoff_png(board, rows, tmp)
    os.replace(tmp, out / "tradeoff.png")


# --------------------------------------------------------------------------
# Running a board.


@dataclass
class BoardResult:
    """What :func:`run_leaderboard` did (as :class:`formation_mj.tools.sweep.SweepResult`)."""

    out_dir: Path
    runs: list[BoardRun]
    rows: list[dict[str, Any]] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    executed: list[str] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)
    interrupted: int | None = None
    wall_s: float = 0.0

    @property
    def remaining(self) -> int:
        return len(self.runs) - sum(self.counts.values())


def run_leaderboard(board: Leaderboard, out_dir: str | Path, workers: int | None = None,
                    scheduler: str | None = None, progress: bool = False, client: Any = None,
                    overwrite: bool = False) -> BoardResult:
    """Run every run of ``board`` not already in ``out_dir`` and write the outputs.

    As :func:`formation_mj.tools.sweep.run_sweep`: ``out_dir`` must be
    absent, empty or a leaderboard folder (resumed), else ``overwrite``
    starts afresh; the parts of finished runs are kept, so an interrupted
    board resumes where it stopped.
    """
    from formation_mj.tools.outputs import write_marker

    t0 = time.perf_counter()
    out = open_batch_dir(out_dir, overwrite, board.inputs, "leaderboard")
    result = BoardResult(out, board.runs())

    def task(r: BoardRun) -> tuple[Any, ...]:
        sc = board.scenarios[r.scenario]
        return sc.text, str(sc.path), r.plant, r.overrides

    rows = run_batch("leaderboard", out, board.to_json(), result, task,
                     lambda r, o: make_row(board, r, o),
                     lambda rows: results_table(rows, CONFIG_COLUMNS, id_columns=ID_COLUMNS),
                     workers, scheduler, progress, client)
    result.rows = rows
    if result.interrupted is None:
        write_report(out, board, rows)
    write_marker(out, "leaderboard")
    result.wall_s = time.perf_counter() - t0
    return result


# --------------------------------------------------------------------------
# CLI.


def cmd_leaderboard(args: argparse.Namespace) -> int:
    """``formation-mj leaderboard``: see the module docstring."""
    board = load_leaderboard(library.resolve(args.board, library.sweeps_dir()))
    out = batch_output(args, "leaderboard", args.board, board.inputs)
    res = run_leaderboard(board, out, workers=args.workers, scheduler=args.scheduler,
                          progress=sys.stderr.isatty(), overwrite=args.overwrite)
    return batch_exit("leaderboard", board.source, res, out, args,
                      table=lambda: markdown(board, res.rows).split("\n\n")[2])


def add_parser(sub: Any) -> None:
    """Add ``leaderboard`` to the CLI's subparsers."""
    p = sub.add_parser(
        "leaderboard", help="hold controllers and safety filters against each other",
        description="Run every controller x safety filter x scenario x plant x seed of "
        "BENCH.toml on dask.distributed; write results.parquet, leaderboard.md, tradeoff.png. "
        "Re-running the same command resumes.")
    p.add_argument("board", metavar="BENCH.toml", help="leaderboard file (or a shipped "
                   "one by name, e.g. leaderboard)")
    add_batch_options(p, "leaderboard", "file")
    p.set_defaults(func=cmd_leaderboard)
