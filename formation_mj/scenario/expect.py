"""Declarative expectations: a scenario's ``[expect]`` table, evaluated on its metrics.

Shape of the table (every key optional; docs/ci-assertions.md has the full
reference)::

    [expect]
    plants = ["mujoco", "kinematic"]   # plants to check on (default: both)
    reach_goal_within_s = 42.0         # run-wide
    convoy_switches_min = 1            # run-wide
    max_robot_robot_contacts = 0       # per robot: default for every robot
    max_penetration_m = 0.005          # per robot
    ...

    [expect.follower1]                 # per robot: this robot's own limits
    max_rms_tracking_error_m = 0.15

    [expect.kinematic]                 # per plant: overrides on that plant
    reach_goal_within_s = 40.0
    [expect.kinematic.follower1]       # per plant and robot
    max_rms_tracking_error_m = 0.1

Resolution for robot R on plant P, key k (most specific first):
``[expect.P.R]``, ``[expect.R]``, ``[expect.P]``, ``[expect]``. That is the
plant table is deep-merged over ``[expect]``, then a robot's table overrides
the run-wide default for that robot. Run-wide keys (``reach_goal_within_s``,
``convoy_switches_min``) may not appear in robot tables; a per-robot key
given at the top (or plant) level is the limit of every robot it applies to
that has no value of its own.

:func:`formation_mj.tools.expectations.evaluate` turns resolved limits and
a ``metrics.json`` dictionary into report rows; this module is the schema
only, so the scenario parser can use it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from formation_mj.scenario import registry
from formation_mj.scenario.validation import Invalid, fraction, nonneg, number, positive, type_name

DEFAULT_PLANTS: tuple[str, ...] = ("mujoco", "kinematic")


#: An invalid ``[expect]`` table: ``.key`` path and ``.problem`` (the shared
#: :class:`formation_mj.scenario.validation.Invalid`, so the scenario loader reports it
#: like any other key).
ExpectationError = Invalid


# --------------------------------------------------------------------------
# The keys.


@dataclass(frozen=True)
class KeySpec:
    """One expectation key.

    Attributes
    ----------
    name : the TOML key.
    kind : ``"max"`` (measured <= limit passes) or ``"min"`` (measured >= limit).
    unit : ``"s"``, ``"m"``, ``"rad/s"``, ``"count"`` or ``"fraction"``.
    per_robot : allowed in robot tables, and a top-level value is every
        robot's default; False for run-wide keys.
    followers_only : the leader has no such value (formation error, VAC).
    check : value checker (value, key path) -> cleaned value.
    meaning : one line for messages and docs.
    metric : for a key a controller declares: the per-robot ``metrics.json``
        key it limits; None for the testbed's own keys.
    controller : the controller (or safety filter) that declares it (None: the
        testbed's own).
    owner_kind : ``"controller"`` or ``"safety filter"``: what ``controller`` names;
        ``"sensing"`` for the sensing layer's keys (not applicable to a run
        without the part of the layer that measures them).
    """

    name: str
    kind: str
    unit: str
    per_robot: bool
    followers_only: bool
    check: Callable[[Any, str], float | int]
    meaning: str
    metric: str | None = None
    controller: str | None = None
    owner_kind: str = "controller"


def _count(v: Any, key: str) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise ExpectationError(key, f"expected an integer, got {type_name(v)} {v!r}")
    if v < 0:
        raise ExpectationError(key, f"must be >= 0, got {v!r}")
    return int(v)


_SPECS: tuple[KeySpec, ...] = (
    KeySpec("reach_goal_within_s", "max", "s", False, False, positive,
            "the formation is at the goal (metrics goal_time_s) by this time"),
    KeySpec("convoy_switches_min", "min", "count", False, False, _count,
            "at least this many switches from formation to convoy"),
    KeySpec("max_robot_robot_contacts", "max", "count", True, False, _count,
            "robot-robot contact events the robot takes part in"),
    KeySpec("max_robot_obstacle_contacts", "max", "count", True, False, _count,
            "robot-obstacle contact events of the robot"),
    KeySpec("max_penetration_m", "max", "m", True, False, nonneg,
            "deepest contact (robot or obstacle) of the robot"),
    KeySpec("min_obstacle_clearance_m", "min", "m", True, False, number,
            "smallest footprint-to-obstacle gap of the robot"),
    KeySpec("min_robot_gap_m", "min", "m", True, False, number,
            "smallest footprint gap between the robot and any other"),
    KeySpec("max_rms_tracking_error_m", "max", "m", True, False, nonneg,
            "RMS of |e_z| against the robot's reference"),
    KeySpec("max_rms_formation_error_m", "max", "m", True, True, nonneg,
            "RMS distance to the formation-shape slot while the formation is held"),
    KeySpec("max_saturation_fraction", "max", "fraction", True, False, fraction,
            "fraction of control steps with a saturated wheel command"),
    KeySpec("max_safety_infeasible_steps", "max", "count", False, False, _count,
            "control steps on which the safety filter could not keep every constraint "
            "(not applicable without a filter)"),
    KeySpec("max_pose_error_m", "max", "m", True, False, nonneg,
            "largest distance from the pose the controllers saw (estimate or fix) to the "
            "truth (not applicable when they see the truth)", metric="max_pose_error_m",
            owner_kind="sensing"),
    KeySpec("max_state_age_s", "max", "s", True, False, nonneg,
            "largest age of the robot's state as the others held it (not applicable "
            "without the radio)", metric="max_state_age_s", owner_kind="sensing"),
)


def key_specs() -> dict[str, KeySpec]:
    """The testbed's own expectation keys by name, in documentation order."""
    return {s.name: s for s in _SPECS}


def controller_specs(installed: bool = True) -> dict[str, KeySpec]:
    """The expectation keys registered controllers declare (their ``metrics``), by name.

    Each limits a per-robot metric of ``metrics.json``; a run of another
    controller has no such value and reports the row as not applicable.
    """
    out: dict[str, KeySpec] = {}
    for key, (kind, ctrl, m) in registry.expectation_metrics(installed).items():
        check = nonneg if m.expect_kind == "min" or m.unit in ("m", "rad/s", "s") else number
        if m.unit == "fraction":
            check = fraction
        elif m.unit == "count":
            check = _count
        out[key] = KeySpec(key, m.expect_kind, m.unit, True, m.followers_only, check,
                           f"{m.meaning} ({kind} {ctrl})", m.name, ctrl, kind)
    return out


# --------------------------------------------------------------------------
# Parsed, immutable expectations.

Values = tuple[tuple[str, float | int], ...]
"""Key/value pairs of one table, in file order."""


@dataclass(frozen=True)
class Layer:
    """One level of ``[expect]``: run-wide/default values and robot tables."""

    values: Values = ()
    robots: tuple[tuple[str, Values], ...] = ()


@dataclass(frozen=True)
class Limit:
    """One resolved limit.

    Attributes
    ----------
    key : expectation key.
    value : the limit (unit of the key).
    robot : the robot of an override, or None for a run-wide key or the
        default of the per-robot key.
    robots : robots the limit applies to (empty for run-wide keys).
    spec : the key's definition.
    """

    key: str
    value: float | int
    robot: str | None
    robots: tuple[str, ...]
    spec: KeySpec

    @property
    def label(self) -> str:
        """``key`` or ``robot.key``."""
        return self.key if self.robot is None else f"{self.robot}.{self.key}"


@dataclass(frozen=True)
class Expectations:
    """A parsed ``[expect]`` table.

    Attributes
    ----------
    plants : plants the scenario is checked on.
    base : ``[expect]`` without the plant tables.
    by_plant : ``[expect.<plant>]`` layers.
    robot_names : robots of the scenario, leader first.
    specs : every key it may use: the testbed's, then those of controllers it uses.
    """

    plants: tuple[str, ...]
    base: Layer
    by_plant: tuple[tuple[str, Layer], ...] = ()
    robot_names: tuple[str, ...] = ("leader",)
    specs: tuple[KeySpec, ...] = _SPECS

    def limits(self, plant: str) -> list[Limit]:
        """Resolved limits on ``plant``, run-wide keys first, then per robot.

        Parameters
        ----------
        plant : ``"mujoco"`` or ``"kinematic"``.
        """
        overlay = dict(self.by_plant).get(plant, Layer())
        top = {**dict(self.base.values), **dict(overlay.values)}
        robot_tables: dict[str, dict[str, float | int]] = {}
        for layer in (self.base, overlay):
            for name, vals in layer.robots:
                robot_tables.setdefault(name, {}).update(dict(vals))
        followers = self.robot_names[1:]
        out: list[Limit] = []
        for spec in self.specs:
            applies = followers if spec.followers_only else self.robot_names
            if not spec.per_robot:
                if spec.name in top:
                    out.append(Limit(spec.name, top[spec.name], None, (), spec))
                continue
            if spec.name in top:
                shared = tuple(r for r in applies if spec.name not in robot_tables.get(r, {}))
                if shared:
                    out.append(Limit(spec.name, top[spec.name], None, shared, spec))
            for r in applies:
                if spec.name in robot_tables.get(r, {}):
                    out.append(Limit(spec.name, robot_tables[r][spec.name], r, (r,), spec))
        return out


def parse_expect(raw: Any, robot_names: Sequence[str],
                 plants: Sequence[str] = DEFAULT_PLANTS, key: str = "expect") -> Expectations:
    """Validate a raw ``[expect]`` table.

    Parameters
    ----------
    raw : the TOML value of ``expect``.
    robot_names : robots of the scenario, leader first.
    plants : the plant names a plant table may use.
    key : key path of the table, for messages.

    Keys that a registered controller declares (its ``metrics``) are
    accepted besides the testbed's own.

    Raises
    ------
    ExpectationError
        Naming the key path (``expect.kinematic.follower9``) for an unknown
        key or robot, a wrong type or value, a run-wide key in a robot table,
        a follower-only key for the leader, or a robot named like a plant.
    """
    robots = tuple(robot_names)
    for r in robots:
        if r in plants or r in key_specs() or r == "plants":
            raise ExpectationError(f"{key}.{r}", f"robot name {r!r} is also an [expect] "
                                   f"key or plant name; rename the robot")
    if not isinstance(raw, dict):
        raise ExpectationError(key, f"expected a table, got {type_name(raw)}")
    chosen = tuple(plants)
    if "plants" in raw:
        v = raw["plants"]
        if not isinstance(v, list) or not v:
            raise ExpectationError(f"{key}.plants", f"expected a non-empty array of plant "
                                   f"names, got {type_name(v)} {v!r}")
        for i, p in enumerate(v):
            if p not in plants:
                raise ExpectationError(f"{key}.plants[{i + 1}]", f"must be one of "
                                       f"{', '.join(map(repr, plants))}, got {p!r}")
        if len(set(v)) != len(v):
            raise ExpectationError(f"{key}.plants", f"duplicate plant in {v!r}")
        chosen = tuple(v)
    specs = _Specs()
    base = _layer({k: v for k, v in raw.items() if k != "plants"}, key, robots, plants, specs)
    by_plant = tuple((p, _layer(raw[p], f"{key}.{p}", robots, (), specs))
                     for p in plants if p in raw)
    return Expectations(chosen, base, by_plant, robots, specs.used())


class _Specs:
    """The keys of one parse: the testbed's, and controllers' when a key needs them."""

    def __init__(self) -> None:
        self._own = key_specs()
        self._builtin: dict[str, KeySpec] | None = None
        self._controllers: dict[str, KeySpec] | None = None
        self._used: dict[str, KeySpec] = {}

    def get(self, k: str) -> KeySpec | None:
        if k in self._own:
            return self._own[k]
        if self._builtin is None:  # the built-in controllers' and filters' keys, only now
            self._builtin = controller_specs(installed=False)
        spec = self._builtin.get(k)
        if spec is None:
            if self._controllers is None:  # every installed package's, only if needed
                self._controllers = controller_specs()
            spec = self._controllers.get(k)
        if spec is not None:
            self._used[k] = spec
        return spec

    def names(self, per_robot: bool = False) -> list[str]:
        own = [s.name for s in _SPECS if s.per_robot or not per_robot]
        if self._controllers is None:  # a message lists every key: read them all
            self._controllers = controller_specs()
        return own + sorted(self._controllers)

    def used(self) -> tuple[KeySpec, ...]:
        return (*_SPECS, *self._used.values())


def _layer(raw: Any, key: str, robots: tuple[str, ...], plants: Sequence[str],
           specs: _Specs) -> Layer:
    if not isinstance(raw, dict):
        raise ExpectationError(key, f"expected a table, got {type_name(raw)}")
    values: list[tuple[str, float | int]] = []
    tables: list[tuple[str, Values]] = []
    for k, v in raw.items():
        path = f"{key}.{k}"
        spec = specs.get(k) if k not in robots and k not in plants and k != "plants" else None
        if spec is not None:
            values.append((k, spec.check(v, path)))
        elif k in robots:
            tables.append((k, _robot_table(v, path, k, k == robots[0], specs)))
        elif k in plants:
            continue  # parsed by the caller
        elif k == "plants":
            raise ExpectationError(path, "plants may only be set in [expect] itself")
        else:
            known = ", ".join(specs.names())
            extra = f"; robots: {', '.join(robots)}"
            if plants:
                extra += f"; plants: {', '.join(plants)}"
            raise ExpectationError(path, f"unknown key (known keys here: {known}{extra})")
    return Layer(tuple(values), tuple(tables))


def _robot_table(raw: Any, key: str, robot: str, is_leader: bool, specs: _Specs) -> Values:
    if not isinstance(raw, dict):
        raise ExpectationError(key, f"expected a table of limits for robot {robot!r}, "
                               f"got {type_name(raw)} {raw!r}")
    out: list[tuple[str, float | int]] = []
    for k, v in raw.items():
        path = f"{key}.{k}"
        spec = specs.get(k)
        if spec is None:
            known = ", ".join(specs.names(per_robot=True))
            raise ExpectationError(path, f"unknown key (known keys here: {known})")
        if not spec.per_robot:
            raise ExpectationError(path, "is run-wide, not per robot; set it in [expect] "
                                   "or a plant table")
        if spec.followers_only and is_leader:
            raise ExpectationError(path, "applies to followers only (the leader has none)")
        out.append((k, spec.check(v, path)))
    return tuple(out)


