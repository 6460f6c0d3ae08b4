"""One function runs a scenario end to end: prepare → simulate → metrics → outputs.

Every command goes through :func:`run`: ``formation-mj run`` (with an output
folder and its sinks), ``check``, ``sweep``, ``compare``, ``bench``, the
testing API and the pytest plugin (without one: the metrics in memory).
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from formation_mj.metrics import compute_metrics
from formation_mj.scenario import Scenario
from formation_mj.simulation import Prepared, Record, prepare, simulate
from formation_mj.simulation.loop import ProgressFn, StepObserver, StopFn
from formation_mj.sinks import make
from formation_mj.tools.outputs import atomic_directory, check_output_dir


@dataclass
class RunResult:
    """A finished run (also one that failed or was stopped part-way).

    Attributes
    ----------
    scenario : the scenario as run.
    prepared : its compiled plant, plan and controller class.
    record : the recorded series.
    metrics : the ``metrics.json`` dictionary.
    out_dir : where the outputs were written (None: not written).
    seconds : wall time of each stage [s]: ``prepare``, ``simulate``,
        ``metrics``, ``outputs`` (the sinks' writing after the run).
    """

    scenario: Scenario
    prepared: Prepared
    record: Record
    metrics: dict[str, Any]
    out_dir: Path | None = None
    seconds: dict[str, float] = field(default_factory=dict)

    @property
    def completed(self) -> bool:
        return bool(self.metrics["completed"])


def run(scenario: Scenario | Prepared, out: Path | str | None = None,
        sinks: Iterable[str] | None = None, overwrite: bool = False,
        inputs: Sequence[Path | str] = (), progress: ProgressFn | None = None,
        stop: StopFn | None = None, observers: Sequence[StepObserver] = ()) -> RunResult:
    """Run a scenario to its end (or its failure, or ``stop``) and compute its metrics.

    Parameters
    ----------
    scenario : a validated scenario, or one already prepared.
    out : the output folder; None writes nothing. It is checked before the
        scenario is prepared (:func:`~formation_mj.tools.outputs.check_output_dir`)
        and replaced as a whole when everything is written.
    sinks : the sinks to write (:mod:`formation_mj.sinks`; default all).
    overwrite : replace an output folder formation-mj did not write.
    inputs : the files the command read (the output folder may not hold them).
    progress, stop, observers : passed to :func:`~formation_mj.simulation.simulate`.

    Raises
    ------
    ScenarioError
        The scenario is invalid for its compiled model (nothing is written).
    UsageError
        ``out`` may not be written (nothing is written).
    OutputKept
        The outputs were written but ``out`` changed meanwhile; they are kept
        beside it.
    """
    seconds: dict[str, float] = {}
    target = None if out is None else check_output_dir(Path(out), overwrite, inputs=inputs)
    t0 = time.perf_counter()
    prep = scenario if isinstance(scenario, Prepared) else prepare(scenario)
    seconds["prepare"] = time.perf_counter() - t0
    if target is None:
        t0 = time.perf_counter()
        rec = simulate(prep, progress, observers, stop)
        seconds["simulate"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        metrics = compute_metrics(prep, rec)
        seconds["metrics"] = time.perf_counter() - t0
        return RunResult(prep.scenario, prep, rec, metrics, None, seconds)
    with atomic_directory(target, "run", overwrite, inputs=inputs) as tmp:
        built = make(sinks)
        for sink in built:
            sink.open(tmp, prep)
        t0 = time.perf_counter()
        rec = simulate(prep, progress, [*(s for s in built if s.streams), *observers], stop)
        seconds["simulate"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        metrics = compute_metrics(prep, rec)
        seconds["metrics"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        for sink in built:
            sink.write(rec, metrics)
        seconds["outputs"] = time.perf_counter() - t0
    return RunResult(prep.scenario, prep, rec, metrics, target, seconds)
