"""The house: layers import only downwards, and the controllers never import mujoco.

The data flows scenario → world → control → safety → sensing → simulation →
metrics → sinks → tools → CLI, and each layer may use only the layers before it (a module may
use its own layer). Imports inside functions count: they are still a tie.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import REPO

#: Layers, lowest first: a module's package (or top-level module) → its rank.
LAYERS: tuple[tuple[str, ...], ...] = (
    ("formation_mj.errors",),
    ("formation_mj.scenario",),
    ("formation_mj.world",),
    ("formation_mj.control",),
    ("formation_mj.safety",),
    ("formation_mj.sensing",),
    ("formation_mj.simulation",),
    ("formation_mj.metrics",),
    ("formation_mj.sinks",),
    ("formation_mj.tools", "formation_mj.testing"),
    ("formation_mj.cli", "formation_mj.__main__", "formation_mj"),
)


def _rank(module: str) -> int:
    best = (-1, -1)
    for rank, names in enumerate(LAYERS):
        for name in names:
            if module == name or module.startswith(name + "."):
                best = max(best, (len(name), rank))
    assert best[1] >= 0, f"{module} is in no layer"
    return best[1]


def _modules() -> dict[str, Path]:
    root = REPO / "formation_mj"
    out = {}
    for f in root.rglob("*.py"):
        parts = list(f.relative_to(REPO).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = f
    return out


def _imports(module: str, path: Path) -> set[str]:
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.add(node.module)
    return {m for m in found if m == "formation_mj" or m.startswith("formation_mj.")}


@pytest.mark.parametrize("module", sorted(_modules()))
def test_a_module_imports_no_higher_layer(module: str) -> None:
    path = _modules()[module]
    mine = _rank(module)
    for target in _imports(module, path):
        assert _rank(target) <= mine, (
            f"{module} (layer {mine}) imports {target} (layer {_rank(target)})")


def test_controllers_do_not_import_mujoco():
    code = (
        "import sys\n"
        "import formation_mj.control.cosic2013.controller, formation_mj.control.planner\n"
        "import formation_mj.control.cosic2013.fuzzy_reference\n"
        "import formation_mj.safety.cbf_filter, formation_mj.safety.interface\n"
        "import formation_mj.scenario, formation_mj.scenario.registry\n"
        "print('mujoco' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "False"
