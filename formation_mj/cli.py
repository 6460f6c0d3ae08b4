"""The ``formation-mj`` command line.

``formation-mj run SCENARIO [--out DIR] [--plant mujoco|kinematic]
[--duration S] [--seed N] [--set dotted.key=value ...] [--no-rrd] [--no-mcap]
[--no-figures]`` runs a scenario headlessly and writes ``metrics.json``,
``timeseries.parquet``, ``run.rrd`` (Rerun), ``run.mcap`` (Foxglove) and the
figures ``trajectory.png``, ``states.png``, ``controls.png`` into DIR
(default ``runs/<name>``; :mod:`formation_mj.sinks`).

Everything is written into a temporary sibling folder ``.DIR.*`` that
replaces DIR at the end; ``run.mcap`` is streamed into it during the run. On
Ctrl-C (SIGINT) or SIGTERM during the simulation the run stops at the next
control step, the MCAP file is finished, and the partial run is written and
moved into place as usual with ``completed: false`` in ``metrics.json``
(exit status 128 + signal number). A SIGKILL leaves only the temporary folder
with the MCAP chunks flushed so far (see docs/logging.md).

``formation-mj view DIR [--web]`` opens ``DIR/run.rrd`` (or ``DIR/run.mcap``)
in the Rerun viewer; ``formation-mj plot DIR`` re-draws the figures from
``DIR/timeseries.parquet`` and ``DIR/metrics.json`` without simulating.

Exit status: 0 success, 1 the run failed (physics error), 2 invalid input
(the message names the file, the key path and the problem; nothing is
written).

``formation-mj check SCENARIO_OR_DIR ... [--plant P] [--jobs N] [--junit FILE]
[--set KEY=VALUE ...]`` runs scenarios and evaluates their ``[expect]``
tables (:mod:`formation_mj.tools.check`): exit 0 all hold, 1 any fails, 2 invalid
input.

``formation-mj sweep SWEEP.toml [--out DIR] [--workers N | --scheduler ADDRESS]``
runs a grid x plants x seeds sweep on dask.distributed and writes
``results.parquet``, ``pareto.png`` and ``summary.md`` (:mod:`formation_mj.tools.sweep`,
docs/sweeps.md); ``formation-mj compare SCENARIO [--out DIR]`` runs a scenario
on both plants and writes ``compare.md`` and ``compare.png``
(:mod:`formation_mj.tools.compare`).
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import time
from pathlib import Path
from typing import Any, NoReturn

from formation_mj.errors import UsageError
from formation_mj.scenario import PLANTS, ScenarioError, load_scenario
from formation_mj.tools.options import cli_overrides
from formation_mj.tools.signals import StopFlag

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


def _summary(metrics: dict[str, Any], out_dir: Path) -> None:
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    def fmt(v: Any, digits: int = 3) -> str:
        return "-" if v is None else f"{v:.{digits}f}"

    table = Table(title=escape(f"{metrics['scenario']} on the {metrics['plant']} plant "
                               f"({metrics['controller_label']})"))
    for col in ("robot", "rms track [m]", "max track [m]", "formation [m]",
                "min clearance [m]", "saturated", "path [m]"):
        table.add_column(col, justify="right")
    for name, r in metrics["robots"].items():
        table.add_row(escape(name), fmt(r["rms_tracking_error_m"]), fmt(r["max_tracking_error_m"]),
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
    safety = metrics.get("safety")
    if safety is not None:
        bad = safety.get("infeasible_steps")
        colour = "red" if bad else "green"
        console.print(f"safety filter {escape(safety['label'])}: [{colour}]"
                      f"{'?' if bad is None else bad} infeasible step(s)[/{colour}]; "
                      f"{metrics['safety_us_per_step']:.0f} µs per step")
    if not metrics["completed"]:
        console.print(f"[red]run failed:[/red] {escape(str(metrics['failure']))}")
    console.print(f"wrote {escape(str(out_dir))}/")


#: Bad input to a command: one line naming the file or option (exit 2).
CliError = UsageError


def cmd_run(args: argparse.Namespace) -> int:
    from formation_mj.tools.outputs import OutputKept
    from formation_mj.tools.pipeline import run

    sc = load_scenario(args.scenario, plant=args.plant, overrides=cli_overrides(args))
    out_dir = Path(args.out) if args.out else Path("runs") / sc.name
    dropped = {"rrd": args.no_rrd, "mcap": args.no_mcap, "figures": args.no_figures}
    progress = _Progress(f"{sc.name} ({sc.plant})", enabled=sys.stderr.isatty())
    stop = StopFlag()
    # Armed until the outputs are in place: a signal during the run stops it at
    # the next control step, one while the outputs are written waits for them.
    with stop.armed():
        try:
            res = run(sc, out_dir, sinks=[k for k, off in dropped.items() if not off],
                      overwrite=args.overwrite, inputs=[sc.source], progress=progress,
                      stop=stop.reason)
        except OutputKept as exc:
            print(f"formation-mj: {exc}", file=sys.stderr)
            return EXIT_FAILED
        except OSError as exc:  # e.g. the disk filled up while the outputs were written
            what = f"{exc.strerror or exc}" + (f": {exc.filename}" if exc.filename else "")
            print(f"formation-mj: error: could not write the outputs ({what}); nothing was "
                  f"written, {out_dir} is as it was", file=sys.stderr)
            return EXIT_FAILED
        finally:
            progress.close()
    _summary(res.metrics, out_dir)
    if stop.signum is not None:
        why = res.record.failure or f"interrupted by {signal.Signals(stop.signum).name}"
        print(f"formation-mj: {why}; run written to {out_dir}/", file=sys.stderr)
        return 128 + stop.signum
    return EXIT_OK if res.completed else EXIT_FAILED


def cmd_view(args: argparse.Namespace) -> int:
    import subprocess

    folder = Path(args.dir)
    rrd, mcap = folder / "run.rrd", folder / "run.mcap"
    target = rrd if rrd.is_file() else mcap if mcap.is_file() else None
    if target is None:
        raise CliError(f"{rrd}: not found (nor {mcap.name}); run without --no-rrd first")
    cmd = [sys.executable, "-m", "rerun_cli", str(target)]
    if args.web:
        cmd.append("--serve-web")
    return subprocess.call(cmd)


def cmd_plot(args: argparse.Namespace) -> int:
    from formation_mj.sinks.figures import figure_data_from_dir, write_figures

    folder = Path(args.dir)
    try:
        data = figure_data_from_dir(folder)
    except (FileNotFoundError, ValueError) as exc:
        raise CliError(str(exc)) from None
    for path in write_figures(folder, data):
        print(f"wrote {path}")
    return EXIT_OK


def cmd_scenarios(args: argparse.Namespace) -> int:
    """``formation-mj scenarios``: the scenario library (and the example sweeps)."""
    from formation_mj.scenario import library

    rows = [(e.name, e.description) for e in library.entries()]
    width = max((len(n) for n, _ in rows), default=0)
    print(f"scenarios in {library.library_dir()} (run one by name: formation-mj run NAME)")
    for name, text in rows:
        print(f"  {name:<{width}}  {text}")
    sweeps = library.entries(library.sweeps_dir())
    if sweeps:
        print(f"sweeps in {library.sweeps_dir()} (formation-mj sweep NAME)")
        width = max(len(e.name) for e in sweeps)
        for e in sweeps:
            print(f"  {e.name:<{width}}  {e.path.name}")
    return EXIT_OK


def cmd_controllers(args: argparse.Namespace) -> int:
    """``formation-mj controllers``: every registered controller and safety filter, and
    where each comes from."""
    from formation_mj.scenario import registry
    from formation_mj.scenario.validation import Invalid

    kinds = ((registry.CONTROLLER, "controllers ([control] controller)", registry.DEFAULT),
             (registry.SAFETY, "safety filters ([safety] filter; default none)", None))
    regs = {kind: registry.registered(kind) for kind, _, _ in kinds}
    width = max(len(n) for r in regs.values() for n in r)
    for i, (kind, title, default_name) in enumerate(kinds):
        print(("\n" if i else "") + title + ":")
        for name in registry.names(kind):
            reg = regs[kind][name]
            try:
                text = registry.describe(registry.load(name, kind=kind))
            except Invalid as exc:
                text = f"(cannot be loaded: {exc.problem})"
            default = " [default]" if name == default_name else ""
            print(f"  {name:<{width}}  {text}{default}")
            print(f"  {'':<{width}}  from {reg.origin}: {reg.target}")
            for other in reg.shadowed:
                print(f"  {'':<{width}}  (also registered by {other}; the built-in wins)")
    return EXIT_OK


class _Parser(argparse.ArgumentParser):
    """argparse whose errors are one line and exit 2, like every other usage error."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"formation-mj: error: {self.prog}: {message} "
                              f"(see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="formation-mj",
        description="Leader-follower formation control (Cosic et al. 2013) in MuJoCo.")
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run a scenario headlessly and write its outputs")
    run.add_argument("scenario", help="scenario TOML file, or a library name (formation-mj "
                     "scenarios)")
    run.add_argument("--out", help="output folder (default runs/<name>)")
    run.add_argument("--plant", choices=PLANTS, help="plant (default: the scenario's, mujoco)")
    run.add_argument("--duration", type=float, help="simulated time [s]")
    run.add_argument("--seed", type=int, help="random seed")
    run.add_argument("--set", action="append", metavar="KEY=VALUE",
                     help="override a scenario key, e.g. control.leader.kp=3 (repeatable)")
    run.add_argument("--no-rrd", action="store_true", help="do not write run.rrd (Rerun)")
    run.add_argument("--no-mcap", action="store_true", help="do not write run.mcap (Foxglove)")
    run.add_argument("--no-figures", action="store_true",
                     help="do not draw trajectory.png, states.png, controls.png")
    run.add_argument("--overwrite", action="store_true",
                     help="replace --out even if it holds files formation-mj did not write")
    run.set_defaults(func=cmd_run)
    view = sub.add_parser("view", help="open a run's run.rrd (or run.mcap) in the Rerun viewer")
    view.add_argument("dir", help="run output folder")
    view.add_argument("--web", action="store_true",
                      help="serve the web viewer over HTTP instead of opening a window")
    view.set_defaults(func=cmd_view)
    plot = sub.add_parser("plot", help="re-draw a run's figures from timeseries.parquet")
    plot.add_argument("dir", help="run output folder")
    plot.set_defaults(func=cmd_plot)
    sub.add_parser("scenarios", help="list the scenario library (run one by name)"
                   ).set_defaults(func=cmd_scenarios)
    sub.add_parser("controllers", help="list the registered controllers and where they come "
                   "from").set_defaults(func=cmd_controllers)
    from formation_mj.tools.check import add_parser as add_check_parser

    add_check_parser(sub)
    from formation_mj.tools.compare import add_parser as add_compare_parser
    from formation_mj.tools.sweep import add_parser as add_sweep_parser

    add_sweep_parser(sub)
    add_compare_parser(sub)
    from formation_mj.tools.leaderboard import add_parser as add_leaderboard_parser

    add_leaderboard_parser(sub)
    from formation_mj.tools.paper_report import add_parser as add_paper_report_parser

    add_paper_report_parser(sub)
    from formation_mj.tools.bench import add_parser as add_bench_parser

    add_bench_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except (ScenarioError, CliError) as exc:
        print(f"formation-mj: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("formation-mj: interrupted; nothing written", file=sys.stderr)
        return 130
    except OSError as exc:  # a file that could not be read or written mid-command
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"formation-mj: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return EXIT_FAILED
    except Exception as exc:  # a bug, not the user's input: one line unless asked
        if os.environ.get("FORMATION_MJ_DEBUG"):
            raise
        print(f"formation-mj: internal error: {type(exc).__name__}: {exc} (this is a bug; "
              f"FORMATION_MJ_DEBUG=1 shows the traceback)", file=sys.stderr)
        return EXIT_FAILED


if __name__ == "__main__":
    raise SystemExit(main())
