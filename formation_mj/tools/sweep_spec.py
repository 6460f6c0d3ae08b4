"""A sweep file: its schema, the runs it names and their content keys.

``scenario`` (relative to the sweep file), ``plants``, ``seeds`` and a
``[grid]`` of dotted scenario keys whose cartesian product is run once per
plant and seed, with the same ``[set]`` overrides for every run (see
:mod:`formation_mj.tools.sweep` and docs/sweeps.md). :func:`load_sweep`
checks everything that needs no simulation.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from formation_mj.scenario import PLANTS, ScenarioError, parse_scenario
from formation_mj.scenario.schema import parse_toml, read_text_file
from formation_mj.scenario.validation import type_name

#: Bumped when the meaning of a part file changes (it is part of the run key).
PART_FORMAT = 1
#: Top-level keys of a sweep file.
SWEEP_KEYS: tuple[str, ...] = ("scenario", "plants", "seeds", "set", "grid")
#: Scenario keys a sweep sets itself (``plants``, ``seeds``), not in [set]/[grid].
RESERVED_KEYS: tuple[str, ...] = ("seed", "plant")


# --------------------------------------------------------------------------
# The sweep file.


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep.

    Attributes
    ----------
    run_id : readable id, ``g<grid point>-<plant>-s<seed>`` zero-padded so
        that ids sort in grid, plant, seed order.
    key : content hash (hex) of the scenario text, plant, seed and
        overrides; names the run's part file.
    point : index of the grid point (cartesian product, first key slowest).
    plant : ``"mujoco"`` or ``"kinematic"``.
    seed : the run's ``seed``.
    params : the grid values of the point, in grid-key order.
    overrides : every override passed to the scenario ([set], grid, seed).
    """

    run_id: str
    key: str
    point: int
    plant: str
    seed: int
    params: tuple[tuple[str, Any], ...]
    overrides: tuple[tuple[str, Any], ...]


@dataclass(frozen=True)
class Sweep:
    """A validated sweep file (build with :func:`load_sweep`).

    Attributes
    ----------
    source : the sweep file, as given.
    scenario_path : the scenario file (resolved against the sweep file's folder).
    scenario_text : its TOML text (sent to the workers).
    scenario_sha256 : hash of that text.
    plants, seeds : as in the file (``seeds = N`` becomes ``0..N-1``).
    fixed : the ``[set]`` overrides, in file order.
    grid : (dotted key, values) in file order.
    """

    source: str
    scenario_path: Path
    scenario_text: str
    scenario_sha256: str
    plants: tuple[str, ...]
    seeds: tuple[int, ...]
    fixed: tuple[tuple[str, Any], ...]
    grid: tuple[tuple[str, tuple[Any, ...]], ...]

    @property
    def inputs(self) -> tuple[Path, ...]:
        """The files the sweep reads (an output folder may not contain them)."""
        return (Path(self.source), self.scenario_path)

    @property
    def grid_keys(self) -> tuple[str, ...]:
        return tuple(k for k, _ in self.grid)

    def points(self) -> list[tuple[tuple[str, Any], ...]]:
        """The grid points: cartesian product in key order (first key slowest)."""
        keys = self.grid_keys
        return [tuple(zip(keys, values, strict=True))
                for values in itertools.product(*(v for _, v in self.grid))]

    def runs(self) -> list[RunSpec]:
        """Every run, sorted by run id (grid point, then plant, then seed)."""
        points = self.points()
        wp = len(str(max(len(points) - 1, 0)))
        ws = len(str(max(self.seeds)))
        out = []
        for i, params in enumerate(points):
            for plant in self.plants:
                for seed in self.seeds:
                    ov = (*self.fixed, *params, ("seed", seed))
                    out.append(RunSpec(f"g{i:0{wp}d}-{plant}-s{seed:0{ws}d}",
                                       run_key(self.scenario_sha256, plant, ov), i, plant,
                                       seed, params, ov))
        return sorted(out, key=lambda r: r.run_id)

    def to_json(self) -> dict[str, Any]:
        """The resolved sweep (``sweep.json``)."""
        return {
            "sweep": self.source,
            "scenario": str(self.scenario_path),
            "scenario_sha256": self.scenario_sha256,
            "plants": list(self.plants),
            "seeds": list(self.seeds),
            "set": dict(self.fixed),
            "grid": {k: list(v) for k, v in self.grid},
            "runs": [{"run_id": r.run_id, "run_key": r.key, "grid_point": r.point,
                      "plant": r.plant, "seed": r.seed, "overrides": dict(r.overrides)}
                     for r in self.runs()],
        }


def run_key(scenario_sha256: str, plant: str, overrides: Sequence[tuple[str, Any]]) -> str:
    """Content hash of one run (hex, 20 characters).

    Two runs with the same key compute the same thing: the same scenario
    text on the same plant with the same overrides (seed included).
    """
    blob = json.dumps({"format": PART_FORMAT, "scenario": scenario_sha256, "plant": plant,
                       "overrides": sorted(([k, v] for k, v in overrides),
                                           key=lambda kv: kv[0])},
                      sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(blob.encode()).hexdigest()[:20]


def flatten_table(raw: Mapping[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    """``{"a": {"b": 1}}`` → ``[("a.b", 1)]``: bare TOML dotted keys nest tables."""
    out: list[tuple[str, Any]] = []
    for k, v in raw.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.extend(flatten_table(v, f"{key}."))
        else:
            out.append((key, v))
    return out


def _finite_values(v: Any) -> bool:
    if isinstance(v, float):
        return math.isfinite(v)
    if isinstance(v, list):
        return all(_finite_values(x) for x in v)
    return True


#: Most seeds a sweep or a leaderboard file may name.
MAX_SEEDS = 100_000


def plants_and_seeds(src: str, raw: Mapping[str, Any]
                     ) -> tuple[tuple[str, ...], tuple[int, ...]]:
    """A batch file's ``plants`` (default ``["mujoco"]``) and ``seeds`` (a count, default
    1, or an array of distinct integers >= 0), validated; errors name ``src`` and the key."""
    plants = raw.get("plants", ["mujoco"])
    if (not isinstance(plants, list) or not plants
            or not all(isinstance(x, str) for x in plants)):
        raise ScenarioError(src, "plants", f"expected a non-empty array of plant names, "
                            f"got {type_name(plants)} {plants!r}")
    for x in plants:
        if x not in PLANTS:
            raise ScenarioError(src, "plants", f"unknown plant {x!r} (known: "
                                f"{', '.join(PLANTS)})")
    if len(set(plants)) != len(plants):
        raise ScenarioError(src, "plants", f"duplicate plant in {plants!r}")
    seeds = raw.get("seeds", 1)
    if isinstance(seeds, int) and not isinstance(seeds, bool):
        if not 1 <= seeds <= MAX_SEEDS:
            raise ScenarioError(src, "seeds", f"must be >= 1 (the number of seeds, which "
                                f"must be in 1..{MAX_SEEDS}), got {seeds}")
        return tuple(plants), tuple(range(seeds))
    if (isinstance(seeds, list) and seeds and len(seeds) <= MAX_SEEDS
            and all(isinstance(x, int) and not isinstance(x, bool) and 0 <= x < 2**63
                    for x in seeds)):
        if len(set(seeds)) != len(seeds):
            raise ScenarioError(src, "seeds", f"duplicate seed in {seeds!r}")
        return tuple(plants), tuple(seeds)
    raise ScenarioError(src, "seeds", f"expected a count >= 1 or a non-empty array of "
                        f"distinct integers >= 0, got {type_name(seeds)} {seeds!r}")


def load_sweep(path: str | Path) -> Sweep:
    """Read and validate a sweep file.

    Every check that needs no simulation is done here: the file's own keys
    and types, the scenario file (it must be a valid scenario on every plant
    with the ``[set]`` overrides), and every grid key (a key the scenario
    rejects with every one of its values is an error; a key with some valid
    values makes the others ``invalid`` runs).

    Raises
    ------
    ScenarioError
        Naming the sweep file (or the scenario file), the key and the problem.
    """
    p = Path(path)
    src = str(p)
    raw = parse_toml(read_text_file(p), src)
    for k in raw:
        if k not in SWEEP_KEYS:
            raise ScenarioError(src, k, f"unknown key (known keys: {', '.join(SWEEP_KEYS)})")
    if "scenario" not in raw:
        raise ScenarioError(src, "scenario", "required key is missing")
    if not isinstance(raw["scenario"], str) or not raw["scenario"]:
        raise ScenarioError(src, "scenario", f"expected a file name (string), got "
                            f"{type_name(raw['scenario'])} {raw['scenario']!r}")
    scenario_path = Path(os.path.normpath(p.parent / raw["scenario"]))
    try:
        text = read_text_file(scenario_path)
    except ScenarioError as exc:
        raise ScenarioError(src, "scenario", f"{scenario_path}: {exc.problem}") from None

    plants, seeds = plants_and_seeds(src, raw)

    fixed: list[tuple[str, Any]] = []
    grid: list[tuple[str, tuple[Any, ...]]] = []
    for table in ("set", "grid"):
        t = raw.get(table, {})
        if not isinstance(t, dict):
            raise ScenarioError(src, table, f"expected a table ([{table}]), got "
                                f"{type_name(t)}")
        for key, value in flatten_table(t):
            where = f"{table}.{key}"
            if key in RESERVED_KEYS:
                raise ScenarioError(src, where, f"{key!r} is set by the sweep's "
                                    f"'{key}s' key, not in [{table}]")
            if table == "set":
                if not _finite_values(value):
                    raise ScenarioError(src, where, f"must be finite, got {value!r}")
                fixed.append((key, value))
                continue
            if not isinstance(value, list) or not value:
                raise ScenarioError(src, where, f"expected a non-empty array of values, "
                                    f"got {type_name(value)} {value!r}")
            if any(isinstance(v, dict) for v in value):
                raise ScenarioError(src, where, "grid values must be values, not tables")
            if not _finite_values(value):
                raise ScenarioError(src, where, f"values must be finite, got {value!r}")
            if len({json.dumps(v) for v in value}) != len(value):
                raise ScenarioError(src, where, f"duplicate value in {value!r}")
            if key in dict(fixed):
                raise ScenarioError(src, where, "also in [set]")
            grid.append((key, tuple(value)))

    sweep = Sweep(src, scenario_path, text, hashlib.sha256(text.encode()).hexdigest(),
                  tuple(plants), seeds, tuple(fixed), tuple(grid))
    _check_against_scenario(sweep)
    return sweep


def _check_against_scenario(sweep: Sweep) -> None:
    """The scenario parses with [set] on every plant; every grid key has a valid value."""
    raw = parse_toml(sweep.scenario_text, str(sweep.scenario_path))
    src = str(sweep.scenario_path)
    parse_scenario(raw, src)  # the scenario itself: its own file and key in the message
    fixed = dict(sweep.fixed)
    for plant in sweep.plants:
        try:
            parse_scenario(raw, src, plant=plant, overrides=fixed)
        except ScenarioError as exc:
            key = exc.key if exc.key in fixed else next(iter(fixed), "")
            raise ScenarioError(sweep.source, f"set.{key}",
                                f"rejected by the scenario ({exc})") from None
    plant = sweep.plants[0]
    for key, values in sweep.grid:
        errors = []
        for v in values:
            try:
                parse_scenario(raw, src, plant=plant, overrides={**fixed, key: v})
            except ScenarioError as exc:
                errors.append(exc)
        if len(errors) == len(values):
            raise ScenarioError(sweep.source, f"grid.{key}",
                                f"every value is rejected by the scenario ({errors[0]})")
