"""``formation-mj sweep``: Monte Carlo and gain sweeps on Dask.

``formation-mj sweep SWEEP.toml [--out DIR] [--workers N | --scheduler ADDRESS]``

A sweep file names a scenario (relative to the sweep file), the plants, the
seeds and a ``[grid]`` of dotted scenario keys whose cartesian product is run
once per plant and seed::

    scenario = "paper.toml"          # relative to the sweep file
    plants = ["mujoco"]              # optional, default ["mujoco"]
    seeds = 4                        # seeds 0..3 (or an explicit list [0, 7, 9])

    [set]                            # optional: the same overrides for every run
    duration = 20.0

    [grid]                           # cartesian product over dotted scenario keys
    "control.followers.k_oac" = [14.0, 21.0, 28.0]
    "control.followers.kp_max" = [4.0, 8.0]

Every key is passed through to :func:`formation_mj.scenario.parse_scenario`
as an override, so any key the scenario accepts can be swept (``noise.*``
included), and each run's ``seed`` overrides the scenario's ``seed``.

The runs execute on dask.distributed: a ``LocalCluster`` of ``--workers``
processes with one thread each (default: the cores this process may use), or
the existing cluster behind ``--scheduler tcp://host:port``, unchanged (its
workers need this package installed; the scenario text is sent with each
task, so they need no shared file system).

Outputs in DIR (default ``runs/sweep-<sweep file stem>``):

* ``parts/<run key>.json`` — one file per finished run (status, error,
  the full metrics), written atomically (temporary file, fsync, rename) as
  each run arrives: an interrupted sweep loses no finished run, and running
  the same command again skips every run whose part exists. The run key is a
  hash of the scenario text, plant, seed and overrides, so an edited
  scenario or grid value re-runs exactly the runs it changes.
* ``results.parquet`` — one row per run of the sweep (sorted by ``run_id``),
  rewritten atomically from the parts at the end (also after Ctrl-C).
* ``sweep.json`` — the resolved sweep: files, plants, seeds, grid, and each
  run's id, key and overrides.
* ``pareto.png``, ``summary.md`` — :mod:`formation_mj.tools.sweep_report`.

Statuses: ``ok`` (completed), ``failed`` (physics error, a crash in the run,
or a lost worker: the last is not stored as a part, so it is retried by the
next invocation), ``invalid`` (the scenario rejected the overrides, or
:func:`~formation_mj.simulation.prepare` did). Results do not depend on
where or on how many workers the runs execute; the only wall-clock columns
are :data:`WALL_COLUMNS` (``wall_time_s`` and the per-step timings).

Exit status: 0 every run ok, 1 some run failed or was invalid, 2 an invalid
sweep file or option (the message names the file and the key; nothing is
written), 128 + signal number when interrupted (SIGINT, SIGTERM).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import sys
import threading
import time
import tomllib
import traceback
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

from formation_mj.metrics import TIMING_KEYS
from formation_mj.scenario import ScenarioError, library, parse_scenario
from formation_mj.tools.outputs import atomic_write, fsync_dir
from formation_mj.tools.signals import StopFlag
from formation_mj.tools.sweep_spec import (
    PART_FORMAT,
    RESERVED_KEYS,
    SWEEP_KEYS,
    RunSpec,
    Sweep,
    load_sweep,
    run_key,
)

__all__ = ["PART_FORMAT", "SWEEP_KEYS", "RunSpec", "Sweep", "SweepResult", "load_sweep",
           "run_key", "run_one", "run_sweep"]

#: Leading columns of ``results.parquet`` (grid keys follow ``run_id``).
ID_COLUMNS: tuple[str, ...] = ("run_id", "run_key", "grid_point")
STATUS_COLUMNS: tuple[str, ...] = ("seed", "plant", "status", "error")
#: The wall-clock columns (the metrics' timings); left out when results are compared.
WALL_COLUMNS: tuple[str, ...] = TIMING_KEYS
#: Metrics not copied into a row because the row has them already.
_DUPLICATE_METRICS = frozenset(RESERVED_KEYS)
#: Worst-over-robots columns ``worst.<metric>`` added to every row: metric → max or min.
WORST: Mapping[str, str] = MappingProxyType({
    "rms_tracking_error_m": "max",
    "max_tracking_error_m": "max",
    "rms_formation_error_m": "max",
    "min_obstacle_clearance_m": "min",
    "saturation_fraction": "max",
})
STATUSES: tuple[str, ...] = ("ok", "failed", "invalid")

# --------------------------------------------------------------------------
# One run (on a worker).


def run_one(scenario_text: str, source: str, plant: str,
            overrides: Sequence[tuple[str, Any]]) -> dict[str, Any]:
    """Run one scenario to the end on a worker; never raises for a bad run.

    Parameters
    ----------
    scenario_text : the scenario's TOML text.
    source : its file name, for messages.
    plant : ``"mujoco"`` or ``"kinematic"``.
    overrides : dotted key → value pairs (the seed among them).

    Returns
    -------
    dict
        ``status`` ("ok", "failed" or "invalid"), ``error`` (str or None),
        ``metrics`` (the metrics.json dictionary, None for an invalid run):
        plain JSON data.
    """
    from formation_mj.simulation import prepare
    from formation_mj.tools.pipeline import run

    try:
        sc = parse_scenario(tomllib.loads(scenario_text), source, plant=plant,
                            overrides=dict(overrides))
        prep = prepare(sc)
    except ScenarioError as exc:
        return {"status": "invalid", "error": str(exc), "metrics": None}
    try:
        # JSON round trip: the same plain data whether from a worker or a part file.
        metrics = json.loads(json.dumps(run(prep).metrics, allow_nan=False))
    except Exception as exc:  # a crash is a failed run, reported with its place
        tb = traceback.format_exc(limit=-3)
        return {"status": "failed", "error": f"{type(exc).__name__}: {exc}\n{tb}",
                "metrics": None}
    if not metrics["completed"]:
        return {"status": "failed", "error": metrics["failure"], "metrics": metrics}
    return {"status": "ok", "error": None, "metrics": metrics}


# --------------------------------------------------------------------------
# Rows and the results table.


def _is_vector(v: list[Any]) -> bool:
    return bool(v) and all(isinstance(x, int | float) and not isinstance(x, bool) for x in v)


def flatten_metrics(metrics: Mapping[str, Any]) -> dict[str, Any]:
    """Every scalar of a metrics dictionary as one flat dict.

    ``robots.<name>.<key>`` becomes ``<name>.<key>``; other nested tables
    join their keys with dots; a list of events (``contacts``,
    ``mode_switches``, ``obstacles``...) becomes its count ``n_<key>``; a
    list of numbers (a point such as ``goal``) is left out. ``seed`` and
    ``plant`` are left out (the row has them). Then the worst-over-robots
    columns ``worst.<key>`` (:data:`WORST`: the largest error and saturation,
    the smallest clearance; None if any robot's value is None).
    """
    out: dict[str, Any] = {}

    def walk(node: Mapping[str, Any], prefix: str) -> None:
        for k, v in node.items():
            key = f"{prefix}{k}"
            if not prefix and k in _DUPLICATE_METRICS:
                continue
            if isinstance(v, dict):
                walk(v, "" if (not prefix and k == "robots") else f"{key}.")
            elif isinstance(v, list):
                if not _is_vector(v):
                    out[f"{prefix}n_{k}"] = len(v)
            else:
                out[key] = v

    walk(metrics, "")
    robots = metrics.get("robots", {})
    for k, how in WORST.items():
        vals = [r[k] for r in robots.values() if k in r]
        if vals:
            ok = all(v is not None for v in vals)
            out[f"worst.{k}"] = (max(vals) if how == "max" else min(vals)) if ok else None
    return out


def make_row(run: RunSpec, outcome: Mapping[str, Any]) -> dict[str, Any]:
    """One ``results.parquet`` row: ids, grid values, seed, plant, status, metrics."""
    row: dict[str, Any] = {"run_id": run.run_id, "run_key": run.key, "grid_point": run.point}
    row.update(dict(run.params))
    row.update({"seed": run.seed, "plant": run.plant, "status": outcome["status"],
                "error": outcome["error"]})
    if outcome.get("metrics"):
        for k, v in flatten_metrics(outcome["metrics"]).items():
            row[f"metrics.{k}" if k in row else k] = v
    return row


def _column(values: list[Any]) -> Any:
    import pyarrow as pa

    try:
        return pa.array(values)
    except (pa.ArrowInvalid, pa.ArrowTypeError):
        return pa.array([None if v is None else json.dumps(v) if not isinstance(v, str)
                         else v for v in values], type=pa.string())


def results_table(rows: Sequence[Mapping[str, Any]], grid_keys: Sequence[str] = (),
                  id_columns: Sequence[str] = ID_COLUMNS) -> Any:
    """A pyarrow Table of rows, sorted by ``run_id``.

    Columns: ``id_columns`` (:data:`ID_COLUMNS`), the grid keys,
    :data:`STATUS_COLUMNS`, then the metric columns in alphabetical order
    (the same whatever the order in which the runs finished or were read
    back). Missing values are nulls.
    """
    import pyarrow as pa

    rows = sorted(rows, key=lambda r: r["run_id"])
    fixed = (*id_columns, *grid_keys, *STATUS_COLUMNS)
    names: dict[str, None] = dict.fromkeys(fixed)
    names.update(dict.fromkeys(sorted({k for r in rows for k in r} - set(fixed))))
    # A table that is None in some runs (``closest_obstacle`` of a run stopped at
    # step 0) would give an all-null column beside its flattened sub-columns.
    prefixes = {n.rsplit(".", 1)[0] for n in names if "." in n}
    keep = [n for n in names if n in fixed or n not in prefixes
            or any(r.get(n) is not None for r in rows)]
    return pa.table({n: _column([r.get(n) for r in rows]) for n in keep})


def read_results(path: str | Path, drop_wall: bool = False) -> Any:
    """Read ``results.parquet`` (optionally without :data:`WALL_COLUMNS`)."""
    import pyarrow.parquet as pq

    table = pq.read_table(path)
    if drop_wall:
        table = table.drop_columns([c for c in WALL_COLUMNS if c in table.column_names])
    return table


# --------------------------------------------------------------------------
# Durable parts.


def write_part(parts: Path, run: RunSpec, outcome: Mapping[str, Any]) -> None:
    """Store a finished run durably as ``parts/<key>.json``."""
    doc = {"format": PART_FORMAT, "run_key": run.key, "plant": run.plant, "seed": run.seed,
           "overrides": dict(run.overrides), **outcome}
    atomic_write(parts / f"{run.key}.json",
                 (json.dumps(doc, sort_keys=True, allow_nan=False) + "\n").encode())


def read_parts(parts: Path, runs: Sequence[RunSpec]) -> dict[str, dict[str, Any]]:
    """Finished outcomes by run key for the given runs (unreadable parts are ignored)."""
    done: dict[str, dict[str, Any]] = {}
    for run in runs:
        path = parts / f"{run.key}.json"
        try:
            doc = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        if doc.get("format") == PART_FORMAT and doc.get("status") in STATUSES:
            done[run.key] = {"status": doc["status"], "error": doc.get("error"),
                             "metrics": doc.get("metrics")}
    return done


# --------------------------------------------------------------------------
# Running a sweep.


@dataclass
class SweepResult:
    """What :func:`run_sweep` did.

    Attributes
    ----------
    out_dir : the output folder.
    runs : every run of the sweep.
    skipped : ids of runs already done before (their part existed).
    executed : ids of runs finished by this call, in completion order.
    counts : status → number of runs (all runs with an outcome).
    interrupted : the signal number that stopped the sweep, else None.
    wall_s : wall time of the call [s].
    """

    out_dir: Path
    runs: list[RunSpec]
    skipped: list[str] = field(default_factory=list)
    executed: list[str] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)
    interrupted: int | None = None
    wall_s: float = 0.0

    @property
    def remaining(self) -> int:
        return len(self.runs) - sum(self.counts.values())


def default_workers() -> int:
    """The number of cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


class Bar:
    """Rich progress bar: done / ok / failed / invalid / remaining (only on a TTY)."""

    def __init__(self, total: int, done: Mapping[str, int], enabled: bool,
                 title: str = "sweep") -> None:
        self._bar: Any = None
        self._counts = {s: done.get(s, 0) for s in STATUSES}
        if not enabled:
            return
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        self._bar = Progress(
            TextColumn(title), BarColumn(), MofNCompleteColumn(),
            TextColumn("ok {task.fields[ok]} · [red]failed {task.fields[failed]}[/red] · "
                       "[yellow]invalid {task.fields[invalid]}[/yellow] · "
                       "remaining {task.fields[remaining]}"),
            TimeElapsedColumn(), TimeRemainingColumn(), transient=False)
        self._bar.start()
        self._task = self._bar.add_task("sweep", total=total,
                                        completed=sum(self._counts.values()),
                                        remaining=total - sum(self._counts.values()),
                                        **self._counts)
        self._total = total

    def add(self, status: str) -> None:
        self._counts[status] += 1
        if self._bar is not None:
            n = sum(self._counts.values())
            self._bar.update(self._task, completed=n, remaining=self._total - n,
                             **self._counts)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.stop()


@contextmanager
def _workers_ignore_sigint() -> Iterator[None]:
    """Start worker processes with SIGINT ignored (inherited through exec).

    Ctrl-C in a terminal signals the whole foreground process group; the
    sweep process handles it (it stops and closes the cluster), so the
    workers must not die of it mid-run with a traceback each. A Ctrl-C in
    this short window is ignored.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


@contextmanager
def dask_client(workers: int | None = None, scheduler: str | None = None) -> Iterator[Any]:
    """A dask.distributed Client: on ``scheduler``, or on a new LocalCluster.

    The LocalCluster has ``workers`` worker processes (default
    :func:`default_workers`) with one thread each and no dashboard; it is
    closed at the end.

    Raises
    ------
    ScenarioError
        The scheduler cannot be reached.
    """
    import logging

    from distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            client = Client(scheduler, timeout="15s")
        except (OSError, TimeoutError, ValueError) as exc:  # ValueError: a bad address
            raise ScenarioError("--scheduler", "", f"cannot connect to {scheduler}: "
                                f"{exc}") from None
        try:
            yield client
        finally:
            client.close()
        return
    n = workers if workers is not None else default_workers()
    with _workers_ignore_sigint():
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=logging.ERROR)
    try:
        client = Client(cluster)
        try:
            yield client
        finally:
            client.close()
    finally:
        cluster.close()


def open_batch_dir(out_dir: str | Path, overwrite: bool, inputs: Sequence[Path],
                   kind: str) -> Path:
    """The output folder of a sweep or a leaderboard: checked
    (:func:`formation_mj.tools.outputs.check_output_dir`; a folder of the same
    ``kind`` is resumed) and, with ``overwrite``, emptied."""
    from formation_mj.tools.outputs import check_output_dir

    out = check_output_dir(Path(out_dir), overwrite, inputs=inputs, kind=kind)
    if overwrite and out.exists():
        shutil.rmtree(out)
    return out


def run_batch(kind: str, out: Path, spec: Mapping[str, Any], result: Any,
              task: Callable[[Any], tuple[Any, ...]],
              row: Callable[[Any, Mapping[str, Any]], dict[str, Any]],
              table: Callable[[list[dict[str, Any]]], Any], workers: int | None,
              scheduler: str | None, progress: bool, client: Any) -> list[dict[str, Any]]:
    """What a sweep and a leaderboard share: run every run of ``result.runs`` without a
    part in ``out/parts``, on dask, and write ``results.parquet``.

    ``spec`` is written to ``out/<kind>.json``; ``task(run)`` gives a run's
    (scenario text, its path, plant, overrides); ``row(run, outcome)`` its
    results row; ``table(rows)`` the results table. ``result`` (a
    :class:`SweepResult`-like record) gets ``skipped``, ``executed``,
    ``counts`` and ``interrupted``. SIGINT/SIGTERM stop the batch after the
    runs in flight (``result.interrupted``); the rows of every run with an
    outcome are returned and written however it ends.
    """
    runs = result.runs
    parts = out / "parts"
    parts.mkdir(parents=True, exist_ok=True)
    for stale in parts.glob(".*.tmp"):
        stale.unlink(missing_ok=True)
    atomic_write(out / f"{kind}.json",
                 (json.dumps(spec, indent=2, allow_nan=False) + "\n").encode())
    outcomes = read_parts(parts, runs)
    result.skipped = [r.run_id for r in runs if r.key in outcomes]
    todo = [r for r in runs if r.key not in outcomes]
    counts = {s: 0 for s in STATUSES}
    for o in outcomes.values():
        counts[o["status"]] += 1
    bar = Bar(len(runs), counts, enabled=progress and bool(todo), title=kind)
    stop = StopFlag()
    try:
        with stop.armed():
            if todo and stop.signum is None and client is not None:
                execute(client, todo, task, parts, outcomes, result, bar, stop)
            elif todo and stop.signum is None:
                with dask_client(workers, scheduler) as own:
                    execute(own, todo, task, parts, outcomes, result, bar, stop)
            result.interrupted = stop.signum
    finally:
        bar.close()
        rows = [row(r, outcomes[r.key]) for r in runs if r.key in outcomes]
        result.counts = {s: sum(1 for r in rows if r["status"] == s) for s in STATUSES}
        write_results(out, table(rows))
    return rows


def run_sweep(sweep: Sweep, out_dir: str | Path, workers: int | None = None,
              scheduler: str | None = None, progress: bool = False,
              report: bool = True, client: Any = None,
              overwrite: bool = False) -> SweepResult:
    """Run every run of ``sweep`` not already in ``out_dir`` and write the outputs.

    Parameters
    ----------
    sweep : from :func:`load_sweep`.
    out_dir : output folder (created).
    workers : LocalCluster size (default :func:`default_workers`).
    scheduler : address of an existing Dask scheduler instead.
    progress : show a progress bar (rich) on stderr.
    report : write ``pareto.png`` and ``summary.md`` when the sweep completes.
    client : an existing ``distributed.Client`` to use (then ``workers`` and
        ``scheduler`` are ignored and the client is left open).
    overwrite : start afresh: delete ``out_dir`` first, even if it is not a
        sweep folder (without it, only an absent, empty or sweep folder is
        accepted, and a sweep folder is resumed).

    Raises
    ------
    UsageError
        ``out_dir`` is not a sweep folder (without ``overwrite``), or may not
        be used at all (:func:`formation_mj.tools.outputs.check_output_dir`).

    Returns
    -------
    SweepResult
        What ran; :attr:`SweepResult.interrupted` is set after SIGINT/SIGTERM
        (``results.parquet`` then holds the runs finished so far).
    """
    from formation_mj.tools.outputs import write_marker

    t0 = time.perf_counter()
    out = open_batch_dir(out_dir, overwrite, sweep.inputs, "sweep")
    result = SweepResult(out, sweep.runs())

    def task(r: RunSpec) -> tuple[Any, ...]:
        return sweep.scenario_text, str(sweep.scenario_path), r.plant, r.overrides

    rows = run_batch("sweep", out, sweep.to_json(), result, task, make_row,
                     lambda rows: results_table(rows, sweep.grid_keys), workers, scheduler,
                     progress, client)
    if report and result.interrupted is None:
        from formation_mj.tools.sweep_report import write_report

        write_report(out, sweep, rows)
    write_marker(out, "sweep")
    result.wall_s = time.perf_counter() - t0
    return result


def execute(client: Any, todo: Sequence[Any], task: Callable[[Any], tuple[Any, ...]],
            parts: Path, outcomes: dict[str, dict[str, Any]], result: Any, bar: Bar,
            stop: StopFlag) -> None:
    """Submit ``todo`` and store each outcome as it arrives, until done or stopped.

    Each run (with ``run_id``, ``key``, ``plant``, ``seed``, ``overrides``)
    becomes one :func:`run_one` task with the arguments ``task(run)``; its
    outcome is stored as a part (:func:`write_part`), in ``outcomes`` by
    key, and its id appended to ``result.executed``. Also used by
    ``formation-mj leaderboard``.
    """
    from distributed import as_completed

    by_key: dict[str, Any] = {}
    futures = []
    for r in todo:
        fut = client.submit(run_one, *task(r), key=f"formation-mj-{r.run_id}-{r.key}",
                            pure=False)
        by_key[fut.key] = r
        futures.append(fut)
    ac = as_completed(futures)
    try:
        while not ac.is_empty() and stop.signum is None:
            batch = ac.next_batch(block=False)
            if not batch:
                time.sleep(0.05)
                continue
            for fut in batch:
                if stop.signum is not None:
                    break
                r = by_key[fut.key]
                try:
                    outcome = fut.result()
                except Exception as exc:  # a lost worker: not stored, retried next time
                    outcome = {"status": "failed", "metrics": None,
                               "error": f"dask: {type(exc).__name__}: {exc}"}
                else:
                    write_part(parts, r, outcome)
                outcomes[r.key] = outcome
                result.executed.append(r.run_id)
                bar.add(outcome["status"])
    finally:
        client.cancel([f for f in futures if not f.done()], force=True)


def write_results(out: Path, table: Any) -> None:
    """``results.parquet`` in ``out``, replaced atomically (zstd)."""
    import pyarrow.parquet as pq

    tmp = out / f".results.parquet.{os.getpid()}.tmp"
    pq.write_table(table, tmp, compression="zstd")
    with open(tmp, "rb") as fh:
        os.fsync(fh.fileno())
    os.replace(tmp, out / "results.parquet")
    fsync_dir(out)


# --------------------------------------------------------------------------
# CLI.


def batch_output(args: argparse.Namespace, kind: str, source: str,
                 inputs: Sequence[Path]) -> Path:
    """The CLI's checks before a sweep or a leaderboard runs (``kind``): ``--workers``,
    the output folder (default ``runs/<kind>-<file stem>``) and, with ``--scheduler``,
    the scheduler reached before anything is written (a wrong address is a usage
    error)."""
    from formation_mj.tools.outputs import check_output_dir

    if args.workers is not None and args.workers < 1:
        raise ScenarioError("--workers", "", f"must be >= 1, got {args.workers}")
    out = Path(args.out) if args.out else Path("runs") / f"{kind}-{Path(source).stem}"
    check_output_dir(out, args.overwrite, inputs=inputs, kind=kind)
    if args.scheduler is not None:
        with dask_client(scheduler=args.scheduler):
            pass
    return out


def batch_exit(kind: str, source: str, res: Any, out: Path, args: argparse.Namespace,
               table: Callable[[], str] | None = None) -> int:
    """Print what a sweep or leaderboard did (and ``table()`` when it completed);
    the exit status: 0 all ok, 1 some run failed or was invalid, 128 + signal."""
    c = res.counts
    where = (f"scheduler {args.scheduler}" if args.scheduler
             else f"{args.workers or default_workers()} local worker(s)")
    print(f"{kind} {source}: {len(res.runs)} runs ({len(res.skipped)} already done, "
          f"{len(res.executed)} run now on {where}, {res.wall_s:.1f} s): ok {c['ok']}, "
          f"failed {c['failed']}, invalid {c['invalid']}, remaining {res.remaining}; "
          f"wrote {out}/")
    if res.interrupted is not None:
        print(f"formation-mj: {kind} interrupted by {signal.Signals(res.interrupted).name}; "
              f"{out}/results.parquet has the {sum(c.values())} finished runs; run the same "
              f"command again to resume", file=sys.stderr)
        return 128 + res.interrupted
    if table is not None:
        print(table())
    return 0 if c["ok"] == len(res.runs) else 1


def add_batch_options(p: argparse.ArgumentParser, kind: str, source: str) -> None:
    """``--out``, ``--workers`` | ``--scheduler``, ``--overwrite`` of ``sweep`` and
    ``leaderboard``."""
    p.add_argument("--out", help=f"output folder (default runs/{kind}-<{source} stem>)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--workers", type=int,
                   help=f"local worker processes, 1 thread each (default: the cores, "
                   f"{default_workers()})")
    g.add_argument("--scheduler", metavar="ADDRESS",
                   help="address of an existing Dask scheduler, e.g. tcp://host:8786")
    p.add_argument("--overwrite", action="store_true",
                   help=f"start afresh: delete --out first, even if it is not a {kind} "
                   f"folder")


def cmd_sweep(args: argparse.Namespace) -> int:
    """``formation-mj sweep``: see the module docstring."""
    sweep = load_sweep(library.resolve(args.sweep, library.sweeps_dir()))
    out = batch_output(args, "sweep", args.sweep, sweep.inputs)
    res = run_sweep(sweep, out, workers=args.workers, scheduler=args.scheduler,
                    progress=sys.stderr.isatty(), overwrite=args.overwrite)
    return batch_exit("sweep", sweep.source, res, out, args)


def add_parser(sub: Any) -> None:
    """Add ``sweep`` to the CLI's subparsers."""
    p = sub.add_parser("sweep", help="run a parameter / Monte Carlo sweep on Dask",
                       description="Run every grid point x plant x seed of SWEEP.toml on "
                       "dask.distributed; write results.parquet, pareto.png, summary.md. "
                       "Re-running the same command resumes.")
    p.add_argument("sweep", help="sweep TOML file")
    add_batch_options(p, "sweep", "sweep file")
    p.set_defaults(func=cmd_sweep)
