"""A controller from another package, used as a user would: installed, found by name.

``docs/examples/controller_plugin`` is built and installed (pip, into a
folder of its own on ``PYTHONPATH``) and ``formation-mj`` finds its
``go_to_slot`` through the entry-point group ``formation_mj.controllers``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from conftest import MINIMAL, REPO

from formation_mj.cli import main

EXAMPLE = REPO / "docs" / "examples" / "controller_plugin"


@pytest.fixture(scope="module")
def plugin_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    target = tmp_path_factory.mktemp("site")
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps",
                    "--no-build-isolation", "--target", str(target), str(EXAMPLE)],
                   check=True, capture_output=True, text=True)
    return target


def formation_mj(plugin_path: Path, *args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(plugin_path))
    return subprocess.run([sys.executable, "-m", "formation_mj", *args], capture_output=True,
                          text=True, env=env, cwd=cwd, timeout=300)


def test_the_installed_controller_is_listed_with_its_origin(plugin_path, tmp_path):
    res = formation_mj(plugin_path, "controllers", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    lines = [line.strip() for line in res.stdout.splitlines()]
    i = next(k for k, line in enumerate(lines) if line.startswith("go_to_slot"))
    assert "naive lower bound" in lines[i]
    assert "from formation-mj-go-to-slot 1.0.0: go_to_slot:GoToSlot" in lines[i + 1]
    assert lines[0].startswith("controllers")
    assert lines[1].startswith("cosic2013") and "[default]" in lines[1]
    # the plug-in is listed among the controllers, before the safety filters
    assert i < next(k for k, line in enumerate(lines) if line.startswith("safety filters"))


def test_run_with_the_plugin_writes_every_output(plugin_path, tmp_path):
    out = tmp_path / "gts"
    res = formation_mj(plugin_path, "run", "paper", "--plant", "kinematic", "--duration", "12",
                       "--set", "control.controller=go_to_slot", "--out", str(out),
                       cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert sorted(p.name for p in out.iterdir()) == [
        ".formation-mj.json", "controls.png", "metrics.json", "run.mcap", "run.rrd",
        "states.png", "timeseries.parquet", "trajectory.png"]
    m = json.loads((out / "metrics.json").read_text())
    assert m["controller"] == "go_to_slot" and m["completed"]
    assert m["modes"] == ["formation"]
    assert "max_vac_correction_rad_s" not in m["robots"]["follower1"]
    table = pq.read_table(out / "timeseries.parquet").to_pydict()
    assert {"speed", "heading_error"} <= set(table) and "k1" not in table
    # No avoidance: follower2 drives straight at its slot into obstacle 1 (the ideal
    # plant lets it overlap; 15 cm at 12 s, measured) and is still there.
    assert m["robots"]["follower2"]["min_obstacle_clearance_m"] < -0.1
    assert [(e["a"], e["b"]) for e in m["contacts"]] == [("follower2", "obstacle1")]
    assert not m["reached_goal"]
    # The reference each robot got is recorded: the leader's is the plan.
    leader = np.asarray(table["robot"]) == "leader"
    assert np.all(np.isfinite(np.asarray(table["ref_x"])[leader]))


def test_its_config_table_is_validated_by_the_plugin(plugin_path, tmp_path):
    res = formation_mj(plugin_path, "run", "paper", "--set", "control.controller=go_to_slot",
                       "--set", "control.go_to_slot.k_position=-1", cwd=tmp_path)
    assert res.returncode == 2
    assert "control.go_to_slot.k_position: must be > 0" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


def test_an_unknown_controller_exits_2_listing_the_registered(plugin_path, tmp_path):
    res = formation_mj(plugin_path, "run", "paper", "--set", "control.controller=orca2",
                       cwd=tmp_path)
    assert res.returncode == 2
    line = res.stderr.strip()
    assert "control.controller: unknown controller 'orca2'" in line
    assert "cosic2013" in line and "go_to_slot" in line


class Boom:
    """Raises at t = 1 s (a controller with a bug)."""

    modes = ("formation",)

    def reset(self, setup):
        self.h = setup.control_period

    def step(self, obs, out):
        if obs.k == 100:
            raise ZeroDivisionError("something the controller did")
        out.cmd[:] = 5.0


def test_a_controller_that_raises_ends_the_run_with_exit_1_and_the_steps_done(
        tmp_path, monkeypatch, capsys):
    import formation_mj.scenario.registry as registry

    monkeypatch.setattr(registry, "BUILTIN",
                        (*registry.BUILTIN, ("boom", f"{__name__}:Boom")))
    path = tmp_path / "s.toml"
    path.write_text(MINIMAL)
    out = tmp_path / "out"
    code = main(["run", str(path), "--plant", "kinematic", "--set", "control.controller=boom",
                 "--out", str(out), "--no-rrd", "--no-figures"])
    assert code == 1
    m = json.loads((out / "metrics.json").read_text())
    assert not m["completed"] and m["control_steps"] == 100
    assert m["failure"] == ("controller 'boom' raised ZeroDivisionError: something the "
                            "controller did at t = 1 s (control step 100)")
    assert pq.read_table(out / "timeseries.parquet").num_rows == 100 * 2
    assert (out / "run.mcap").stat().st_size > 0
    assert "run failed" in capsys.readouterr().out
