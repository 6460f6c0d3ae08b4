"""Run outputs behind one protocol: the tables, the Rerun recording, the MCAP log, figures.

Every output of a run is a :class:`Sink`; :data:`REGISTRY` lists them by name
(a new output is a new module and a line here) and :func:`make` builds the
selection a command asks for. A sink's module imports its heavy library
(pyarrow, rerun, mcap + protobuf, matplotlib) only when it is built, so
``formation-mj run --no-rrd --no-mcap --no-figures`` imports none of the
latter.

The shape, called by :func:`formation_mj.tools.pipeline.run`:

1. ``open(folder, prep)`` before the first step (a streaming sink opens its
   file; the MCAP log is written while the run happens);
2. ``on_step(k, rec)`` after every recorded step and ``close(rec)`` when the
   loop ends however it ends (a :class:`~formation_mj.simulation.loop.StepObserver`;
   only sinks with ``streams = True`` are handed to the loop);
3. ``write(rec, metrics)`` once the metrics are known.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, Protocol

if TYPE_CHECKING:
    from formation_mj.simulation import Prepared, Record

#: Every sink by name: "module:class". The order is the order they write in.
REGISTRY: tuple[tuple[str, str], ...] = (
    ("metrics", "formation_mj.sinks.tables:MetricsSink"),
    ("timeseries", "formation_mj.sinks.tables:TimeseriesSink"),
    ("mcap", "formation_mj.sinks.mcap_log:McapSink"),
    ("rrd", "formation_mj.sinks.rerun_log:RerunSink"),
    ("figures", "formation_mj.sinks.figures:FigureSink"),
)
#: The sinks every written run has (``--no-<name>`` can drop the others).
REQUIRED: tuple[str, ...] = ("metrics", "timeseries")


class Sink(Protocol):
    """One output of a run (see the module docstring)."""

    name: ClassVar[str]
    streams: ClassVar[bool]

    def open(self, folder: Path, prep: Prepared) -> None: ...

    def on_step(self, k: int, rec: Record) -> None: ...

    def close(self, rec: Record) -> None: ...

    def write(self, rec: Record, metrics: dict[str, Any]) -> None: ...


class FileSink:
    """A sink that writes its files at the end: no-op ``on_step`` and ``close``."""

    name: ClassVar[str] = ""
    streams: ClassVar[bool] = False

    def open(self, folder: Path, prep: Prepared) -> None:
        self.folder = Path(folder)
        self.prep = prep

    def on_step(self, k: int, rec: Record) -> None:
        return None

    def close(self, rec: Record) -> None:
        return None

    def write(self, rec: Record, metrics: dict[str, Any]) -> None:  # pragma: no cover
        raise NotImplementedError


def names() -> tuple[str, ...]:
    """Every sink's name, in writing order."""
    return tuple(n for n, _ in REGISTRY)


def make(selected: Iterable[str] | None = None) -> list[Sink]:
    """New sinks by name (default: all), in :data:`REGISTRY` order; the required ones always.

    Raises
    ------
    ValueError
        An unknown name.
    """
    chosen = set(names()) if selected is None else set(selected) | set(REQUIRED)
    unknown = chosen - set(names())
    if unknown:
        raise ValueError(f"unknown sink(s) {sorted(unknown)} (known: {', '.join(names())})")
    out: list[Sink] = []
    for name, target in REGISTRY:
        if name in chosen:
            module, _, cls = target.partition(":")
            out.append(getattr(importlib.import_module(module), cls)())
    return out
