"""The ``formation-mj`` command line.

``formation-mj run SCENARIO [--out DIR] [--plant mujoco|kinematic]
[--duration S] [--seed N] [--set dotted.key=value ...]`` runs a scenario
headlessly and writes ``metrics.json`` and ``timeseries.parquet`` into DIR
(default ``runs/<name>``).

Exit status: 0 success, 1 the run failed (physics error), 2 invalid input
(the message names the file, the key path and the problem; nothing is
written).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from formation_mj.scenario import PLANTS, ScenarioError, load_scenario, parse_value

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2


class _Progress:
    """A rich progress bar on a terminal, shown only once a run passes 1 s."""

    def __init__(self, label: str, enabled: bool) -> None:
        self._label = label
        self._enabled = enabled
        self._t0 = time.perf_counter()
        self._bar: Any = None
        self._task: Any = None

    def __call__(self, done: int, total: int) -> None:
        if not self._enabled:
            return
        if self._bar is None:
            if time.perf_counter() - self._t0 < 1.0:
                return
            from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

            self._bar = Progress(TextColumn("{task.description}"), BarColumn(),
                                 TextColumn("{task.completed}/{task.total} steps"),
                                 TimeRemainingColumn(), transient=True)
            self._bar.start()
            self._task = self._bar.add_task(self._label, total=total)
        self._bar.update(self._task, completed=done)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.stop()


def _overrides(args: argparse.Namespace) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in args.set or []:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ScenarioError(args.scenario, "--set", f"expected dotted.key=value, got {item!r}")
        out[key.strip()] = parse_value(value.strip())
    if args.duration is not None:
        out["duration"] = args.duration
    if args.seed is not None:
        out["seed"] = args.seed
    return out


def _summary(metrics: dict[str, Any], out_dir: Path) -> None:
    from rich.console import Console
    from rich.table import Table

    def fmt(v: Any, digits: int = 3) -> str:
        return "-" if v is None else f"{v:.{digits}f}"

    table = Table(title=f"{metrics['scenario']} on the {metrics['plant']} plant "
                  f"({metrics['preset']} gains)")
    for col in ("robot", "rms track [m]", "max track [m]", "formation [m]",
                "min clearance [m]", "saturated", "path [m]"):
        table.add_column(col, justify="right")
    for name, r in metrics["robots"].items():
        table.add_row(name, fmt(r["rms_tracking_error_m"]), fmt(r["max_tracking_error_m"]),
                      fmt(r.get("rms_formation_error_m")), fmt(r["min_obstacle_clearance_m"]),
                      f"{100 * (r['saturation_fraction'] or 0):.0f} %",
                      fmt(r["path_length_m"], 2))
    console = Console()
    console.print(table)
    goal = (f"reached the goal at {metrics['goal_time_s']:.2f} s" if metrics["reached_goal"]
            else "did NOT reach the goal")
    switches = ", ".join(f"{m['to']} at {m['t']:.2f} s" for m in metrics["mode_switches"])
    console.print(
        f"{goal}; {len(metrics['contacts'])} contact event(s); min robot gap "
        f"{fmt(metrics['min_robot_gap_m'])} m; switches: {switches or 'none'}; "
        f"{metrics['sim_time_s']:.1f} s simulated in {metrics['wall_time_s']:.2f} s")
    if not metrics["completed"]:
        console.print(f"[red]run failed:[/red] {metrics['failure']}")
    console.print(f"wrote {out_dir}/")


def cmd_run(args: argparse.Namespace) -> int:
    from formation_mj.metrics import compute_metrics
    from formation_mj.outputs import atomic_directory, write_metrics, write_timeseries
    from formation_mj.simulation import prepare, simulate

    sc = load_scenario(args.scenario, plant=args.plant, overrides=_overrides(args))
    out_dir = Path(args.out) if args.out else Path("runs") / sc.name
    if out_dir.exists() and not out_dir.is_dir():
        raise ScenarioError(str(out_dir), "--out", "exists and is not a folder")
    prep = prepare(sc)
    progress = _Progress(f"{sc.name} ({sc.plant})", enabled=sys.stderr.isatty())
    try:
        rec = simulate(prep, progress=progress)
    finally:
        progress.close()
    metrics = compute_metrics(prep, rec)
    with atomic_directory(out_dir) as tmp:
        write_metrics(tmp / "metrics.json", metrics)
        write_timeseries(tmp / "timeseries.parquet", rec, prep.geometry.robot_names)
    _summary(metrics, out_dir)
    return EXIT_OK if metrics["completed"] else EXIT_FAILED


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="formation-mj",
        description="Leader-follower formation control (Cosic et al. 2013) in MuJoCo.")
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run a scenario headlessly and write its outputs")
    run.add_argument("scenario", help="scenario TOML file")
    run.add_argument("--out", help="output folder (default runs/<name>)")
    run.add_argument("--plant", choices=PLANTS, help="plant (default: the scenario's, mujoco)")
    run.add_argument("--duration", type=float, help="simulated time [s]")
    run.add_argument("--seed", type=int, help="random seed")
    run.add_argument("--set", action="append", metavar="KEY=VALUE",
                     help="override a scenario key, e.g. control.leader.kp=3 (repeatable)")
    run.set_defaults(func=cmd_run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except ScenarioError as exc:
        print(f"formation-mj: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("formation-mj: interrupted; nothing written", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
