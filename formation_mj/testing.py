"""A small Python API for hand-written tests of scenarios.

>>> from formation_mj.testing import run_scenario, assert_no_robot_contacts
>>> res = run_scenario("scenarios/paper.toml", plant="kinematic", duration=10.0)
>>> assert_no_robot_contacts(res)
>>> res.check()                                  # the scenario's own [expect] table
>>> res.check(max_penetration_m=0.005, follower1={"max_rms_tracking_error_m": 0.2})

Overrides are scenario keys: top-level ones as keywords (``duration=10``),
dotted ones with ``__`` for ``.`` (``control__followers__k_vac=0`` is
``--set control.followers.k_vac=0``) or in ``overrides={...}``.

Every assertion goes through the same evaluator as ``formation-mj check``
(:mod:`formation_mj.tools.expectations`), so a failure message is the same table
and event list (time, pair, depth).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from formation_mj.scenario import PLANTS, Scenario, ScenarioError, load_scenario, parse_scenario
from formation_mj.scenario.expect import parse_expect
from formation_mj.simulation import Prepared, Record
from formation_mj.tools.expectations import Outcome, evaluate, report


class ExpectationFailed(AssertionError):
    """Expectations did not hold; ``str()`` is the report, ``outcomes`` the rows."""

    def __init__(self, text: str, outcomes: list[Outcome]) -> None:
        super().__init__(text)
        self.outcomes = outcomes


@dataclass
class ScenarioResult:
    """A finished run.

    Attributes
    ----------
    scenario : the scenario as run (plant and overrides applied).
    prepared : compiled plant and planned trajectory.
    record : the recorded time series.
    metrics : the ``metrics.json`` dictionary.
    """

    scenario: Scenario
    prepared: Prepared
    record: Record
    metrics: dict[str, Any]

    @property
    def plant(self) -> str:
        return self.scenario.plant

    @property
    def events(self) -> list[dict[str, Any]]:
        """The plant's contact events (metrics ``contacts``)."""
        return self.metrics["contacts"]

    @property
    def overlaps(self) -> list[dict[str, Any]]:
        """Geometric footprint overlap events (metrics ``geometric_overlaps``)."""
        return self.metrics["geometric_overlaps"]

    @property
    def robot_robot_events(self) -> list[dict[str, Any]]:
        robots = set(self.scenario.robot_names)
        return [e for e in self.events if e["a"] in robots and e["b"] in robots]

    @property
    def robot_obstacle_events(self) -> list[dict[str, Any]]:
        robots = set(self.scenario.robot_names)
        return [e for e in self.events if not (e["a"] in robots and e["b"] in robots)]

    def outcomes(self, **limits: Any) -> list[Outcome]:
        """Evaluate ``limits`` (an ad-hoc ``[expect]`` table), or without
        arguments the scenario's own ``[expect]`` table."""
        if limits:
            exp = parse_expect(limits, self.scenario.robot_names, PLANTS, key="limits")
        elif self.scenario.expect is not None:
            exp = self.scenario.expect
        else:
            raise ValueError(f"{self.scenario.source}: no [expect] table and no limits given")
        return evaluate(exp.limits(self.plant), self.metrics)

    def report(self, **limits: Any) -> str:
        """The table (and failures) for :meth:`outcomes`."""
        return report(self.scenario.name, self.plant, self.outcomes(**limits))

    def check(self, **limits: Any) -> list[Outcome]:
        """Like :meth:`outcomes`, raising :class:`ExpectationFailed` if any fails."""
        rows = self.outcomes(**limits)
        if not all(o.passed for o in rows):
            raise ExpectationFailed(report(self.scenario.name, self.plant, rows), rows)
        return rows


def _dotted(overrides: Mapping[str, Any]) -> dict[str, Any]:
    return {k.replace("__", "."): v for k, v in overrides.items()}


_REPLACEABLE = ("duration", "seed", "description", "name")


def run_scenario(path_or_scenario: str | Path | Scenario | Mapping[str, Any],
                 plant: str | None = None, overrides: Mapping[str, Any] | None = None,
                 **kw_overrides: Any) -> ScenarioResult:
    """Run a scenario to the end and compute its metrics.

    Parameters
    ----------
    path_or_scenario : a scenario file, a parsed :class:`Scenario`, or a raw
        TOML tree (a dict as from ``tomllib``).
    plant : ``"mujoco"`` or ``"kinematic"`` (default: the scenario's).
    overrides : dotted keys, as ``--set`` (``{"control.leader.kp": 3}``).
    **kw_overrides : more overrides, ``__`` standing for ``.``.

    Raises
    ------
    ScenarioError
        Invalid scenario or override.
    TypeError
        Nested overrides of an already parsed :class:`Scenario` (pass the
        path or the TOML tree instead); only ``duration``, ``seed``,
        ``description`` and ``name`` can be replaced on one.
    """
    from formation_mj.tools.pipeline import run

    ov = {**_dotted(overrides or {}), **_dotted(kw_overrides)}
    if isinstance(path_or_scenario, Scenario):
        sc = path_or_scenario
        bad = [k for k in ov if k not in _REPLACEABLE]
        if bad:
            raise TypeError(f"cannot override {', '.join(bad)} on a parsed Scenario; pass "
                            f"the scenario file or its TOML tree to run_scenario instead")
        if plant is not None and plant not in PLANTS:
            raise ScenarioError(sc.source, "plant", f"must be one of {PLANTS}, got {plant!r}")
        if "duration" in ov and not (isinstance(ov["duration"], int | float)
                                     and ov["duration"] >= sc.control.control_period):
            raise ScenarioError(sc.source, "duration", f"must be a number >= the control "
                                f"period, got {ov['duration']!r}")
        sc = dataclasses.replace(sc, plant=plant or sc.plant, **ov)
    elif isinstance(path_or_scenario, Mapping):
        sc = parse_scenario(dict(path_or_scenario), "<mapping>", plant=plant, overrides=ov)
    else:
        sc = load_scenario(path_or_scenario, plant=plant, overrides=ov)
    res = run(sc)
    return ScenarioResult(sc, res.prepared, res.record, res.metrics)


# --------------------------------------------------------------------------
# Assertion helpers: thin wrappers over ScenarioResult.check.


def assert_expectations(result: ScenarioResult, **limits: Any) -> None:
    """The scenario's ``[expect]`` table (or ``limits``) holds."""
    result.check(**limits)


def assert_completed(result: ScenarioResult) -> None:
    """The run ended without a physics failure."""
    if not result.metrics["completed"]:
        raise AssertionError(f"{result.scenario.name} [{result.plant}]: run failed: "
                             f"{result.metrics['failure']}")


def assert_no_robot_contacts(result: ScenarioResult, robot: str | None = None) -> None:
    """No robot-robot contact event (of ``robot``, or of any robot)."""
    _check_one(result, "max_robot_robot_contacts", 0, robot)


def assert_no_obstacle_contacts(result: ScenarioResult, robot: str | None = None) -> None:
    """No robot-obstacle contact event (of ``robot``, or of any robot)."""
    _check_one(result, "max_robot_obstacle_contacts", 0, robot)


def assert_max_penetration(result: ScenarioResult, limit_m: float,
                           robot: str | None = None) -> None:
    """No contact deeper than ``limit_m`` [m] (of ``robot``, or of any robot)."""
    _check_one(result, "max_penetration_m", limit_m, robot)


def assert_min_clearance(result: ScenarioResult, obstacle_m: float | None = None,
                         robot_gap_m: float | None = None, robot: str | None = None) -> None:
    """Footprint-to-obstacle clearance >= ``obstacle_m`` and robot gap >=
    ``robot_gap_m`` [m] over the run."""
    limits: dict[str, float] = {}
    if obstacle_m is not None:
        limits["min_obstacle_clearance_m"] = obstacle_m
    if robot_gap_m is not None:
        limits["min_robot_gap_m"] = robot_gap_m
    if not limits:
        raise TypeError("give obstacle_m and/or robot_gap_m")
    result.check(**({robot: limits} if robot else limits))


def assert_reached_goal(result: ScenarioResult, within_s: float | None = None) -> None:
    """The formation reached the goal (within ``within_s`` [s] if given)."""
    result.check(reach_goal_within_s=within_s if within_s is not None
                 else result.scenario.duration)


def _check_one(result: ScenarioResult, key: str, value: float, robot: str | None) -> None:
    result.check(**({robot: {key: value}} if robot else {key: value}))
