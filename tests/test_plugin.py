"""The pytest plugin (pytest11 entry point): collecting, passing and failing scenario items."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import pytest
from test_check import CROSS, GOOD, MINIMAL

# pytester's in-process runs restore sys.modules afterwards; importing the
# simulator (numpy, mujoco) here keeps it loaded across inner runs (numpy's
# C core cannot be imported twice in one process).
import formation_mj.metrics  # noqa: F401

BOTH = GOOD.replace('plants = ["kinematic"]', 'plants = ["mujoco", "kinematic"]')


@pytest.fixture
def lib(pytester: pytest.Pytester):
    """A scenario folder: good (both plants, passes), cross (MuJoCo, fails), notes (no [expect])."""
    folder = pytester.mkdir("lib")
    (folder / "good.toml").write_text(BOTH)
    (folder / "cross.toml").write_text(CROSS)
    (folder / "notes.toml").write_text(MINIMAL)
    return folder


def test_plugin_is_registered_through_the_entry_point(pytester):
    result = pytester.runpytest("--help")
    result.stdout.fnmatch_lines(["*--formation-scenarios=DIR*"])
    import importlib.metadata as md

    eps = [ep for ep in md.entry_points(group="pytest11") if ep.name == "formation_mj"]
    assert [ep.value for ep in eps] == ["formation_mj.tools.pytest_plugin"]


def test_collects_one_item_per_scenario_and_plant(pytester, lib):
    result = pytester.runpytest("--formation-scenarios", str(lib), "--collect-only", "-q")
    ids = sorted(ln for ln in result.outlines if "::" in ln)
    assert ids == ["lib/cross.toml::cross[mujoco]", "lib/good.toml::good[kinematic]",
                   "lib/good.toml::good[mujoco]"]


def test_plant_option(pytester, lib):
    result = pytester.runpytest("--formation-scenarios", str(lib), "--formation-plant",
                                "kinematic", "--collect-only", "-q")
    assert [ln for ln in result.outlines if "::" in ln] == ["lib/good.toml::good[kinematic]"]


def test_without_the_option_toml_files_are_not_collected(pytester, lib):
    result = pytester.runpytest(str(lib))
    assert result.ret == pytest.ExitCode.NO_TESTS_COLLECTED


def test_passing_and_failing_items_with_a_readable_report(pytester, lib):
    junit = pytester.path / "junit.xml"
    result = pytester.runpytest("--formation-scenarios", str(lib), "-p", "no:cacheprovider",
                                f"--junitxml={junit}")
    result.assert_outcomes(passed=2, failed=1)
    out = result.stdout.str()
    # the report is the table and the events, not a traceback into the simulator
    result.stdout.fnmatch_lines([
        "*scenario cross on the mujoco plant*",
        "cross [[]mujoco[]]: 1 of 3 expectations failed: max_robot_robot_contacts",
        "scenario*plant*expectation*limit*measured*result*",
        "cross*mujoco*max_robot_robot_contacts*<= 0*FAIL*",
        "FAIL cross [[]mujoco[]] max_robot_robot_contacts: limit <= 0, measured *",
        "    t = * s  follower1 - follower2  contact, depth * mm at (*",
    ])
    assert "Traceback" not in out and "simulation.py" not in out and "def runtest" not in out
    assert "FAILED lib/cross.toml::cross[mujoco] - cross [mujoco]: 1 of 3 " in out
    # measured values are recorded as user properties in pytest's own JUnit XML
    root = ET.parse(junit).getroot()
    case = root.find(".//testcase[@name='good[kinematic]']")
    props = {p.get("name"): p.get("value") for p in case.findall("properties/property")}
    assert props["reach_goal_within_s"] == "6.04 s"


def test_parallel_workers_give_the_same_outcomes(pytester, lib):
    result = pytester.runpytest("--formation-scenarios", str(lib), "--formation-jobs", "2",
                                "-p", "no:cacheprovider")
    result.assert_outcomes(passed=2, failed=1)
    result.stdout.fnmatch_lines(["FAIL cross [[]mujoco[]] max_robot_robot_contacts:*"])


def test_invalid_scenario_is_a_collection_error_with_its_message(pytester):
    folder = pytester.mkdir("bad")
    (folder / "typo.toml").write_text(MINIMAL + "[expect]\nmax_penetraton_m = 1\n")
    result = pytester.runpytest("--formation-scenarios", str(folder), "-p", "no:cacheprovider")
    assert result.ret == pytest.ExitCode.INTERRUPTED
    result.assert_outcomes(errors=1)
    result.stdout.fnmatch_lines(["*invalid scenario: *typo.toml: expect.max_penetraton_m: "
                                 "unknown key*"])
    assert "Traceback" not in result.stdout.str()


def test_tests_and_scenarios_together(pytester, lib):
    pytester.makepyfile(test_plain="def test_one():\n    assert True\n")
    result = pytester.runpytest("test_plain.py", "--formation-scenarios", str(lib),
                                "--formation-plant", "kinematic", "-p", "no:cacheprovider")
    result.assert_outcomes(passed=2)


def test_a_selected_scenario_file_runs_alone(pytester, lib):
    result = pytester.runpytest("lib/good.toml::good[kinematic]", "--formation-scenarios",
                                str(lib), "-p", "no:cacheprovider")
    result.assert_outcomes(passed=1)


def test_missing_folder_is_a_usage_error(pytester):
    result = pytester.runpytest("--formation-scenarios", "nowhere")
    assert result.ret == pytest.ExitCode.USAGE_ERROR
    result.stderr.fnmatch_lines(["*--formation-scenarios: no such file or folder*"])
