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

:func:`evaluate` turns resolved limits and a ``metrics.json`` dictionary
(:func:`formation_mj.metrics.compute_metrics`) into :class:`Outcome` rows,
one per run-wide key, one per per-robot key for the robots sharing the
default (measured = the worst of them, named), and one per robot override.
A row ``completed`` (no physics failure) is always first.

This module imports neither mujoco nor the simulator, so the scenario
parser can use it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from formation_mj.validation import Invalid, fraction, nonneg, number, positive, type_name

DEFAULT_PLANTS: tuple[str, ...] = ("mujoco", "kinematic")


#: An invalid ``[expect]`` table: ``.key`` path and ``.problem`` (the shared
#: :class:`formation_mj.validation.Invalid`, so the scenario loader reports it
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
    """

    name: str
    kind: str
    unit: str
    per_robot: bool
    followers_only: bool
    check: Callable[[Any, str], float | int]
    meaning: str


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
    KeySpec("min_vac_correction_rad_s", "min", "rad/s", True, True, nonneg,
            "the VAC's largest weighted wheel-speed correction, |k3 dw_VAC|"),
)

def key_specs() -> dict[str, KeySpec]:
    """The expectation keys by name, in documentation order."""
    return {s.name: s for s in _SPECS}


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
    """

    key: str
    value: float | int
    robot: str | None
    robots: tuple[str, ...]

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
    """

    plants: tuple[str, ...]
    base: Layer
    by_plant: tuple[tuple[str, Layer], ...] = ()
    robot_names: tuple[str, ...] = ("leader",)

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
        for spec in _SPECS:
            applies = followers if spec.followers_only else self.robot_names
            if not spec.per_robot:
                if spec.name in top:
                    out.append(Limit(spec.name, top[spec.name], None, ()))
                continue
            if spec.name in top:
                shared = tuple(r for r in applies if spec.name not in robot_tables.get(r, {}))
                if shared:
                    out.append(Limit(spec.name, top[spec.name], None, shared))
            for r in applies:
                if spec.name in robot_tables.get(r, {}):
                    out.append(Limit(spec.name, robot_tables[r][spec.name], r, (r,)))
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
    base = _layer({k: v for k, v in raw.items() if k != "plants"}, key, robots, plants)
    by_plant = tuple((p, _layer(raw[p], f"{key}.{p}", robots, ()))
                     for p in plants if p in raw)
    return Expectations(chosen, base, by_plant, robots)


def _layer(raw: Any, key: str, robots: tuple[str, ...], plants: Sequence[str]) -> Layer:
    if not isinstance(raw, dict):
        raise ExpectationError(key, f"expected a table, got {type_name(raw)}")
    specs = key_specs()
    values: list[tuple[str, float | int]] = []
    tables: list[tuple[str, Values]] = []
    for k, v in raw.items():
        path = f"{key}.{k}"
        if k in specs:
            values.append((k, specs[k].check(v, path)))
        elif k in robots:
            tables.append((k, _robot_table(v, path, k, k == robots[0])))
        elif k in plants:
            continue  # parsed by the caller
        elif k == "plants":
            raise ExpectationError(path, "plants may only be set in [expect] itself")
        else:
            known = ", ".join(specs)
            extra = f"; robots: {', '.join(robots)}"
            if plants:
                extra += f"; plants: {', '.join(plants)}"
            raise ExpectationError(path, f"unknown key (known keys here: {known}{extra})")
    return Layer(tuple(values), tuple(tables))


def _robot_table(raw: Any, key: str, robot: str, is_leader: bool) -> Values:
    if not isinstance(raw, dict):
        raise ExpectationError(key, f"expected a table of limits for robot {robot!r}, "
                               f"got {type_name(raw)} {raw!r}")
    specs = key_specs()
    out: list[tuple[str, float | int]] = []
    for k, v in raw.items():
        path = f"{key}.{k}"
        spec = specs.get(k)
        if spec is None:
            known = ", ".join(s.name for s in _SPECS if s.per_robot)
            raise ExpectationError(path, f"unknown key (known keys here: {known})")
        if not spec.per_robot:
            raise ExpectationError(path, "is run-wide, not per robot; set it in [expect] "
                                   "or a plant table")
        if spec.followers_only and is_leader:
            raise ExpectationError(path, "applies to followers only (the leader has none)")
        out.append((k, spec.check(v, path)))
    return tuple(out)


# --------------------------------------------------------------------------
# Evaluation.


@dataclass(frozen=True)
class Outcome:
    """One evaluated expectation (one row of the report).

    Attributes
    ----------
    label : ``key`` or ``robot.key`` (``completed`` for the implicit row).
    key : expectation key.
    limit : the limit, or None for ``completed``.
    limit_text, measured_text : formatted with units and comparison.
    measured : the measured value (None = not available, e.g. goal not reached).
    passed : whether it holds.
    worst : robot that gave the measured value, if any.
    events : the events behind a failure: contact events (metrics
        ``contacts``), geometric overlaps, or ``closest`` approaches, as dicts
        with ``a``, ``b``, ``t_start``, ``t_end``, ``max_penetration_m`` and
        ``kind``.
    note : extra explanation for the failure report.
    """

    label: str
    key: str
    limit: float | int | None
    limit_text: str
    measured: float | int | None
    measured_text: str
    passed: bool
    worst: str | None = None
    events: tuple[dict[str, Any], ...] = field(default=())
    note: str = ""


def _fmt(value: float | int | None, unit: str) -> str:
    if value is None:
        return "-"
    if unit == "count":
        return str(int(value))
    if unit == "fraction":
        return f"{100.0 * value:.1f} %"
    if unit == "s":
        return f"{value:.2f} s"
    if unit == "rad/s":
        return f"{value:.2f} rad/s"
    if unit == "m":
        return f"{value:.4f} m" if abs(value) < 10 else f"{value:.2f} m"
    return f"{value:g}"


def _is_robot_robot(ev: Mapping[str, Any], robots: Iterable[str]) -> bool:
    rs = set(robots)
    return ev["a"] in rs and ev["b"] in rs


def _involves(ev: Mapping[str, Any], robot: str) -> bool:
    return ev["a"] == robot or ev["b"] == robot


def _contact(ev: Mapping[str, Any]) -> dict[str, Any]:
    return {**ev, "kind": "overlap" if ev.get("geometric") else "contact"}


def _measure(spec: KeySpec, robot: str, metrics: Mapping[str, Any],
             robots: tuple[str, ...]) -> tuple[float | int | None, list[dict[str, Any]]]:
    """The measured value of a per-robot key for one robot, and its evidence events."""
    r = metrics["robots"][robot]
    contacts = [c for c in metrics.get("contacts", []) if _involves(c, robot)]
    overlaps = [c for c in metrics.get("geometric_overlaps", []) if _involves(c, robot)]
    name = spec.name
    if name == "max_robot_robot_contacts":
        evs = [_contact(c) for c in contacts if _is_robot_robot(c, robots)]
        return len(evs), evs
    if name == "max_robot_obstacle_contacts":
        evs = [_contact(c) for c in contacts if not _is_robot_robot(c, robots)]
        return len(evs), evs
    if name == "max_penetration_m":
        depth = max((c["max_penetration_m"] or 0.0 for c in contacts), default=0.0)
        return depth, [_contact(c) for c in contacts]
    if name == "min_obstacle_clearance_m":
        evs = [_contact(c) for c in overlaps if not _is_robot_robot(c, robots)]
        closest = r.get("closest_obstacle")
        if closest:
            evs.append({"kind": "closest", "a": robot, "b": closest["name"],
                        "t_start": closest["t_s"], "t_end": closest["t_s"],
                        "max_penetration_m": -closest["clearance_m"]})
        return r.get("min_obstacle_clearance_m"), evs
    if name == "min_robot_gap_m":
        evs = [_contact(c) for c in overlaps if _is_robot_robot(c, robots)]
        closest = r.get("closest_robot")
        if closest:
            evs.append({"kind": "closest", "a": robot, "b": closest["name"],
                        "t_start": closest["t_s"], "t_end": closest["t_s"],
                        "max_penetration_m": -closest["gap_m"]})
        return r.get("min_robot_gap_m"), evs
    if name == "max_rms_tracking_error_m":
        return r.get("rms_tracking_error_m"), []
    if name == "max_rms_formation_error_m":
        return r.get("rms_formation_error_m"), []
    if name == "max_saturation_fraction":
        return r.get("saturation_fraction"), []
    if name == "min_vac_correction_rad_s":
        return r.get("max_vac_correction_rad_s"), []
    raise KeyError(name)  # pragma: no cover - every per-robot key is handled above


def _holds(kind: str, measured: float | int | None, limit: float | int) -> bool:
    if measured is None:
        # None is "infinite" for a gap/clearance with nothing around (min holds),
        # "not available" otherwise (a max on a value that was never measured).
        return kind == "min"
    return measured <= limit if kind == "max" else measured >= limit


def _worst(kind: str, values: dict[str, float | int | None]) -> str:
    """Robot with the worst value: largest for a max, smallest (None = inf) for a min."""
    if kind == "max":
        return max(values, key=lambda r: -math.inf if values[r] is None else values[r])
    return min(values, key=lambda r: math.inf if values[r] is None else values[r])


def evaluate(limits: Sequence[Limit], metrics: Mapping[str, Any]) -> list[Outcome]:
    """Evaluate resolved limits on a ``metrics.json`` dictionary.

    Parameters
    ----------
    limits : from :meth:`Expectations.limits`.
    metrics : from :func:`formation_mj.metrics.compute_metrics` (or read back
        from ``metrics.json``).

    Returns
    -------
    list of Outcome
        ``completed`` first, then one row per limit in order.
    """
    specs = key_specs()
    robots = tuple(metrics["robots"])
    done = bool(metrics.get("completed", True))
    out = [Outcome("completed", "completed", None, "no physics failure",
                   None, "yes" if done else "FAILED", done,
                   note="" if done else str(metrics.get("failure")))]
    for lim in limits:
        spec = specs[lim.key]
        cmp = "<=" if spec.kind == "max" else ">="
        limit_text = f"{cmp} {_fmt(lim.value, spec.unit)}"
        if lim.key == "reach_goal_within_s":
            gt = metrics.get("goal_time_s")
            ok = gt is not None and gt <= lim.value
            out.append(Outcome(lim.label, lim.key, lim.value, limit_text, gt,
                               _fmt(gt, "s") if gt is not None else "not reached", ok,
                               note="" if gt is not None else
                               f"the formation did not reach the goal in "
                               f"{metrics.get('sim_time_s')} s simulated"))
            continue
        if lim.key == "convoy_switches_min":
            switches = metrics.get("mode_switches", [])
            n = sum(1 for s in switches if s.get("to") == "convoy")
            seen = ", ".join(f"{s['to']} at {s['t']:.2f} s" for s in switches) or "none"
            out.append(Outcome(lim.label, lim.key, lim.value, limit_text, n, str(n),
                               n >= lim.value, note=f"mode switches: {seen}"))
            continue
        values: dict[str, float | int | None] = {}
        evidence: dict[str, list[dict[str, Any]]] = {}
        for r in lim.robots:
            values[r], evidence[r] = _measure(spec, r, metrics, robots)
        worst = _worst(spec.kind, values)
        measured = values[worst]
        ok = all(_holds(spec.kind, values[r], lim.value) for r in lim.robots)
        text = _fmt(measured, spec.unit)
        if measured is None and spec.kind == "min":
            text = "none nearby"
        elif measured is None:
            text = "not measured"
        if len(lim.robots) > 1 and len(set(values.values())) > 1:
            text += f" ({worst})"
        events: list[dict[str, Any]] = []
        if not ok:
            seen_ev: set[tuple] = set()
            for r in lim.robots:
                if _holds(spec.kind, values[r], lim.value):
                    continue
                for ev in evidence[r]:
                    if spec.name == "max_penetration_m" and \
                            (ev["max_penetration_m"] or 0.0) <= lim.value:
                        continue
                    tag = (ev["kind"], ev["a"], ev["b"], ev["t_start"])
                    if tag not in seen_ev:
                        seen_ev.add(tag)
                        events.append(ev)
            events.sort(key=lambda e: (e["t_start"], e["a"], e["b"]))
        failing = [r for r in lim.robots if not _holds(spec.kind, values[r], lim.value)]
        note = f"fails for {', '.join(failing)}" if failing and len(lim.robots) > 1 else ""
        out.append(Outcome(lim.label, lim.key, lim.value, limit_text, measured, text, ok,
                           worst, tuple(events), note))
    return out


# --------------------------------------------------------------------------
# Reports.


def format_event(ev: Mapping[str, Any]) -> str:
    """One event line: time, pair, depth (and where, for contacts)."""
    t0, t1 = ev["t_start"], ev["t_end"]
    when = f"t = {t0:.3f} s" if t1 is None or abs(t1 - t0) < 5e-4 else \
        f"t = {t0:.3f}-{t1:.3f} s"
    pair = f"{ev['a']} - {ev['b']}"
    depth = ev["max_penetration_m"]
    if ev["kind"] == "closest":
        return f"{when}  {pair}  closest approach, gap {-depth * 1000:.1f} mm"
    what = "footprint overlap (geometric)" if ev["kind"] == "overlap" else "contact"
    where = ""
    if ev.get("point"):
        x, y = ev["point"][0], ev["point"][1]
        where = f" at ({x:.2f}, {y:.2f})"
    return f"{when}  {pair}  {what}, depth {depth * 1000:.2f} mm{where}"


def format_table(rows: Sequence[Sequence[str]], header: Sequence[str]) -> list[str]:
    """Plain fixed-width text table (no colours, stable in CI logs)."""
    widths = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h)
              for i, h in enumerate(header)]

    def line(cells: Sequence[str]) -> str:
        return "  ".join(c.ljust(w) for c, w in zip(cells, widths, strict=True)).rstrip()

    return [line(header), line(["-" * w for w in widths]), *(line(r) for r in rows)]


REPORT_HEADER: tuple[str, ...] = ("scenario", "plant", "expectation", "limit", "measured",
                                  "result")


def report_rows(scenario: str, plant: str, outcomes: Sequence[Outcome]) -> list[list[str]]:
    """Rows of the report table for one run."""
    return [[scenario, plant, o.label, o.limit_text, o.measured_text,
             "pass" if o.passed else "FAIL"] for o in outcomes]


def failure_lines(scenario: str, plant: str, outcomes: Sequence[Outcome],
                  max_events: int = 10) -> list[str]:
    """For each failed expectation: what failed and the events that caused it."""
    lines: list[str] = []
    for o in outcomes:
        if o.passed:
            continue
        lines.append(f"FAIL {scenario} [{plant}] {o.label}: limit {o.limit_text}, "
                     f"measured {o.measured_text}")
        if o.note:
            lines.append(f"    {o.note}")
        for ev in o.events[:max_events]:
            lines.append(f"    {format_event(ev)}")
        if len(o.events) > max_events:
            lines.append(f"    ... and {len(o.events) - max_events} more event(s)")
    return lines


def report(scenario: str, plant: str, outcomes: Sequence[Outcome]) -> str:
    """The table and, for each failure, its events: the text of a failure message."""
    lines = format_table(report_rows(scenario, plant, outcomes), REPORT_HEADER)
    fails = failure_lines(scenario, plant, outcomes)
    if fails:
        lines += ["", *fails]
    return "\n".join(lines)
