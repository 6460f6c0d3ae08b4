"""`formation-mj check`: exit codes, the table and failure events, parallel runs, JUnit XML."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from conftest import MINIMAL

from formation_mj.cli import main
from formation_mj.scenario import ScenarioError
from formation_mj.tools.check import Job, discover, run_checks

SMOOTH = MINIMAL.replace("duration = 4.0", 'duration = 7.0\n[control]\npreset = "smooth"')

# The MINIMAL scenario on the kinematic plant: reaches the goal, no contact.
GOOD = SMOOTH.replace('name = "mini"', 'name = "good"') + """
[expect]
plants = ["kinematic"]
reach_goal_within_s = 6.5
max_robot_robot_contacts = 0
max_penetration_m = 0.005
min_obstacle_clearance_m = 0.3
"""

# Two followers start mirrored on the wrong sides and drive into each other.
CROSS = SMOOTH.replace('name = "mini"', 'name = "cross"').replace(
    "duration = 7.0", "duration = 1.5").replace('goal = [1.5, 0.0]', 'goal = [3.0, 0.0]').replace(
    "start = [-0.8, -0.4, 0.0]\np = 0.8\nq = 0.4",
    "start = [-0.9, 0.6, 0.0]\np = 0.8\nq = 0.4\n\n[[followers]]\n"
    "start = [-0.9, -0.6, 0.0]\np = 0.8\nq = -0.4") + """
[expect]
plants = ["mujoco"]
max_robot_robot_contacts = 0
max_robot_obstacle_contacts = 0
"""


def write(folder: Path, name: str, text: str) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    p = folder / name
    p.write_text(text)
    return p


def test_passing_scenario_exits_0_and_prints_the_table(tmp_path, capsys):
    path = write(tmp_path, "good.toml", GOOD)
    assert main(["check", str(path)]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    assert lines[0].split() == ["scenario", "plant", "expectation", "limit", "measured", "result"]
    table = [ln.split() for ln in lines[2:] if ln.startswith("good")]
    assert [row[2] for row in table] == ["completed", "reach_goal_within_s",
                                         "max_robot_robot_contacts", "max_penetration_m",
                                         "min_obstacle_clearance_m"]
    assert all(row[1] == "kinematic" and row[-1] == "pass" for row in table)
    assert "1 run(s), 5 expectation(s): 0 failed" in out
    assert "FAIL" not in out


def test_failing_scenario_exits_1_with_the_events_that_caused_it(tmp_path, capsys):
    path = write(tmp_path, "cross.toml", CROSS)
    assert main(["check", str(path)]) == 1
    out = capsys.readouterr().out
    fail = [ln for ln in out.splitlines() if ln.startswith("FAIL cross [mujoco]")]
    assert len(fail) == 1 and "max_robot_robot_contacts: limit <= 0, measured" in fail[0]
    i = out.splitlines().index(fail[0])
    events = [ln for ln in out.splitlines()[i + 1:] if ln.startswith("    t = ")]
    assert events, out
    # time, pair, depth, where
    assert "follower1 - follower2  contact, depth" in events[0] and " mm at (" in events[0]
    row = next(ln for ln in out.splitlines() if " max_robot_obstacle_contacts " in ln)
    assert row.endswith("pass")


def test_set_changes_the_verdict(tmp_path, capsys):
    path = write(tmp_path, "cross.toml", CROSS)
    code = main(["check", str(path), "--set", "expect.max_robot_robot_contacts=100"])
    assert code == 0, capsys.readouterr().out


@pytest.mark.parametrize(("args", "words"), [
    (["nowhere.toml"], "no such file or folder"),
    (["{empty}"], "no scenario with an [expect] table"),
    (["{plain}"], "no [expect] table: nothing to check"),
    (["{bad_key}"], "expect.max_penetraton_m: unknown key"),
    (["{bad_robot}"], "expect.follower7: unknown key"),
    (["{good}", "--set", "nokey"], "expected dotted.key=value"),
    (["{good}", "--jobs", "0"], "must be >= 1"),
])
def test_invalid_input_exits_2_with_one_message(tmp_path, capsys, args, words):
    files = {
        "empty": tmp_path / "empty",
        "plain": write(tmp_path, "plain.toml", MINIMAL),
        "bad_key": write(tmp_path, "bad_key.toml", MINIMAL + "[expect]\nmax_penetraton_m = 1\n"),
        "bad_robot": write(tmp_path, "bad_robot.toml",
                           MINIMAL + "[expect.follower7]\nmax_penetration_m = 1\n"),
        "good": write(tmp_path, "good.toml", GOOD),
    }
    files["empty"].mkdir()
    write(files["empty"], "noexpect.toml", MINIMAL)
    junit = tmp_path / "report.xml"
    argv = ["check", *[a.format(**files) for a in args], "--junit", str(junit)]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0], err
    assert not junit.exists()  # nothing ran, nothing written


def test_invalid_scenario_in_a_folder_is_invalid_input(tmp_path, capsys):
    folder = tmp_path / "lib"
    write(folder, "good.toml", GOOD)
    write(folder, "broken.toml", "name = 'x'\nduration = [1\n")
    assert main(["check", str(folder)]) == 2
    assert "TOML syntax error" in capsys.readouterr().err


def test_scenario_rejected_by_prepare_exits_2_and_is_an_error_in_junit(tmp_path, capsys):
    inside = GOOD.replace('name = "good"', 'name = "inside"').replace(
        "start = [0.0, 0.0, 0.0]", "start = [1.0, 1.4, 0.0]")
    folder = tmp_path / "lib"
    write(folder, "a_good.toml", GOOD)
    write(folder, "b_inside.toml", inside)
    junit = tmp_path / "r.xml"
    assert main(["check", str(folder), "--junit", str(junit), "--jobs", "1"]) == 2
    captured = capsys.readouterr()
    assert "leader.start: robot 'leader' starts inside obstacle1" in captured.err
    assert "ERROR inside [kinematic]" in captured.out
    root = ET.parse(junit).getroot()
    assert (root.get("tests"), root.get("failures"), root.get("errors")) == ("6", "0", "1")
    err = root.find("testsuite[@name='inside[kinematic]']/testcase[@name='run']/error")
    assert err is not None and err.get("type") == "InvalidScenario"


def test_a_crashing_run_exits_1_and_is_an_error(tmp_path, capsys, monkeypatch):
    import formation_mj.tools.pipeline as pipeline

    def boom(*args, **kwargs):
        raise RuntimeError("simulated crash")

    monkeypatch.setattr(pipeline, "simulate", boom)  # jobs=1 runs in this process
    path = write(tmp_path, "good.toml", GOOD)
    junit = tmp_path / "r.xml"
    assert main(["check", str(path), "--jobs", "1", "--junit", str(junit)]) == 1
    assert "ERROR good [kinematic]: RuntimeError: simulated crash" in capsys.readouterr().out
    err = ET.parse(junit).getroot().find(".//error")
    assert err is not None and err.get("type") == "RunError" and "Traceback" in err.text


def test_parallel_runs_and_the_junit_report(tmp_path, capsys):
    folder = tmp_path / "lib"
    write(folder, "cross.toml", CROSS)
    write(folder / "sub", "good.toml", GOOD.replace('plants = ["kinematic"]',
                                                    'plants = ["mujoco", "kinematic"]'))
    write(folder, "notes.toml", MINIMAL)  # valid, without [expect]: not checked
    junit = tmp_path / "out" / "report.xml"
    assert main(["check", str(folder), "--jobs", "2", "--junit", str(junit)]) == 1
    out = capsys.readouterr().out
    assert "3 run(s)" in out and f"wrote {junit}" in out
    tree = ET.parse(junit)  # well-formed XML with a declaration
    assert junit.read_text().startswith("<?xml")
    root = tree.getroot()
    assert root.tag == "testsuites"
    suites = root.findall("testsuite")
    # input order: files sorted by path, then the plants of each
    assert [s.get("name") for s in suites] == ["cross[mujoco]", "good[mujoco]",
                                               "good[kinematic]"]
    cases = root.findall(".//testcase")
    assert int(root.get("tests")) == len(cases) == 3 + 5 + 5
    failures = root.findall(".//failure")
    assert int(root.get("failures")) == len(failures) == 1 and root.get("errors") == "0"
    fail_case = next(c for c in cases if c.find("failure") is not None)
    assert (fail_case.get("classname"), fail_case.get("name")) == (
        "cross.mujoco", "max_robot_robot_contacts")
    f = fail_case.find("failure")
    assert f.get("message").startswith("limit <= 0, measured ")
    assert "follower1 - follower2  contact, depth" in f.text
    for s in suites:
        assert int(s.get("tests")) == len(s.findall("testcase"))
        assert int(s.get("failures")) == len(s.findall(".//failure"))
        assert float(s.get("time")) > 0
        props = {p.get("name"): p.get("value") for p in s.findall("properties/property")}
        assert props["plant"] in ("mujoco", "kinematic") and props["source"].endswith(".toml")
        assert "expectation" in s.find("system-out").text


def test_plant_option_restricts_the_runs(tmp_path):
    folder = tmp_path / "lib"
    write(folder, "good.toml", GOOD.replace('plants = ["kinematic"]',
                                            'plants = ["mujoco", "kinematic"]'))
    found = discover([folder], plant="kinematic")
    assert [(sc.name, plants) for sc, plants in found] == [("good", ("kinematic",))]
    assert [(sc.name, plants) for sc, plants in discover([folder])] == [
        ("good", ("mujoco", "kinematic"))]


def test_a_file_and_its_folder_are_checked_once(tmp_path):
    folder = tmp_path / "lib"
    path = write(folder, "good.toml", GOOD)
    assert len(discover([path, folder])) == 1


def test_run_checks_in_process_keeps_input_order(tmp_path):
    a = write(tmp_path, "a.toml", GOOD.replace('name = "good"', 'name = "a"'))
    b = write(tmp_path, "b.toml", GOOD.replace('name = "good"', 'name = "b"'))
    seen = []
    results = run_checks(discover([b, a]), jobs=1,
                         progress=lambda r, done, total: seen.append((r.name, done, total)))
    assert [r.name for r in results] == ["b", "a"]
    assert seen == [("b", 1, 2), ("a", 2, 2)]
    assert all(r.passed for r in results)
    assert results[0].job == Job(str(b), "kinematic")
    with pytest.raises(ScenarioError):
        discover([tmp_path / "missing"])
