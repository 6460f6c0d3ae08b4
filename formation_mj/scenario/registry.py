"""The registries: controllers and safety filters by name, built in or from installed packages.

A scenario names its controller (``[control] controller = "cosic2013"``); the
name is looked up here. Built-in controllers are listed in :data:`BUILTIN`;
any installed distribution adds its own through the entry-point group
:data:`GROUP`::

    # pyproject.toml of a controller package
    [project.entry-points."formation_mj.controllers"]
    go_to_slot = "my_package.controller:GoToSlot"

The entry point's value is the controller class (the shape of
:class:`formation_mj.control.interface.Controller`), or a callable taking no
arguments that returns the class (so a package can defer heavy imports until
its controller is used). Nothing is imported until a controller is needed:
this module only reads names, and loads one target with :mod:`importlib`
when asked. A built-in name cannot be taken by a package (the built-in wins
and ``formation-mj controllers`` shows the clash).

Safety filters (``[safety] filter = "cbf"``, :mod:`formation_mj.safety`)
are found the same way, built in (:data:`SAFETY_BUILTIN`) or through the
group :data:`SAFETY_GROUP`; every function here takes ``kind``
(:data:`CONTROLLER` or :data:`SAFETY`).

The checks of a controller's declarations (signals, modes, metrics) and of
its config table live here too, so the scenario loader can validate a
``[control.<name>]`` table by name before anything runs.
"""

from __future__ import annotations

import importlib
import importlib.metadata as md
import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from formation_mj.scenario.validation import Invalid

#: The entry-point group third-party controllers register in.
GROUP = "formation_mj.controllers"
#: Controllers shipped with formation-mj: (name, "module:attribute").
BUILTIN: tuple[tuple[str, str], ...] = (
    ("cosic2013", "formation_mj.control.cosic2013.controller:Cosic2013"),
    ("orca", "formation_mj.control.orca:Orca"),
)
#: The controller of a scenario that names none.
DEFAULT = "cosic2013"
#: The entry-point group third-party safety filters register in.
SAFETY_GROUP = "formation_mj.safety_filters"
#: Safety filters shipped with formation-mj (``[safety] filter = "none"`` is no filter).
SAFETY_BUILTIN: tuple[tuple[str, str], ...] = (
    ("cbf", "formation_mj.safety.cbf_filter:Cbf"),
)
#: What a registry holds: controllers or safety filters.
CONTROLLER, SAFETY = "controller", "safety filter"
#: The entry-point group of each kind.
_GROUPS = {CONTROLLER: GROUP, SAFETY: SAFETY_GROUP}
#: The command that lists each kind, for messages.
_LISTED_BY = {CONTROLLER: "formation-mj controllers", SAFETY: "formation-mj controllers"}
_NAME = re.compile(r"[a-z][a-z0-9_]*")


@dataclass(frozen=True)
class Registered:
    """One registered controller.

    Attributes
    ----------
    name : its name in scenarios (``[control] controller``).
    target : ``"module:attribute"`` of the class (or of its factory).
    origin : where it comes from: ``"formation-mj (built in)"`` or the
        installing distribution and its version.
    shadowed : origins of entry points that registered the same name and lost.
    """

    name: str
    target: str
    origin: str
    shadowed: tuple[str, ...] = ()


def _version() -> str:
    try:
        return md.version("formation-mj")
    except md.PackageNotFoundError:
        return "source"


def _builtin(kind: str) -> tuple[tuple[str, str], ...]:
    return BUILTIN if kind == CONTROLLER else SAFETY_BUILTIN


def registered(kind: str = CONTROLLER) -> dict[str, Registered]:
    """Every registered controller (or filter) by name: the built-ins, then entry points."""
    out = {name: Registered(name, target, f"formation-mj {_version()} (built in)")
           for name, target in _builtin(kind)}
    for ep in sorted(md.entry_points(group=_GROUPS[kind]), key=lambda e: (e.name, e.value)):
        dist = ep.dist
        origin = f"{dist.name} {dist.version}" if dist is not None else "an entry point"
        if ep.name in out:
            old = out[ep.name]
            out[ep.name] = Registered(old.name, old.target, old.origin,
                                      (*old.shadowed, f"{origin} ({ep.value})"))
            continue
        out[ep.name] = Registered(ep.name, ep.value, origin)
    return out


def names(kind: str = CONTROLLER, installed: bool = True) -> tuple[str, ...]:
    """Registered names (controllers by default), built-ins first.

    ``installed = False``: the built-ins only, without reading the installed
    packages' entry points (which costs milliseconds per call).
    """
    builtin = [n for n, _ in _builtin(kind)]
    if not installed:
        return tuple(builtin)
    return (*builtin, *sorted(n for n in registered(kind) if n not in builtin))


def _lookup(name: str, kind: str) -> Registered:
    """The registration of ``name``; entry points are only read for a name not built in."""
    for n, target in _builtin(kind):
        if n == name:
            return Registered(n, target, f"formation-mj {_version()} (built in)")
    reg = registered(kind)
    if name not in reg:
        raise KeyError(name)
    return reg[name]


def load(name: str, key: str = "control.controller", kind: str = CONTROLLER) -> type:
    """The controller (or safety filter) class registered as ``name``, imported now.

    Raises
    ------
    Invalid
        Naming ``key``: an unknown name (listing the registered ones), or a
        registration that cannot be imported or does not give a class with
        the kind's methods.
    """
    try:
        reg = _lookup(name, kind)
    except KeyError:
        extra = " (or none)" if kind == SAFETY else ""
        raise Invalid(key, f"unknown {kind} {name!r} (registered: "
                           f"{', '.join(names(kind))}{extra}; see `{_LISTED_BY[kind]}`)"
                      ) from None
    module, _, attr = reg.target.partition(":")
    try:
        obj: Any = importlib.import_module(module)
        for part in attr.split(".") if attr else ():
            obj = getattr(obj, part)
        if not isinstance(obj, type) and callable(obj):
            obj = obj()
    except Exception as exc:  # a broken plug-in is the user's input, not our crash
        raise Invalid(key, f"{kind} {name!r} ({reg.target}, from {reg.origin}) cannot be "
                           f"loaded: {type(exc).__name__}: {exc}") from None
    if not isinstance(obj, type):
        raise Invalid(key, f"{kind} {name!r} ({reg.target}) is not a class")
    methods = ("reset", "step") if kind == CONTROLLER else ("reset", "filter", "summary")
    missing = [m for m in methods if not callable(getattr(obj, m, None))]
    if missing:
        raise Invalid(key, f"{kind} {name!r} ({reg.target}) has no "
                           f"{' or '.join(missing)} method")
    try:
        declarations(obj)
    except TypeError as exc:
        raise Invalid(key, f"{kind} {name!r} ({reg.target}): {exc}") from None
    return obj


def declarations(cls: Any) -> tuple[tuple[Any, ...], tuple[str, ...], tuple[Any, ...]]:
    """A controller class's (signals, modes, metrics), checked.

    ``signals`` are :class:`~formation_mj.control.interface.Signal`-shaped
    (``name``, ``unit``, ``description``, ``group``), ``metrics``
    :class:`~formation_mj.control.interface.RobotMetric`-shaped; missing
    attributes mean none (modes: ``("formation",)``).

    Raises
    ------
    TypeError
        A declaration of the wrong shape, duplicate or invalid names, or a
        metric of an undeclared signal.
    """
    signals = tuple(getattr(cls, "signals", ()))
    modes = tuple(getattr(cls, "modes", ("formation",)))
    metrics = tuple(getattr(cls, "metrics", ()))
    for s in signals:
        if not all(isinstance(getattr(s, a, None), str)
                   for a in ("name", "unit", "description", "group")):
            raise TypeError(f"signal {s!r} lacks name, unit, description or group")
        if not _NAME.fullmatch(s.name):
            raise TypeError(f"signal name {s.name!r} is not a lower-case identifier")
    if not modes or not all(isinstance(m, str) and m for m in modes):
        raise TypeError("modes must be a non-empty tuple of names")
    names_ = [s.name for s in signals]
    if len(set(names_)) != len(names_):
        raise TypeError(f"duplicate signal names in {names_}")
    for m in metrics:
        if not (isinstance(getattr(m, "name", None), str) and callable(getattr(m, "value", None))):
            raise TypeError(f"metric {m!r} lacks a name or a value() method")
        if m.signal not in names_:
            raise TypeError(f"metric {m.name!r} reduces undeclared signal {m.signal!r}")
    return signals, modes, metrics


def describe(cls: Any) -> str:
    """One line: the controller's ``description``, else its docstring's first line."""
    text = getattr(cls, "description", None) or (getattr(cls, "__doc__", None) or "").strip()
    return text.strip().splitlines()[0].strip() if text and text.strip() else ""


def label(name: str, cls: Any, config: Any) -> str:
    """A short name of a controller with its settings, for titles and tables.

    ``cls.label(config)`` if the class has it (``"cosic2013, smooth gains"``), else ``name``.
    """
    fn = getattr(cls, "label", None)
    if callable(fn):
        try:
            return str(fn(config))
        except Exception:  # a title is not worth a failed run
            return name
    return name


def parse_config(cls: Any, table: Mapping[str, Any], key: str) -> Any:
    """A controller's validated config from its ``[control.<name>]`` table.

    ``cls.parse_config(table, key)`` if the class has it (it raises
    :class:`Invalid` with the key path); a controller without one takes no
    settings, so any key in the table is unknown.
    """
    parser = getattr(cls, "parse_config", None)
    if parser is None:
        if table:
            k = next(iter(table))
            raise Invalid(f"{key}.{k}", "unknown key (this controller takes no settings)")
        return None
    try:
        return parser(dict(table), key)
    except Invalid:
        raise
    except Exception as exc:  # a plug-in's parser failing is a bad table, said as one
        raise Invalid(key, f"{type(exc).__name__}: {exc}") from None


def missing_perception(sc: Any, controller: type) -> tuple[str, str] | None:
    """(key, problem) if scenario ``sc`` gives ``controller`` a perception it does not
    read (``[sensing] obstacles = "lidar"``, ``neighbours = "comms"``; the class
    attribute ``perception`` lists what a controller reads), else None."""
    reads = tuple(getattr(controller, "perception", ()))
    for key, value, needs, other in (
            ("sensing.obstacles", sc.sensing.obstacles, "lidar", "map"),
            ("sensing.neighbours", sc.sensing.neighbours, "comms", "truth")):
        if value == needs and needs not in reads:
            return key, (f"controller {sc.control.controller!r} does not read {needs!r} "
                         f"perception (it reads: {', '.join(reads) or 'none'}); use {other} "
                         f"with it")
    return None


def expectation_metrics(installed: bool = True) -> dict[str, tuple[str, str, Any]]:
    """``[expect]`` keys declared by the metrics of every registered controller and
    safety filter: key → (kind, its name, metric). One that fails to load contributes
    nothing; ``installed = False``: the built-ins' only."""
    out: dict[str, tuple[str, str, Any]] = {}
    for kind in (CONTROLLER, SAFETY):
        for n in names(kind, installed):
            try:
                cls = load(n, kind=kind)
            except Invalid:
                continue
            for m in declarations(cls)[2]:
                if m.expect_key:
                    out.setdefault(m.expect_key, (kind, n, m))
    return out
