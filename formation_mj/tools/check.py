"""``formation-mj check``: run scenarios and evaluate their ``[expect]`` tables.

``formation-mj check SCENARIO_OR_DIR ... [--plant P] [--jobs N] [--junit FILE]
[--set KEY=VALUE ...]``

Every file given must be a scenario with an ``[expect]`` table; a folder is
searched recursively for ``*.toml`` files and those with an ``[expect]`` table
are checked (every ``*.toml`` in it must be a valid scenario). Each scenario
runs once per plant of its ``expect.plants`` (or on ``--plant`` only), in
parallel processes when there are several runs and ``--jobs`` > 1. Prints a
table (scenario, plant, expectation, limit, measured, result), then for each
failure the events that caused it (time, pair, depth).

Exit status: 0 every expectation holds; 1 any fails (or a run crashed);
2 invalid input (a missing path, an invalid scenario, a file without
``[expect]``, a bad ``--set``; also a scenario that :func:`prepare` rejects).
``--junit FILE`` writes a JUnit XML report (one testsuite per scenario and
plant, one testcase per expectation) unless the input was invalid before
anything ran.
"""

from __future__ import annotations

import os
import sys
import time
import tomllib
import traceback
import xml.etree.ElementTree as ET
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from formation_mj.scenario import Scenario, ScenarioError, library, load_scenario
from formation_mj.tools.expectations import (
    REPORT_HEADER,
    Outcome,
    evaluate,
    failure_lines,
    format_table,
    report,
    report_rows,
)
from formation_mj.tools.options import parse_sets

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2


@dataclass(frozen=True)
class Job:
    """One run to check: a scenario file on one plant.

    Attributes
    ----------
    path : scenario file.
    plant : ``"mujoco"`` or ``"kinematic"``.
    overrides : dotted-key overrides (``--set``).
    """

    path: str
    plant: str
    overrides: tuple[tuple[str, Any], ...] = ()


@dataclass
class CheckResult:
    """A checked run.

    Attributes
    ----------
    job : what was run.
    name : scenario name.
    outcomes : evaluated expectations (empty when the run did not happen).
    metrics : the run's metrics (None when it did not happen).
    error : why the run did not happen (invalid scenario or a crash).
    invalid : the error is invalid input (a :class:`ScenarioError`).
    wall_s : wall time of the run [s].
    """

    job: Job
    name: str
    outcomes: list[Outcome] = field(default_factory=list)
    metrics: dict[str, Any] | None = None
    error: str | None = None
    invalid: bool = False
    wall_s: float = 0.0

    @property
    def passed(self) -> bool:
        """Every expectation held (and the run happened)."""
        return self.error is None and all(o.passed for o in self.outcomes)


def run_job(job: Job) -> dict[str, Any]:
    """Run one job (in a worker process or in-process); never raises.

    Returns
    -------
    dict
        ``metrics`` (dict or None), ``error`` (str or None), ``invalid``
        (bool) and ``wall_s`` [s]: plain data, cheap to send between processes.
    """
    t0 = time.perf_counter()
    try:
        from formation_mj.tools.pipeline import run

        sc = load_scenario(job.path, plant=job.plant, overrides=dict(job.overrides))
        metrics = run(sc).metrics
        return {"metrics": metrics, "error": None, "invalid": False,
                "wall_s": time.perf_counter() - t0}
    except ScenarioError as exc:
        return {"metrics": None, "error": str(exc), "invalid": True,
                "wall_s": time.perf_counter() - t0}
    except Exception as exc:  # a crash is reported as a failed run, not re-raised
        tb = traceback.format_exc(limit=-3)
        return {"metrics": None, "error": f"{type(exc).__name__}: {exc}\n{tb}",
                "invalid": False, "wall_s": time.perf_counter() - t0}


def _has_expect(path: Path) -> bool:
    try:
        return "expect" in tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return True  # let load_scenario report the problem


def discover(paths: Iterable[str | Path], overrides: Mapping[str, Any] | None = None,
             plant: str | None = None) -> list[tuple[Scenario, tuple[str, ...]]]:
    """Scenarios to check and the plants of each.

    Parameters
    ----------
    paths : scenario files and folders (searched recursively for ``*.toml``).
    overrides : dotted-key overrides applied to every scenario.
    plant : check on this plant only (default: each scenario's ``expect.plants``).

    Raises
    ------
    ScenarioError
        A missing path, an invalid scenario (any ``*.toml`` in a folder), a
        file given explicitly without ``[expect]``, a folder without any
        scenario with ``[expect]``, or a scenario found twice.
    """
    out: list[tuple[Scenario, tuple[str, ...]]] = []
    seen: dict[Path, str] = {}
    for arg in paths:
        p = library.resolve(arg)
        if p.is_dir():
            files = sorted(f for f in p.rglob("*.toml") if f.is_file())
            found = [f for f in files if _has_expect(f)]
            for f in files:  # every scenario in the folder must be valid
                if f not in found:
                    load_scenario(f)
            if not found:
                raise ScenarioError(str(p), "", "no scenario with an [expect] table in "
                                    "this folder")
        elif p.is_file():
            found = [p]
        else:
            raise ScenarioError(str(p), "", "no such file or folder")
        for f in found:
            sc = load_scenario(f, overrides=overrides)
            if sc.expect is None:
                raise ScenarioError(str(f), "expect", "no [expect] table: nothing to check")
            key = f.resolve()
            if key in seen:
                continue  # given twice (a file and its folder): check once
            seen[key] = str(f)
            out.append((sc, (plant,) if plant else sc.expect.plants))
    return out


ProgressFn = Callable[[CheckResult, int, int], None]


def run_checks(scenarios: Sequence[tuple[Scenario, tuple[str, ...]]],
               overrides: Mapping[str, Any] | None = None, jobs: int | None = None,
               progress: ProgressFn | None = None) -> list[CheckResult]:
    """Run every scenario on its plants and evaluate the expectations.

    Parameters
    ----------
    scenarios : from :func:`discover`.
    overrides : the same overrides :func:`discover` was given.
    jobs : worker processes (default: the number of CPUs); 1, or a single
        run, runs in this process.
    progress : called with each result as it finishes, and (done, total).

    Returns
    -------
    list of CheckResult
        In input order (scenario, then plant), whatever order they finished in.
    """
    ov = tuple((overrides or {}).items())
    todo: list[tuple[Scenario, Job]] = [(sc, Job(sc.source, p, ov))
                                        for sc, plants in scenarios for p in plants]
    workers = max(1, min(jobs or os.cpu_count() or 1, len(todo)))
    raw: dict[int, dict[str, Any]] = {}

    def finish(i: int, res: dict[str, Any]) -> None:
        raw[i] = res
        if progress is not None:
            progress(make_result(*todo[i], res), len(raw), len(todo))

    if workers == 1:
        for i, (_, job) in enumerate(todo):
            finish(i, run_job(job))
    else:
        import multiprocessing

        # spawn: workers import a fresh interpreter (no fork of a threaded parent).
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
            futures = {pool.submit(run_job, job): i for i, (_, job) in enumerate(todo)}
            for fut in as_completed(futures):
                finish(futures[fut], fut.result())
    return [make_result(sc, job, raw[i]) for i, (sc, job) in enumerate(todo)]


def make_result(sc: Scenario, job: Job, res: Mapping[str, Any]) -> CheckResult:
    """Evaluate the scenario's expectations on the output of :func:`run_job`."""
    out = CheckResult(job, sc.name, metrics=res["metrics"], error=res["error"],
                      invalid=res["invalid"], wall_s=res["wall_s"])
    if res["metrics"] is not None and sc.expect is not None:
        out.outcomes = evaluate(sc.expect.limits(job.plant), res["metrics"])
    return out


def exit_status(results: Sequence[CheckResult]) -> int:
    """2 if any scenario was invalid, else 1 if anything failed, else 0."""
    if any(r.invalid for r in results):
        return EXIT_USAGE
    return EXIT_OK if all(r.passed for r in results) else EXIT_FAILED


def text_report(results: Sequence[CheckResult]) -> str:
    """The table of every expectation, then failures with their events, then errors."""
    rows: list[list[str]] = []
    details: list[str] = []
    for r in results:
        if r.error is not None:
            rows.append([r.name, r.job.plant, "run", "-", "invalid" if r.invalid else "error",
                         "ERROR"])
            first = r.error.strip().splitlines()[0]
            details.append(f"ERROR {r.name} [{r.job.plant}]: {first}")
            continue
        rows += report_rows(r.name, r.job.plant, r.outcomes)
        details += failure_lines(r.name, r.job.plant, r.outcomes)
    lines = format_table(rows, REPORT_HEADER)
    n_fail = sum(not r.passed for r in results)
    n_rows = sum(len(r.outcomes) for r in results)
    n_bad = sum(not o.passed for r in results for o in r.outcomes)
    lines.append("")
    lines += details
    if details:
        lines.append("")
    lines.append(f"{len(results)} run(s), {n_rows} expectation(s): {n_bad} failed; "
                 f"{len(results) - n_fail} run(s) passed, {n_fail} did not")
    return "\n".join(lines)


def junit_xml(results: Sequence[CheckResult], name: str = "formation-mj check") -> ET.Element:
    """A JUnit XML tree: one ``testsuite`` per run, one ``testcase`` per expectation.

    A run that did not happen is one testcase ``run`` with an ``error``.
    Failures carry ``message`` = "limit ..., measured ..." and the events as text.
    """
    root = ET.Element("testsuites", name=name)
    totals = {"tests": 0, "failures": 0, "errors": 0}
    total_time = 0.0
    for r in results:
        suite = ET.SubElement(root, "testsuite", name=f"{r.name}[{r.job.plant}]")
        props = ET.SubElement(suite, "properties")
        for k, v in (("source", r.job.path), ("plant", r.job.plant)):
            ET.SubElement(props, "property", name=k, value=v)
        classname = f"{r.name}.{r.job.plant}"
        counts = {"tests": 0, "failures": 0, "errors": 0}
        if r.error is not None:
            case = ET.SubElement(suite, "testcase", classname=classname, name="run",
                                 time=f"{r.wall_s:.3f}")
            err = ET.SubElement(case, "error", type="InvalidScenario" if r.invalid
                                else "RunError", message=r.error.strip().splitlines()[0])
            err.text = r.error
            counts["tests"] += 1
            counts["errors"] += 1
        for i, o in enumerate(r.outcomes):
            case = ET.SubElement(suite, "testcase", classname=classname, name=o.label,
                                 time=f"{r.wall_s:.3f}" if i == 0 else "0.000")
            counts["tests"] += 1
            if not o.passed:
                counts["failures"] += 1
                fail = ET.SubElement(case, "failure", type="ExpectationFailed",
                                     message=f"limit {o.limit_text}, measured "
                                     f"{o.measured_text}")
                fail.text = "\n".join(failure_lines(r.name, r.job.plant, [o], max_events=50))
        out = ET.SubElement(suite, "system-out")
        out.text = report(r.name, r.job.plant, r.outcomes) if r.outcomes else (r.error or "")
        for k, v in counts.items():
            suite.set(k, str(v))
            totals[k] += v
        suite.set("time", f"{r.wall_s:.3f}")
        total_time += r.wall_s
    for k, v in totals.items():
        root.set(k, str(v))
    root.set("time", f"{total_time:.3f}")
    return root


#: The start of the root element of every report :func:`write_junit` writes.
JUNIT_ROOT = b'<testsuites name="formation-mj check"'


def is_our_junit(head: bytes) -> bool:
    """Whether a file starting with ``head`` is a report :func:`write_junit` wrote."""
    return JUNIT_ROOT in head


def write_junit(path: str | Path, results: Sequence[CheckResult]) -> None:
    """Write :func:`junit_xml` to ``path`` (UTF-8, with an XML declaration), atomically."""
    import io

    from formation_mj.tools.outputs import atomic_write

    tree = ET.ElementTree(junit_xml(results))
    ET.indent(tree)
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    tree.write(buf, encoding="utf-8", xml_declaration=True)
    atomic_write(p, buf.getvalue())


def cmd_check(args: Any) -> int:
    """The ``check`` subcommand (arguments from :func:`add_parser`)."""
    from formation_mj.tools.outputs import check_output_file

    overrides = parse_sets(args.set)
    if args.junit:  # before anything runs: an unwritable report is a usage error
        check_output_file(args.junit, args.overwrite, "--junit", is_our_junit)
    scenarios = discover(args.paths, overrides=overrides, plant=args.plant)
    if args.jobs is not None and args.jobs < 1:
        raise ScenarioError("--jobs", "", f"must be >= 1, got {args.jobs}")

    def progress(res: CheckResult, done: int, total: int) -> None:
        state = "ok" if res.passed else ("ERROR" if res.error else "FAIL")
        print(f"[{done}/{total}] {res.name} [{res.job.plant}] {state} "
              f"({res.wall_s:.1f} s)", file=sys.stderr, flush=True)

    results = run_checks(scenarios, overrides=overrides, jobs=args.jobs, progress=progress)
    print(text_report(results))
    if args.junit:
        write_junit(args.junit, results)
        print(f"wrote {args.junit}")
    for r in results:
        if r.invalid:
            print(f"formation-mj: error: {r.error}", file=sys.stderr)
    return exit_status(results)


def add_parser(sub: Any) -> None:
    """Add the ``check`` subcommand to the CLI's subparsers."""
    from formation_mj.scenario import PLANTS

    p = sub.add_parser("check", help="run scenarios and check their [expect] tables "
                       "(exit 0 all hold, 1 any fails, 2 invalid input)")
    p.add_argument("paths", nargs="+", metavar="SCENARIO_OR_DIR",
                   help="scenario files, or folders searched for *.toml with [expect]")
    p.add_argument("--plant", choices=PLANTS,
                   help="check on this plant only (default: each scenario's expect.plants)")
    p.add_argument("--jobs", "-j", type=int,
                   help="parallel worker processes (default: the number of CPUs)")
    p.add_argument("--junit", metavar="FILE", help="write a JUnit XML report")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a key in every scenario, e.g. control.followers.k_vac=0")
    p.add_argument("--overwrite", action="store_true",
                   help="replace --junit FILE even if formation-mj did not write it")
    p.set_defaults(func=cmd_check)
