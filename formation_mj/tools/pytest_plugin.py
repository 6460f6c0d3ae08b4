"""pytest plugin: scenario files with an ``[expect]`` table as test items.

Registered through the ``pytest11`` entry point ``formation_mj``, so it is
active wherever formation-mj is installed, and does nothing unless asked::

    pytest --formation-scenarios scenarios            # only the scenarios
    pytest tests --formation-scenarios scenarios      # the tests and the scenarios
    pytest --formation-scenarios scenarios --formation-jobs 2 --formation-plant mujoco

Every ``*.toml`` under a given folder (or a given file) that has an
``[expect]`` table becomes one item per plant of its ``expect.plants``,
``path/to/file.toml::<name>[<plant>]``. An item fails with the report of
``formation-mj check``: the table of expectations and, for each failure, the
events that caused it; an invalid scenario is a collection error with its
one-line message. With ``--formation-jobs N`` > 1 the runs of all collected
scenario items start in N worker processes when the first one is reached.

The module imports only pytest and the standard library at import time
(it is loaded in every pytest session of an environment that has
formation-mj installed).
"""

from __future__ import annotations

import tomllib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

_RUNNER = pytest.StashKey["_Runner"]()
_DIRS = pytest.StashKey["tuple[Path, ...]"]()


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("formation-mj", "formation-mj scenario expectations")
    group.addoption("--formation-scenarios", action="append", default=[], metavar="DIR",
                    help="collect every scenario *.toml with an [expect] table under DIR "
                    "(repeatable) as one test item per scenario and plant")
    group.addoption("--formation-plant", choices=("mujoco", "kinematic"), default=None,
                    help="check the scenarios on this plant only")
    group.addoption("--formation-jobs", type=int, default=1, metavar="N",
                    help="run the scenario items in N worker processes (default 1: "
                    "in the pytest process)")


def pytest_configure(config: pytest.Config) -> None:
    dirs = tuple(Path(d).resolve() for d in config.getoption("formation_scenarios"))
    config.stash[_DIRS] = dirs
    if not dirs:
        return
    for d in dirs:
        if not d.exists():
            raise pytest.UsageError(f"--formation-scenarios: no such file or folder: {d}")
    if config.getoption("formation_jobs") < 1:
        raise pytest.UsageError("--formation-jobs must be >= 1")
    args = [str(d) for d in dirs]
    if config.args_source == pytest.Config.ArgsSource.ARGS:
        # Paths on the command line: collect the scenarios as well, unless a
        # path given already selects (part of) a scenario folder.
        given = [Path(a.split("::")[0]).resolve() for a in config.args]
        config.args += [a for a, d in zip(args, dirs, strict=True)
                        if not any(d == g or g in d.parents or d in g.parents
                                   for g in given)]
    else:
        # Only the option: collect only the scenarios (not testpaths / cwd).
        config.args[:] = args


def _wanted(config: pytest.Config, path: Path) -> bool:
    dirs = config.stash.get(_DIRS, ())
    if path.suffix != ".toml" or not dirs:
        return False
    p = path.resolve()
    return any(p == d or d in p.parents for d in dirs)


def pytest_collect_file(file_path: Path, parent: pytest.Collector) -> pytest.Collector | None:
    if not _wanted(parent.config, file_path):
        return None
    try:
        raw = tomllib.loads(file_path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return ScenarioFile.from_parent(parent, path=file_path)  # reports the error
    if "expect" not in raw:
        return None
    return ScenarioFile.from_parent(parent, path=file_path)


class ScenarioFile(pytest.File):
    """A scenario file: one :class:`ScenarioItem` per plant."""

    def collect(self) -> Iterator[ScenarioItem]:
        from formation_mj.scenario import ScenarioError, load_scenario

        try:
            sc = load_scenario(self.path)
        except ScenarioError as exc:
            raise self.CollectError(f"invalid scenario: {exc}") from None
        if sc.expect is None:
            raise self.CollectError(f"{self.path}: no [expect] table")
        only = self.config.getoption("formation_plant")
        for plant in sc.expect.plants:
            if only is None or plant == only:
                yield ScenarioItem.from_parent(self, name=f"{sc.name}[{plant}]", plant=plant,
                                               scenario_name=sc.name)


class ScenarioFailed(Exception):
    """Raised by a failing item; its text is the report."""


class ScenarioItem(pytest.Item):
    """One scenario on one plant: run it, evaluate its ``[expect]`` table."""

    def __init__(self, *, plant: str, scenario_name: str, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.plant = plant
        self.scenario_name = scenario_name

    def runtest(self) -> None:
        from formation_mj.scenario import load_scenario
        from formation_mj.tools.check import Job, make_result
        from formation_mj.tools.expectations import report

        sc = load_scenario(self.path)
        res = _runner(self.config, self.session).result(self)
        checked = make_result(sc, Job(str(self.path), self.plant), res)
        for o in checked.outcomes:
            self.user_properties.append((o.label, o.measured_text))
        if checked.error is not None:
            raise ScenarioFailed(f"{sc.name} [{self.plant}] did not run:\n{checked.error}")
        if not checked.passed:
            failed = [o.label for o in checked.outcomes if not o.passed]
            raise ScenarioFailed(f"{sc.name} [{self.plant}]: {len(failed)} of "
                                 f"{len(checked.outcomes)} expectations failed: "
                                 f"{', '.join(failed)}\n"
                                 + report(sc.name, self.plant, checked.outcomes))

    def repr_failure(self, excinfo: pytest.ExceptionInfo[BaseException],
                     style: Any = None) -> str:
        from formation_mj.scenario import ScenarioError

        if isinstance(excinfo.value, ScenarioFailed | ScenarioError):
            return str(excinfo.value)
        return super().repr_failure(excinfo, style=style)

    def reportinfo(self) -> tuple[Path, int | None, str]:
        return self.path, None, f"scenario {self.scenario_name} on the {self.plant} plant"


class _Runner:
    """Runs the scenario items, in process or ahead of time in worker processes."""

    def __init__(self, jobs: int) -> None:
        self.jobs = jobs
        self._pool: Any = None
        self._futures: dict[str, Any] = {}

    def result(self, item: ScenarioItem) -> dict[str, Any]:
        from formation_mj.tools.check import Job, run_job

        if self.jobs > 1 and self._pool is None:
            self._start(item.session)
        fut = self._futures.pop(item.nodeid, None)
        if fut is not None:
            return fut.result()
        return run_job(Job(str(item.path), item.plant))

    def _start(self, session: pytest.Session) -> None:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        from formation_mj.tools.check import Job, run_job

        items = [i for i in session.items if isinstance(i, ScenarioItem)]
        self._pool = ProcessPoolExecutor(max_workers=min(self.jobs, max(1, len(items))),
                                         mp_context=multiprocessing.get_context("spawn"))
        for i in items:
            self._futures[i.nodeid] = self._pool.submit(run_job, Job(str(i.path), i.plant))

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


def _runner(config: pytest.Config, session: pytest.Session) -> _Runner:
    if _RUNNER not in config.stash:
        config.stash[_RUNNER] = _Runner(config.getoption("formation_jobs"))
    return config.stash[_RUNNER]


def pytest_sessionfinish(session: pytest.Session) -> None:
    runner = session.config.stash.get(_RUNNER, None)
    if runner is not None:
        runner.close()
