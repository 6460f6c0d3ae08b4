"""Careless or hostile input gets one line and the documented exit code (docs/promises.md).

Each test is named after what it protects. The folder rules (what may be
replaced) are in tests/test_output_safety.py; the property-based sweep over
generated documents is tests/test_promises_property.py.
"""

from __future__ import annotations

import errno
import json
import os
import stat
from pathlib import Path

import pytest
from conftest import MINIMAL, SCENARIOS

from formation_mj.cli import main

PAPER = SCENARIOS / "paper.toml"
FAST = ["--no-rrd", "--no-mcap", "--no-figures"]


def one_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


# -- input files that must not be read --------------------------------------------------

def test_a_device_is_refused_without_reading_it(capsys):
    assert main(["run", "/dev/zero"]) == 2
    assert "/dev/zero: cannot read file: not a regular file" in one_line(capsys.readouterr().err)


def test_a_fifo_is_refused_without_blocking(tmp_path, capsys):
    fifo = tmp_path / "scenario.toml"
    os.mkfifo(fifo)
    assert stat.S_ISFIFO(fifo.stat().st_mode)
    assert main(["run", str(fifo)]) == 2
    assert "not a regular file" in one_line(capsys.readouterr().err)


def test_a_huge_file_is_refused(tmp_path, capsys):
    big = tmp_path / "big.toml"
    big.write_text(MINIMAL + "#" * (1 << 20))
    assert main(["run", str(big)]) == 2
    assert "file too large" in one_line(capsys.readouterr().err)


def test_deeply_nested_toml_is_one_line_not_a_recursion_error(tmp_path, capsys):
    deep = tmp_path / "deep.toml"
    deep.write_text(MINIMAL + "x = " + "[" * 3000 + "]" * 3000 + "\n")
    assert main(["run", str(deep)]) == 2
    assert "nested more than 32 levels deep" in one_line(capsys.readouterr().err)
    assert main(["run", str(PAPER), "--set", "duration=" + "[" * 500 + "]" * 500]) == 2
    assert "nested more than 32 levels deep" in one_line(capsys.readouterr().err)


def test_a_binary_file_is_refused(tmp_path, capsys):
    blob = tmp_path / "blob.toml"
    blob.write_bytes(b"\xff\xfe\x00\x01" * 100)
    assert main(["run", str(blob)]) == 2
    assert "not a UTF-8 text file" in one_line(capsys.readouterr().err)


# -- values that pass the type check but would break the run -----------------------------

@pytest.mark.parametrize(("override", "message"), [
    ("duration=1e308", "duration: must be <= 86400 s"),
    ("duration=1e9", "duration: must be <= 86400 s"),
    ("control.control_period=1e-6", "control.control_period: must be >= 0.0001 s"),
    ("path.goal=[1e308, 0.0]", "path.goal[0]: must be within +-10000 m (the world's extent)"),
    ("path.goal=[1e6, 0.0]", "path.goal[0]: must be within +-10000 m"),
    ("path.waypoints=[[0.0, 1e5]]", "path.waypoints[0][1]: must be within +-10000 m"),
    ("obstacles.1.center=[1e308, 0.0]", "obstacles[1].center[0]: must be within"),
    ("obstacles.1.radius=1e6", "obstacles[1].radius: must be <= 1000 m"),
    ("leader.start=[0.0, 0.0, 1e300]", "leader.start[2]: must be within +-1000 rad"),
    ("followers.1.q=-5e3", "followers[1].q: must be within +-1000 m"),
    ("physics.timestep=1e-9", "physics.timestep: must be >= 1e-05 s"),
    ("path.speed=1e9", "path.speed: must be <= 100 m/s"),
    ("leader.wheel_speed_max=1e12", "leader.wheel_speed_max: must be <= 1000 rad/s"),
    ("noise.position_std=1e308", "noise.position_std: must be <= 10 m"),
    ("noise.friction=[0.5, 1e9]", "noise.friction: expected [lo, hi] with"),
    ("name=" + "n" * 300, "name: must be at most 100 characters, got 300"),
])
def test_implausible_values_exit_2_naming_the_key(tmp_path, capsys, override, message):
    out = tmp_path / "o"
    assert main(["run", str(PAPER), "--out", str(out), "--set", override]) == 2
    line = one_line(capsys.readouterr().err)
    assert f"{PAPER}: {message}" in line, line
    assert not out.exists()


def test_too_many_physics_steps_per_control_period_is_refused(capsys):
    code = main(["run", str(PAPER), "--set", "physics.timestep=1e-5",
                 "--set", "control.control_period=0.1"])
    assert code == 2
    assert "physics.timestep: 10000 physics steps per control period" in one_line(
        capsys.readouterr().err)


def test_a_record_too_large_to_allocate_is_refused(capsys):
    code = main(["run", str(PAPER), "--set", "duration=86400",
                 "--set", "control.control_period=0.001", "--set", "physics.timestep=0.001"])
    assert code == 2
    line = one_line(capsys.readouterr().err)
    assert "duration: the run would record 2.59e+08 robot-steps" in line
    assert "shorten the duration or lengthen control.control_period" in line


def test_the_key_path_of_an_error_message_works_in_set(tmp_path, capsys):
    """`followers[1].start` as the messages write it, or `followers.1.start`."""
    for key in ("followers[1].start", "followers.1.start"):
        assert main(["run", str(PAPER), "--set", f"{key}=[1.5, 2.4, 0.0]"]) == 2
        assert "followers[1].start: robot 'follower1' starts inside obstacle1" in one_line(
            capsys.readouterr().err)


# -- where outputs cannot go ------------------------------------------------------------

@pytest.mark.parametrize("where", ["/proc/formation-mj-out", "/sys/formation-mj-out"])
def test_an_output_folder_on_a_pseudo_file_system_is_refused_before_the_run(capsys, where):
    assert main(["run", str(PAPER), "--out", where, "--duration", "0.1"]) == 2
    assert f"{where}: --out: cannot write in" in one_line(capsys.readouterr().err)


def test_an_output_folder_under_a_file_is_refused(tmp_path, capsys):
    (tmp_path / "afile").write_text("x")
    assert main(["run", str(PAPER), "--out", str(tmp_path / "afile" / "o")]) == 2
    assert "afile is not a folder" in one_line(capsys.readouterr().err)
    assert (tmp_path / "afile").read_text() == "x"


def test_a_full_disk_while_writing_is_exit_1_and_the_folder_is_as_it_was(tmp_path, capsys,
                                                                          monkeypatch):
    from formation_mj.sinks import tables

    out = tmp_path / "o"
    assert main(["run", str(PAPER), "--out", str(out), "--duration", "0.2", *FAST]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    capsys.readouterr()

    def full(*args, **kw):
        raise OSError(errno.ENOSPC, "No space left on device", str(out) + ".tmp/x")

    monkeypatch.setattr(tables, "write_timeseries", full)
    assert main(["run", str(PAPER), "--out", str(out), "--duration", "0.3", *FAST]) == 1
    err = capsys.readouterr().err
    assert "could not write the outputs (No space left on device" in err
    assert f"nothing was written, {out} is as it was" in err and "Traceback" not in err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o"]  # no temporary folder left


@pytest.mark.parametrize("argv", [
    ["check", str(PAPER), "--junit", "/proc/report.xml"],
    ["bench", "--quick", "--json", "/proc/bench.json"],
])
def test_report_files_on_a_pseudo_file_system_are_refused_up_front(capsys, argv):
    assert main(argv) == 2
    assert "cannot write in /proc" in one_line(capsys.readouterr().err)


@pytest.mark.parametrize("command", ["sweep", "leaderboard"])
def test_a_bad_scheduler_address_is_exit_2(tmp_path, capsys, command):
    target = "paper-gains" if command == "sweep" else "leaderboard"
    out = tmp_path / "o"
    assert main([command, target, "--scheduler", "bogus://x", "--out", str(out)]) == 2
    assert "--scheduler: cannot connect to bogus://x: unknown address scheme 'bogus'" in \
        one_line(capsys.readouterr().err)
    assert not out.exists()


# -- runs that fail ----------------------------------------------------------------------

def test_a_controller_that_fails_at_reset_is_a_failed_run_with_outputs(tmp_path, capsys,
                                                                        monkeypatch):
    from formation_mj.control.cosic2013.controller import Cosic2013

    def reset(self, setup):
        raise RuntimeError("no such gain")

    monkeypatch.setattr(Cosic2013, "reset", reset)
    out = tmp_path / "o"
    assert main(["run", str(PAPER), "--out", str(out), "--duration", "0.5"]) == 1
    capsys.readouterr()
    m = json.loads((out / "metrics.json").read_text())
    assert not m["completed"] and m["control_steps"] == 0
    assert m["failure"] == "controller 'cosic2013' raised RuntimeError at reset: no such gain"
    assert {"timeseries.parquet", "run.rrd", "run.mcap", "trajectory.png"} <= {
        p.name for p in out.iterdir()}


def test_plot_redraws_a_run_that_failed_at_t0(tmp_path, capsys, monkeypatch):
    from formation_mj.control.cosic2013.controller import Cosic2013

    def step(self, obs, out):
        raise RuntimeError("at once")

    monkeypatch.setattr(Cosic2013, "step", step)
    out = tmp_path / "o"
    assert main(["run", str(PAPER), "--out", str(out), "--no-rrd", "--no-mcap"]) == 1
    first = (out / "trajectory.png").stat().st_size
    (out / "trajectory.png").unlink()
    capsys.readouterr()
    assert main(["plot", str(out)]) == 0
    assert (out / "trajectory.png").stat().st_size > 0 and first > 0


def test_a_failure_message_keeps_its_brackets(tmp_path, capsys, monkeypatch):
    """rich markup must not eat "[nan, nan]" from the summary."""
    from formation_mj.control.cosic2013.controller import Cosic2013

    real = Cosic2013.step

    def step(self, obs, out):
        event = real(self, obs, out)
        if obs.k == 3:
            out.cmd[1] = float("nan")
        return event

    monkeypatch.setattr(Cosic2013, "step", step)
    assert main(["run", str(PAPER), "--out", str(tmp_path / "o"), *FAST]) == 1
    printed = capsys.readouterr().out.replace("\n", " ")
    assert "non-finite wheel command for follower1 ([nan, nan])" in printed


# -- the command line itself -------------------------------------------------------------

@pytest.mark.parametrize("argv", [
    ["run", str(PAPER), "--bogus"],
    ["run", str(PAPER), "--duration", "soon"],
    ["run"],
    ["frobnicate"],
    ["sweep", "paper-gains", "--workers", "1", "--scheduler", "tcp://x:1"],
])
def test_argparse_errors_are_one_line_and_exit_2(capsys, argv):
    with pytest.raises(SystemExit) as done:
        main(argv)
    assert done.value.code == 2
    line = one_line(capsys.readouterr().err)
    assert line.startswith("formation-mj: error: formation-mj") and "--help" in line


def test_an_internal_error_is_one_line_and_the_traceback_on_request(capsys, monkeypatch):
    from formation_mj.scenario import library

    def broken(*a, **k):
        raise ZeroDivisionError("boom")

    monkeypatch.setattr(library, "entries", broken)
    assert main(["scenarios"]) == 1
    line = one_line(capsys.readouterr().err)
    assert line == ("formation-mj: internal error: ZeroDivisionError: boom (this is a bug; "
                    "FORMATION_MJ_DEBUG=1 shows the traceback)")
    monkeypatch.setenv("FORMATION_MJ_DEBUG", "1")
    with pytest.raises(ZeroDivisionError):
        main(["scenarios"])


def test_nothing_outside_the_output_folder_is_touched(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "keep.txt").write_text("mine")
    sc = tmp_path / "s.toml"
    sc.write_text(MINIMAL)
    assert main(["run", str(sc), "--out", "o", "--duration", "0.5"]) == 0
    capsys.readouterr()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.txt", "o", "s.toml"]
    assert (tmp_path / "keep.txt").read_text() == "mine" and sc.read_text() == MINIMAL


def test_a_path_that_does_not_exist_yet_is_created(tmp_path, capsys):
    out = tmp_path / "a" / "b" / "c"
    assert main(["run", str(PAPER), "--out", str(out), "--duration", "0.1", *FAST]) == 0
    capsys.readouterr()
    assert (out / "metrics.json").is_file()
    assert not list(Path(tmp_path).rglob(".formation-mj-probe.*"))
