"""A leaderboard file: controllers × safety filters × scenarios × plants × seeds.

A leaderboard file (``BENCH.toml``) names what to hold against each other::

    controllers = ["cosic2013", "orca"]     # registered names, or tables (below)
    safety = ["none", "cbf"]                # "none" or registered filters, or tables
    scenarios = ["../scenarios"]            # files or folders, relative to this file
    plants = ["mujoco"]                     # default ["mujoco"]
    seeds = 2                               # a count (0..N-1) or a list; default 1

    [set]                                   # optional: --set overrides for every run
    "noise.position_std" = 0.005

A controller or filter may be a table instead of a name: ``{name = "cosic2013",
label = "cosic2013 (scale)", set = {"control.cosic2013.saturation" = "scale"},
optional = true}`` (``label`` names the configuration in the outputs; ``set``
holds dotted scenario keys for its runs only; an ``optional`` entry whose name
is not registered is left out and listed as such, e.g. a plug-in that may not
be installed). A *configuration* is one controller with one filter; every
configuration runs every scenario on every plant with every seed. The
board's controller and filter replace a scenario's own ``[control]
controller`` and ``[safety] filter``; its other settings (a scenario's gains,
noise, ``[expect]``) stay.

:func:`load_leaderboard` reads and validates it; :mod:`formation_mj.tools.leaderboard`
runs it.
"""

from __future__ import annotations

import hashlib
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from formation_mj.scenario import ScenarioError, library, parse_scenario, registry
from formation_mj.scenario.params import NO_FILTER
from formation_mj.scenario.schema import parse_toml, read_text_file
from formation_mj.scenario.validation import type_name
from formation_mj.tools.sweep_spec import RESERVED_KEYS, flatten_table, plants_and_seeds, run_key

#: Top-level keys of a leaderboard file.
BOARD_KEYS: tuple[str, ...] = ("controllers", "safety", "scenarios", "plants", "seeds", "set")
#: Keys of a controller or filter table.
ENTRY_KEYS: tuple[str, ...] = ("name", "label", "set", "optional")
#: Scenario keys the board sets itself (not in [set] or an entry's set).
BOARD_SET_KEYS: tuple[str, ...] = (*RESERVED_KEYS, "control.controller", "safety.filter")
#: Most runs a board may have (a typo such as ``seeds = 100000`` is refused up front).
MAX_RUNS = 100_000


# --------------------------------------------------------------------------
# The file.


@dataclass(frozen=True)
class Entry:
    """A controller or safety filter of the board: registered name, label, own overrides."""

    name: str
    label: str
    overrides: tuple[tuple[str, Any], ...] = ()


@dataclass(frozen=True)
class Config:
    """One controller with one safety filter (index: position in the board)."""

    index: int
    controller: Entry
    safety: Entry

    @property
    def label(self) -> str:
        if self.safety.name == NO_FILTER:
            return self.controller.label
        return f"{self.controller.label} + {self.safety.label}"

    @property
    def overrides(self) -> tuple[tuple[str, Any], ...]:
        return (("control.controller", self.controller.name),
                ("safety.filter", self.safety.name),
                *self.controller.overrides, *self.safety.overrides)


@dataclass(frozen=True)
class BoardScenario:
    """A scenario file of the board: its stem, path, text and the text's hash."""

    name: str
    path: Path
    text: str
    sha256: str


@dataclass(frozen=True)
class BoardRun:
    """One run: configuration × scenario × plant × seed (see :class:`Leaderboard.runs`)."""

    run_id: str
    key: str
    config: int
    scenario: int
    plant: str
    seed: int
    overrides: tuple[tuple[str, Any], ...]


@dataclass(frozen=True)
class Leaderboard:
    """A validated leaderboard file (build with :func:`load_leaderboard`)."""

    source: str
    configs: tuple[Config, ...]
    scenarios: tuple[BoardScenario, ...]
    plants: tuple[str, ...]
    seeds: tuple[int, ...]
    fixed: tuple[tuple[str, Any], ...]
    left_out: tuple[tuple[str, str], ...] = ()
    #: (configuration index, scenario index, why) of the pairs that are not run: the
    #: scenario gives a perception the controller does not read.
    not_applicable: tuple[tuple[int, int, str], ...] = ()

    @property
    def inputs(self) -> tuple[Path, ...]:
        return (Path(self.source), *(s.path for s in self.scenarios))

    def runs(self) -> list[BoardRun]:
        """Every run, sorted by id (configuration, scenario, plant, seed)."""
        wc = len(str(max(len(self.configs) - 1, 0)))
        ws = len(str(max(self.seeds)))
        out = []
        skip = {(c, s) for c, s, _ in self.not_applicable}
        for c in self.configs:
            for si, sc in enumerate(self.scenarios):
                if (c.index, si) in skip:
                    continue
                for plant in self.plants:
                    for seed in self.seeds:
                        ov = (*self.fixed, *c.overrides, ("seed", seed))
                        out.append(BoardRun(f"c{c.index:0{wc}d}-{sc.name}-{plant}-s{seed:0{ws}d}",
                                            run_key(sc.sha256, plant, ov), c.index, si, plant,
                                            seed, ov))
        return sorted(out, key=lambda r: r.run_id)

    def to_json(self) -> dict[str, Any]:
        return {
            "leaderboard": self.source,
            "configs": [{"config": c.index, "label": c.label, "controller": c.controller.name,
                         "safety": c.safety.name, "overrides": dict(c.overrides[2:])}
                        for c in self.configs],
            "left_out": [{"entry": e, "why": why} for e, why in self.left_out],
            "not_applicable": [{"config": c, "scenario": self.scenarios[si].name, "why": why}
                               for c, si, why in self.not_applicable],
            "scenarios": [{"name": s.name, "file": str(s.path), "sha256": s.sha256}
                          for s in self.scenarios],
            "plants": list(self.plants), "seeds": list(self.seeds), "set": dict(self.fixed),
            "runs": [{"run_id": r.run_id, "run_key": r.key, "config": r.config,
                      "scenario": self.scenarios[r.scenario].name, "plant": r.plant,
                      "seed": r.seed} for r in self.runs()],
        }


def _overrides(src: str, where: str, raw: Any) -> tuple[tuple[str, Any], ...]:
    """A ``set`` table as (dotted key, value) pairs, the board's own keys refused."""
    if not isinstance(raw, dict):
        raise ScenarioError(src, where, f"expected a table of dotted scenario keys, got "
                            f"{type_name(raw)} {raw!r}")
    pairs = flatten_table(raw)
    for key, value in pairs:
        if key in BOARD_SET_KEYS:
            raise ScenarioError(src, f"{where}.{key}", "set by the leaderboard itself "
                                "(controllers, safety, plants, seeds), not here")
        if isinstance(value, float) and not math.isfinite(value):
            raise ScenarioError(src, f"{where}.{key}", f"must be finite, got {value!r}")
    return tuple(pairs)


def _entries(src: str, raw: dict[str, Any], key: str, kind: str,
             left_out: list[tuple[str, str]]) -> list[Entry]:
    """The controllers (or filters) of the board, each checked against its registry."""
    items = raw.get(key)
    if items is None:
        if kind == registry.SAFETY:
            return [Entry(NO_FILTER, NO_FILTER)]
        raise ScenarioError(src, key, "required key is missing")
    if not isinstance(items, list) or not items:
        raise ScenarioError(src, key, f"expected a non-empty array of names or tables, got "
                            f"{type_name(items)} {items!r}")
    known = registry.names(kind)
    out: list[Entry] = []
    for i, item in enumerate(items):
        where = f"{key}[{i + 1}]"
        if isinstance(item, str):
            item = {"name": item}
        if not isinstance(item, dict):
            raise ScenarioError(src, where, f"expected a name or a table, got "
                                f"{type_name(item)} {item!r}")
        for k in item:
            if k not in ENTRY_KEYS:
                raise ScenarioError(src, f"{where}.{k}", f"unknown key (known keys here: "
                                    f"{', '.join(ENTRY_KEYS)})")
        name = item.get("name")
        if not isinstance(name, str) or not name:
            raise ScenarioError(src, f"{where}.name", f"expected a registered name, got "
                                f"{type_name(name)} {name!r}")
        optional = item.get("optional", False)
        if not isinstance(optional, bool):
            raise ScenarioError(src, f"{where}.optional", f"expected true or false, got "
                                f"{type_name(optional)} {optional!r}")
        if not (name in known or (kind == registry.SAFETY and name == NO_FILTER)):
            if optional:
                left_out.append((f"{key} {name}", "not registered here (see "
                                 "`formation-mj controllers`)"))
                continue
            extra = " or none" if kind == registry.SAFETY else ""
            raise ScenarioError(src, where, f"unknown {kind} {name!r} (registered: "
                                f"{', '.join(known)}{extra}; see `formation-mj controllers`)")
        label = item.get("label", name)
        if not isinstance(label, str) or not label.strip():
            raise ScenarioError(src, f"{where}.label", f"expected a non-empty string, got "
                                f"{type_name(label)} {label!r}")
        out.append(Entry(name, label.strip(), _overrides(src, f"{where}.set",
                                                          item.get("set", {}))))
    if not out:
        raise ScenarioError(src, key, "every entry is optional and none is registered")
    return out


def _scenario_files(src: str, raw: dict[str, Any]) -> list[BoardScenario]:
    items = raw.get("scenarios")
    if items is None:
        raise ScenarioError(src, "scenarios", "required key is missing")
    if not isinstance(items, list) or not items or not all(isinstance(x, str) for x in items):
        raise ScenarioError(src, "scenarios", f"expected a non-empty array of files or "
                            f"folders, got {type_name(items)} {items!r}")
    base = Path(src).parent
    files: list[Path] = []
    for i, item in enumerate(items):
        where = f"scenarios[{i + 1}]"
        p = Path(os.path.normpath(base / item))
        if not p.exists() and len(Path(item).parts) == 1:
            named = library.resolve(item)  # a library scenario by name
            p = named if named.exists() else p
        if p.is_dir():
            found = sorted(p.glob("*.toml"))
            if not found:
                raise ScenarioError(src, where, f"{p}: no *.toml scenario in this folder")
            files.extend(found)
        elif p.exists():
            files.append(p)
        else:
            raise ScenarioError(src, where, f"{p}: no such file or folder")
    out: list[BoardScenario] = []
    seen: dict[str, Path] = {}
    for f in files:
        if f.stem in seen:
            if seen[f.stem].resolve() == f.resolve():
                continue
            raise ScenarioError(src, "scenarios", f"two scenario files named {f.name}: "
                                f"{seen[f.stem]} and {f} (the stem names the runs)")
        seen[f.stem] = f
        try:
            text = read_text_file(f)
        except ScenarioError as exc:
            raise ScenarioError(src, "scenarios", f"{f}: {exc.problem}") from None
        out.append(BoardScenario(f.stem, f, text, hashlib.sha256(text.encode()).hexdigest()))
    return out


def load_leaderboard(path: str | Path) -> Leaderboard:
    """Read and validate a leaderboard file (see the module docstring).

    Every check that needs no simulation is done here: the file's keys and
    types, every controller and filter against the registries, every
    scenario file, and every configuration with every scenario on every
    plant (the scenario must accept the overrides).

    Raises
    ------
    ScenarioError
        Naming the leaderboard file (or a scenario file), the key and the problem.
    """
    p = Path(path)
    src = str(p)
    raw = parse_toml(read_text_file(p), src)
    for k in raw:
        if k not in BOARD_KEYS:
            raise ScenarioError(src, k, f"unknown key (known keys: {', '.join(BOARD_KEYS)})")
    left_out: list[tuple[str, str]] = []
    controllers = _entries(src, raw, "controllers", registry.CONTROLLER, left_out)
    filters = _entries(src, raw, "safety", registry.SAFETY, left_out)
    scenarios = _scenario_files(src, raw)
    plants, seeds = plants_and_seeds(src, raw)
    fixed = _overrides(src, "set", raw.get("set", {}))
    configs = tuple(Config(i, c, f) for i, (c, f) in
                    enumerate((c, f) for c in controllers for f in filters))
    n_runs = len(configs) * len(scenarios) * len(plants) * len(seeds)
    if n_runs > MAX_RUNS:
        raise ScenarioError(src, "seeds", f"the board would make {n_runs} runs (at most "
                            f"{MAX_RUNS})")
    board = Leaderboard(src, configs, tuple(scenarios), plants, seeds, fixed,
                        tuple(left_out))
    _check(board, controllers, filters)
    return replace(board, not_applicable=_not_applicable(board))


def _not_applicable(board: Leaderboard) -> tuple[tuple[int, int, str], ...]:
    """The (configuration, scenario) pairs whose scenario gives a perception the
    configuration's controller does not read (``[sensing]``): not run, listed."""
    import tomllib

    out = []
    for c in board.configs:
        cls = registry.load(c.controller.name)
        for si, sc in enumerate(board.scenarios):
            parsed = parse_scenario(tomllib.loads(sc.text), str(sc.path), plant=board.plants[0],
                                    overrides={**dict(board.fixed), **dict(c.overrides)})
            missing = registry.missing_perception(parsed, cls)
            if missing is not None:
                out.append((c.index, si, f"{missing[0]}: {missing[1]}"))
    return tuple(out)


def _check(board: Leaderboard, controllers: Sequence[Entry], filters: Sequence[Entry]) -> None:
    """Every scenario takes [set], every entry's overrides and every configuration."""
    import tomllib

    src = board.source
    fixed = dict(board.fixed)

    def parse(sc: BoardScenario, plant: str, ov: Mapping[str, Any]) -> None:
        parse_scenario(tomllib.loads(sc.text), str(sc.path), plant=plant, overrides=dict(ov))

    for sc in board.scenarios:
        try:
            parse(sc, board.plants[0], {})
        except ScenarioError as exc:
            raise ScenarioError(src, "scenarios", str(exc)) from None
        for plant in board.plants:
            try:
                parse(sc, plant, fixed)
            except ScenarioError as exc:
                raise ScenarioError(src, f"set.{exc.key}" if exc.key in fixed else "set",
                                    f"rejected by {sc.path} ({exc.problem})") from None
        for key, entries in (("controllers", controllers), ("safety", filters)):
            setting = "control.controller" if key == "controllers" else "safety.filter"
            for i, e in enumerate(entries):
                try:
                    parse(sc, board.plants[0], {**fixed, setting: e.name, **dict(e.overrides)})
                except ScenarioError as exc:
                    raise ScenarioError(src, f"{key}[{i + 1}]", f"{e.label}: rejected by "
                                        f"{sc.path} ({exc.key}: {exc.problem})") from None
        for c in board.configs:
            try:
                parse(sc, board.plants[0], {**fixed, **dict(c.overrides)})
            except ScenarioError as exc:
                raise ScenarioError(src, "controllers", f"configuration {c.label!r}: "
                                    f"rejected by {sc.path} ({exc.key}: {exc.problem})"
                                    ) from None
