"""The scenario library (scenarios/*.toml) through the pytest plugin, as CI runs it.

`pytest` runs this module with the rest of the suite; the library runs in an
inner pytest session with ``--formation-scenarios scenarios`` (the pytest11
entry point must be installed: ``pip install -e ".[test]"``), two worker
processes, one item per scenario and plant. A failure prints the inner
session's report: the expectations table and the events behind each failure.
"""

from __future__ import annotations

import tomllib

import pytest
from conftest import SCENARIOS

# Keep numpy/mujoco loaded across pytester's in-process runs (see test_plugin.py).
import formation_mj.metrics  # noqa: F401
from formation_mj.scenario import load_scenario
from formation_mj.testing import run_scenario

LIBRARY = sorted(SCENARIOS.glob("*.toml"))


def expected_ids() -> list[str]:
    ids = []
    for path in LIBRARY:
        sc = load_scenario(path)
        if sc.expect is not None:
            ids += [f"{path.name}::{sc.name}[{plant}]" for plant in sc.expect.plants]
    return sorted(ids)


def test_library_holds_through_the_plugin(pytester: pytest.Pytester):
    result = pytester.runpytest("--formation-scenarios", str(SCENARIOS), "--formation-jobs",
                                "2", "-p", "no:cacheprovider", "-rA")
    out = result.stdout.str()
    passed = sorted(ln.split("PASSED ", 1)[1].split("/")[-1].strip()
                    for ln in result.outlines if ln.startswith("PASSED "))
    assert result.ret == pytest.ExitCode.OK, out
    assert passed == expected_ids(), out


def test_library_contents():
    """The issue's minimum library, each with a description and an [expect] table."""
    scs = {p.stem: load_scenario(p) for p in LIBRARY}
    assert {"paper", "corridor", "crossing", "dense", "large"} <= set(scs)
    for name, sc in scs.items():
        assert sc.description, name
        assert sc.expect is not None and sc.expect.plants == ("mujoco", "kinematic"), name
        raw = tomllib.loads(sc_path(name).read_text())["expect"]
        assert "max_robot_robot_contacts" in raw, name
        # every limit in the file carries its measured value in a comment
        for line in sc_path(name).read_text().split("[expect]", 1)[1].splitlines():
            if "=" in line and not line.lstrip().startswith("#"):
                assert "# measured" in line, (name, line)
    assert len(scs["dense"].obstacles) >= 15
    assert len(scs["large"].followers) >= 8
    corridor = dict(scs["corridor"].expect.base.values)
    assert corridor["convoy_switches_min"] >= 1
    crossing = dict(scs["crossing"].expect.base.robots)
    assert "min_vac_correction_rad_s" in dict(crossing["follower1"])
    # The cases where avoidance is hard: the crossing and the swap run the CBF filter,
    # the paper scenario with 5 mm of pose noise too; the narrow gap is passed in convoy.
    for name in ("crossing-mirror", "swap-turn", "paper-noise"):
        assert scs[name].safety.filter == "cbf", name
    assert scs["paper-noise"].noise.position_std == 0.005
    assert dict(scs["narrow-gap"].expect.base.values)["convoy_switches_min"] >= 1


def sc_path(name: str):
    return SCENARIOS / f"{name}.toml"


def test_the_vac_widens_the_gap_in_the_crossing():
    """crossing.toml: the followers' closest approach with and without the VAC.

    Measured on the MuJoCo plant: 0.064 m with the VAC, 0.039 m with
    ``control.followers.k_vac = 0``; the test asks for 10 mm of the 25 mm.
    """
    with_vac = run_scenario(sc_path("crossing"), plant="mujoco", duration=6.0)
    without = run_scenario(sc_path("crossing"), plant="mujoco", duration=6.0,
                           control__followers__k_vac=0.0)
    on, off = with_vac.metrics["min_robot_gap_m"], without.metrics["min_robot_gap_m"]
    assert on > off + 0.01, (on, off)
    assert without.metrics["robots"]["follower1"]["max_vac_correction_rad_s"] == 0.0
    assert with_vac.metrics["robots"]["follower1"]["max_vac_correction_rad_s"] > 7.0


# -- the library by name --------------------------------------------------------------------


def test_a_bare_name_is_the_library_scenario_from_any_folder(tmp_path, monkeypatch):
    from formation_mj.scenario import library

    monkeypatch.chdir(tmp_path)
    assert library.library_dir() == SCENARIOS
    for name in ("paper", "paper.toml"):
        sc = load_scenario(name)
        assert sc.name == "paper" and sc.source == str(SCENARIOS / "paper.toml")
    # A file of that name here wins over the library's.
    (tmp_path / "paper.toml").write_text((SCENARIOS / "crossing.toml").read_text())
    assert load_scenario("paper.toml").name == "crossing"
    assert load_scenario("paper").name == "paper"  # no file called "paper" here
    assert sorted(library.names()) == sorted(p.stem for p in LIBRARY)


def test_an_installed_wheel_finds_its_shipped_library(tmp_path):
    """The wheel force-includes scenarios/ and sweeps/ as formation_mj/scenarios, .../sweeps."""
    pyproject = tomllib.loads((SCENARIOS.parent / "pyproject.toml").read_text())
    included = pyproject["tool"]["hatch"]["build"]["targets"]["wheel"]["force-include"]
    assert included == {"models": "formation_mj/models", "scenarios": "formation_mj/scenarios",
                        "sweeps": "formation_mj/sweeps"}
    from formation_mj.scenario import library

    (tmp_path / "lib").mkdir()
    (tmp_path / "lib" / "mine.toml").write_text('name = "mine"\ndescription = "one line"\n')
    assert library.resolve("mine", tmp_path / "lib") == tmp_path / "lib" / "mine.toml"
    assert library.resolve("other", tmp_path / "lib").name == "other"
    assert [(e.name, e.description) for e in library.entries(tmp_path / "lib")] == [
        ("mine", "one line")]


def test_the_scenarios_command_lists_every_scenario_with_its_description(capsys):
    from formation_mj.cli import main

    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out
    for path in LIBRARY:
        sc = load_scenario(path)
        assert f"  {path.stem}" in out and sc.description.splitlines()[0] in out
    assert "paper-gains" in out


def test_a_missing_bare_name_lists_the_library(capsys):
    from formation_mj.cli import main

    assert main(["run", "papr"]) == 2
    err = capsys.readouterr().err
    assert "papr: cannot read file" in err and "nor a library scenario: corridor" in err


def test_check_takes_library_names():
    from formation_mj.tools.check import discover

    found = discover(["paper", "corridor"])
    assert [sc.name for sc, _ in found] == ["paper", "corridor"]
