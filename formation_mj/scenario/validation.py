"""Value checkers shared by the scenario schema and the ``[expect]`` table.

Each checker takes ``(value, key path)`` and returns the cleaned value or
raises :class:`Invalid` naming the key path and the problem; the scenario
loader turns that into a :class:`formation_mj.scenario.ScenarioError` with
the file name.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any


class Invalid(ValueError):
    """An invalid value: the key path and what is wrong."""

    def __init__(self, key: str, problem: str) -> None:
        super().__init__(f"{key}: {problem}")
        self.key = key
        self.problem = problem


Checker = Callable[[Any, str], Any]


def type_name(v: Any) -> str:
    return {bool: "boolean", int: "integer", float: "float", str: "string",
            list: "array", dict: "table"}.get(type(v), type(v).__name__)


def number(v: Any, key: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise Invalid(key, f"expected a number, got {type_name(v)} {v!r}")
    x = float(v)
    if not math.isfinite(x):
        raise Invalid(key, f"must be finite, got {v!r}")
    return x


def positive(v: Any, key: str) -> float:
    x = number(v, key)
    if x <= 0.0:
        raise Invalid(key, f"must be > 0, got {v!r}")
    return x


def nonneg(v: Any, key: str) -> float:
    x = number(v, key)
    if x < 0.0:
        raise Invalid(key, f"must be >= 0, got {v!r}")
    return x


def fraction(v: Any, key: str) -> float:
    x = number(v, key)
    if not 0.0 <= x <= 1.0:
        raise Invalid(key, f"must be in [0, 1], got {v!r}")
    return x


def integer(v: Any, key: str) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise Invalid(key, f"expected an integer, got {type_name(v)} {v!r}")
    if v < 0:
        raise Invalid(key, f"must be >= 0, got {v!r}")
    return int(v)


def boolean(v: Any, key: str) -> bool:
    if not isinstance(v, bool):
        raise Invalid(key, f"expected true or false, got {type_name(v)} {v!r}")
    return v


def string(v: Any, key: str) -> str:
    if not isinstance(v, str):
        raise Invalid(key, f"expected a string, got {type_name(v)} {v!r}")
    return v


def name(v: Any, key: str) -> str:
    s = string(v, key)
    if not s or not all(c.isalnum() or c in "_-" for c in s):
        raise Invalid(key, f"must be a non-empty name of letters, digits, '_' or '-', got {v!r}")
    return s


def choice(options: Sequence[str]) -> Checker:
    def check(v: Any, key: str) -> str:
        s = string(v, key)
        if s not in options:
            raise Invalid(key, f"must be one of {', '.join(map(repr, options))}, got {v!r}")
        return s

    return check


def vector(n: int) -> Checker:
    def check(v: Any, key: str) -> tuple[float, ...]:
        if not isinstance(v, list):
            raise Invalid(key, f"expected an array of {n} numbers, got {type_name(v)} {v!r}")
        if len(v) != n:
            raise Invalid(key, f"expected {n} numbers, got {len(v)}")
        return tuple(number(x, f"{key}[{i}]") for i, x in enumerate(v))

    return check


def vector_list(v: Any, key: str) -> tuple[tuple[float, float], ...]:
    if not isinstance(v, list):
        raise Invalid(key, f"expected an array of [x, y] points, got {type_name(v)}")
    return tuple(vector(2)(p, f"{key}[{i}]") for i, p in enumerate(v))


vec2 = vector(2)
pose = vector(3)


def at_most(check: Checker, high: float, unit: str = "") -> Checker:
    """``check``, then the value may not exceed ``high`` (a plausibility bound)."""

    def bounded(v: Any, key: str) -> Any:
        x = check(v, key)
        if x > high:
            raise Invalid(key, f"must be <= {high:g}{unit}, got {v!r}")
        return x

    return bounded


def at_least(check: Checker, low: float, unit: str = "") -> Checker:
    """``check``, then the value may not be below ``low`` (a plausibility bound)."""

    def bounded(v: Any, key: str) -> Any:
        x = check(v, key)
        if x < low:
            raise Invalid(key, f"must be >= {low:g}{unit}, got {v!r}")
        return x

    return bounded


def in_world(extent: float, n: int) -> Checker:
    """A point (the first two of ``n`` numbers) with |x|, |y| <= ``extent`` [m]."""
    vec = vector(n)

    def check(v: Any, key: str) -> tuple[float, ...]:
        out = vec(v, key)
        for i in range(2):
            if abs(out[i]) > extent:
                raise Invalid(f"{key}[{i}]", f"must be within +-{extent:g} m (the world's "
                              f"extent), got {out[i]!r}")
        return out

    return check


def points_in_world(extent: float) -> Checker:
    """An array of [x, y] points, each within ``extent`` [m]."""
    one = in_world(extent, 2)

    def check(v: Any, key: str) -> tuple[tuple[float, float], ...]:
        if not isinstance(v, list):
            raise Invalid(key, f"expected an array of [x, y] points, got {type_name(v)}")
        return tuple(one(p, f"{key}[{i}]") for i, p in enumerate(v))

    return check


def short_name(limit: int) -> Checker:
    """:func:`name`, at most ``limit`` characters."""

    def check(v: Any, key: str) -> str:
        s = name(v, key)
        if len(s) > limit:
            raise Invalid(key, f"must be at most {limit} characters, got {len(s)}")
        return s

    return check


def table(raw: Any, key: str, schema: Mapping[str, Checker],
           required: Sequence[str] = ()) -> dict[str, Any]:
    """Check one TOML table against ``schema``; unknown keys are errors."""
    if not isinstance(raw, dict):
        raise Invalid(key, f"expected a table, got {type_name(raw)}")
    prefix = f"{key}." if key else ""
    for k in raw:
        if k not in schema:
            known = ", ".join(sorted(schema))
            raise Invalid(f"{prefix}{k}", f"unknown key (known keys here: {known})")
    for k in required:
        if k not in raw:
            raise Invalid(f"{prefix}{k}", "required key is missing")
    return {k: schema[k](v, f"{prefix}{k}") for k, v in raw.items()}
