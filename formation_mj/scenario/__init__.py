"""Scenarios: TOML files in, frozen validated :class:`Scenario` objects out.

The lowest layer of the package: everything above reads a :class:`Scenario`;
this layer imports no other part of formation-mj (controllers are found
through the registry, :mod:`formation_mj.scenario.registry`, by name).
"""

from formation_mj.scenario.schema import (
    PLANTS,
    FollowerSpec,
    ObstacleSpec,
    Scenario,
    ScenarioError,
    apply_overrides,
    load_scenario,
    parse_scenario,
    parse_value,
)

__all__ = [
    "PLANTS",
    "FollowerSpec",
    "ObstacleSpec",
    "Scenario",
    "ScenarioError",
    "apply_overrides",
    "load_scenario",
    "parse_scenario",
    "parse_value",
]
