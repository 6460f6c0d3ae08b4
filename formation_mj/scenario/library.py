"""The scenario library (and the example sweeps), found by name as well as by path.

The library is the repository's ``scenarios/`` folder, shipped inside the
package as ``formation_mj/scenarios`` (the wheel force-includes it, as it does
``models/`` and ``sweeps/``), so an installed formation-mj runs
``formation-mj run paper`` from any folder. A command's scenario argument is
a path when that file exists, else a library name (``paper`` or
``paper.toml``), the way dm_control's suite or Gymnasium's registry are
browsed: ``formation-mj scenarios`` lists them.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path


def _shipped(folder: str) -> Path:
    """``formation_mj/<folder>`` of an installed wheel, else the repository's ``<folder>``."""
    package = Path(__file__).resolve().parent.parent
    packaged = package / folder
    return packaged if packaged.is_dir() else package.parent / folder


def library_dir() -> Path:
    """The folder of the scenario library."""
    return _shipped("scenarios")


def sweeps_dir() -> Path:
    """The folder of the example sweep (and leaderboard) files."""
    return _shipped("sweeps")


@dataclass(frozen=True)
class Entry:
    """A library scenario: its name (the file stem), file and one-line description."""

    name: str
    path: Path
    description: str


def entries(folder: Path | None = None) -> list[Entry]:
    """Every ``*.toml`` of the library, by name; a file that does not parse says so."""
    out = []
    for path in sorted((folder or library_dir()).glob("*.toml")):
        try:
            doc = tomllib.loads(path.read_text(encoding="utf-8"))
            text = str(doc.get("description", "")).strip()
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
            text = f"(cannot be read: {exc})"
        out.append(Entry(path.stem, path, text.splitlines()[0] if text else ""))
    return out


def resolve(arg: str | Path, folder: Path | None = None) -> Path:
    """The file a scenario argument names: the path if it exists, else the library's.

    ``arg`` is a library name when it is a bare name (no folder part), with or
    without ``.toml``, and no such file exists here. Anything else is returned
    unchanged, so that reading it reports the missing file.
    """
    p = Path(arg)
    if p.exists() or len(p.parts) != 1:
        return p
    stem = p.name[:-5] if p.name.endswith(".toml") else p.name
    candidate = (folder or library_dir()) / f"{stem}.toml"
    return candidate if candidate.is_file() else p


def names(folder: Path | None = None) -> tuple[str, ...]:
    """The library's scenario names."""
    return tuple(e.name for e in entries(folder))
