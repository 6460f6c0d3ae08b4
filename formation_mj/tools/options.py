"""Command-line options every command shares: ``--set``, ``--duration``, ``--seed``."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from formation_mj.scenario import ScenarioError, parse_value


def parse_sets(items: Sequence[str] | None, source: str = "--set") -> dict[str, Any]:
    """``KEY=VALUE`` strings to dotted overrides (values parsed as TOML; bare words are
    strings). ``source`` names the input in the error message."""
    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ScenarioError(source, "--set", f"expected dotted.key=value, got {item!r}")
        out[key.strip()] = parse_value(value.strip())
    return out


def cli_overrides(args: Any) -> dict[str, Any]:
    """The ``--set``, ``--duration`` and ``--seed`` options of ``args`` as dotted overrides."""
    out = parse_sets(args.set, getattr(args, "scenario", "--set"))
    if getattr(args, "duration", None) is not None:
        out["duration"] = args.duration
    if getattr(args, "seed", None) is not None:
        out["seed"] = args.seed
    return out
