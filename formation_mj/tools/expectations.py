"""Evaluate a scenario's ``[expect]`` limits on its metrics, and the report.

The table's schema and resolution rules are :mod:`formation_mj.scenario.expect`.
:func:`evaluate` turns resolved limits and a ``metrics.json`` dictionary
(:func:`formation_mj.metrics.compute_metrics`) into :class:`Outcome` rows,
one per run-wide key, one per per-robot key for the robots sharing the
default (measured = the worst of them, named), and one per robot override.
A row ``completed`` (no physics failure) is always first.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from formation_mj.scenario.expect import KeySpec, Limit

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
    if spec.metric is not None:
        return r.get(spec.metric), []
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
    robots = tuple(metrics["robots"])
    done = bool(metrics.get("completed", True))
    out = [Outcome("completed", "completed", None, "no physics failure",
                   None, "yes" if done else "FAILED", done,
                   note="" if done else str(metrics.get("failure")))]
    for lim in limits:
        spec = lim.spec
        cmp = "<=" if spec.kind == "max" else ">="
        limit_text = f"{cmp} {_fmt(lim.value, spec.unit)}"
        ran = metrics.get("controller")
        safety = metrics.get("safety") or {}
        used = ran if spec.owner_kind == "controller" else safety.get("filter")
        if spec.controller is not None and ran is not None and spec.controller != used:
            what = (f"{spec.owner_kind} {used}" if used is not None
                    else f"no {spec.owner_kind}")
            out.append(Outcome(lim.label, lim.key, lim.value, limit_text, None,
                               f"n/a ({used or 'none'})", True,
                               note=f"declared by {spec.owner_kind} {spec.controller}; "
                                    f"the run used {what}"))
            continue
        if spec.owner_kind == "sensing" and all(
                metrics["robots"][r].get(spec.metric) is None for r in robots):
            out.append(Outcome(lim.label, lim.key, lim.value, limit_text, None, "n/a", True,
                               note="the run's sensing layer does not measure it"))
            continue
        if lim.key == "max_safety_infeasible_steps":
            n = metrics.get("safety_infeasible_steps")
            if not safety:
                out.append(Outcome(lim.label, lim.key, lim.value, limit_text, None,
                                   "n/a (none)", True, note="the run used no safety filter"))
                continue
            ok = n is not None and n <= lim.value
            out.append(Outcome(lim.label, lim.key, lim.value, limit_text, n,
                               "not reported" if n is None else str(n), ok,
                               note=f"safety filter {safety.get('label', safety.get('filter'))}"))
            continue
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
