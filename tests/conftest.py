"""Shared fixtures: a small valid scenario written as TOML."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SCENARIOS = REPO / "scenarios"

MINIMAL = """\
name = "mini"
duration = 4.0

[path]
start = [0.0, 0.0]
goal = [1.5, 0.0]

[leader]
start = [0.0, 0.0, 0.0]

[[followers]]
start = [-0.8, -0.4, 0.0]
p = 0.8
q = 0.4

[[obstacles]]
center = [1.0, 1.5]
radius = 0.3
"""


@pytest.fixture
def write_scenario(tmp_path: Path):
    """Write TOML text to a file and return its path."""

    def write(text: str = MINIMAL, name: str = "scenario.toml") -> Path:
        p = tmp_path / name
        p.write_text(text)
        return p

    return write
