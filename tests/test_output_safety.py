"""Nothing lost: an output path never deletes or overwrites what formation-mj did not write.

Every case here used to lose data or crash: ``--out scenarios`` deleted the
scenario library, ``--out SOME_FOLDER`` replaced a folder of unrelated files,
``--out .`` crashed after the simulation, a symlink was replaced by a folder.
"""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import pytest
from conftest import MINIMAL, REPO

from formation_mj.cli import main
from formation_mj.tools.outputs import MARKER, foreign_files

FAST = ["--plant", "kinematic", "--duration", "1", "--no-rrd", "--no-mcap", "--no-figures"]


def snapshot(folder: Path) -> dict[str, bytes]:
    return {p.relative_to(folder).as_posix(): p.read_bytes()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


@pytest.fixture
def scenario(tmp_path: Path) -> Path:
    p = tmp_path / "in" / "mini.toml"
    p.parent.mkdir()
    p.write_text(MINIMAL)
    return p


def test_out_onto_a_folder_of_scenarios_exits_2_and_touches_nothing(scenario, tmp_path,
                                                                   capsys):
    lib = tmp_path / "scenarios"
    lib.mkdir()
    for f in sorted((REPO / "scenarios").glob("*.toml")):
        (lib / f.name).write_bytes(f.read_bytes())
    before = snapshot(lib)
    code = main(["run", str(scenario), "--out", str(lib), *FAST])
    line = one_error_line(capsys)
    assert code == 2
    assert str(lib) in line and "did not write" in line and "corridor.toml" in line
    assert snapshot(lib) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in", "scenarios"]


def test_the_folder_holding_the_input_is_refused_even_with_overwrite(scenario, capsys):
    before = snapshot(scenario.parent)
    code = main(["run", str(scenario), "--out", str(scenario.parent), "--overwrite", *FAST])
    line = one_error_line(capsys)
    assert code == 2 and "contains the input file" in line
    assert snapshot(scenario.parent) == before


def test_a_folder_of_unrelated_files_needs_overwrite(scenario, tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "thesis.tex").write_text("chapter 1")
    (out / "data").mkdir()
    (out / "data" / "raw.csv").write_text("1,2")
    code = main(["run", str(scenario), "--out", str(out), *FAST])
    line = one_error_line(capsys)
    assert code == 2 and "'data/raw.csv'" in line and "--overwrite" in line
    assert (out / "thesis.tex").read_text() == "chapter 1"
    assert main(["run", str(scenario), "--out", str(out), "--overwrite", *FAST]) == 0
    assert not (out / "thesis.tex").exists()
    assert (out / "metrics.json").is_file()


def test_a_previous_run_is_replaced_but_not_once_the_user_added_a_file(scenario, tmp_path,
                                                                       capsys):
    out = tmp_path / "run"
    assert main(["run", str(scenario), "--out", str(out), *FAST]) == 0
    marker = json.loads((out / MARKER).read_text())
    assert marker["kind"] == "run"
    assert sorted(marker["files"]) == ["metrics.json", "timeseries.parquet"]
    assert main(["run", str(scenario), "--out", str(out), *FAST]) == 0
    (out / "notes.md").write_text("my notes")
    capsys.readouterr()
    assert main(["run", str(scenario), "--out", str(out), *FAST]) == 2
    assert "'notes.md'" in one_error_line(capsys)
    assert (out / "notes.md").read_text() == "my notes"


def test_a_run_folder_written_before_markers_is_recognised(scenario, tmp_path):
    out = tmp_path / "old"
    out.mkdir()
    for name in ("metrics.json", "timeseries.parquet", "run.rrd", "trajectory.png"):
        (out / name).write_text("x")
    assert foreign_files(out) == []
    (out / "extra.txt").write_text("x")
    assert foreign_files(out) == ["extra.txt"]


def test_out_dot_is_refused_before_simulating(scenario, tmp_path, monkeypatch, capsys):
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    code = main(["run", str(scenario), "--out", ".", *FAST])
    line = one_error_line(capsys)
    assert code == 2 and "current folder" in line
    assert list(work.iterdir()) == []
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in", "work"]


def test_a_symlink_as_out_keeps_the_link_and_replaces_its_folder(scenario, tmp_path):
    real = tmp_path / "real"
    link = tmp_path / "link"
    link.symlink_to(real, target_is_directory=True)
    for _ in range(2):  # create, then replace
        assert main(["run", str(scenario), "--out", str(link), *FAST]) == 0
        assert link.is_symlink() and os.readlink(link) == str(real)
        assert (real / "metrics.json").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in", "link", "real"]


def test_a_second_sigterm_while_writing_leaves_no_temporary_folder(scenario, tmp_path,
                                                                   monkeypatch):
    """The signal waits for the outputs: they are complete, in place, and the exit is 143."""
    import formation_mj.sinks.tables as tables

    write = tables.write_timeseries

    def write_and_signal(*args, **kwargs):
        os.kill(os.getpid(), signal.SIGTERM)
        write(*args, **kwargs)

    monkeypatch.setattr(tables, "write_timeseries", write_and_signal)
    out = tmp_path / "run"
    assert main(["run", str(scenario), "--out", str(out), *FAST]) == 128 + signal.SIGTERM
    assert (out / "timeseries.parquet").is_file() and (out / MARKER).is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in", "run"]


def test_compare_refuses_a_foreign_folder(scenario, tmp_path, capsys):
    out = tmp_path / "cmp"
    out.mkdir()
    (out / "keep.txt").write_text("x")
    assert main(["compare", str(scenario), "--out", str(out), "--duration", "1"]) == 2
    assert "'keep.txt'" in one_error_line(capsys)
    assert (out / "keep.txt").exists()


def test_sweep_refuses_a_folder_that_is_not_a_sweep(scenario, tmp_path, capsys):
    sweep = tmp_path / "in" / "s.toml"
    sweep.write_text('scenario = "mini.toml"\nplants = ["kinematic"]\n[set]\nduration = 1.0\n')
    out = tmp_path / "notasweep"
    out.mkdir()
    (out / "results.parquet").write_text("someone else's")
    (out / "report.docx").write_text("x")
    assert main(["sweep", str(sweep), "--out", str(out), "--workers", "1"]) == 2
    assert "'report.docx'" in one_error_line(capsys)
    assert (out / "results.parquet").read_text() == "someone else's"


@pytest.mark.parametrize("kind", ["foreign file", "folder", "missing parent is a file"])
def test_check_junit_is_checked_before_anything_runs(tmp_path, capsys, kind):
    if kind == "foreign file":
        target = tmp_path / "report.xml"
        target.write_text("<mine/>")
    elif kind == "folder":
        target = tmp_path / "dir"
        target.mkdir()
    else:
        (tmp_path / "afile").write_text("x")
        target = tmp_path / "afile" / "r.xml"
    code = main(["check", str(REPO / "scenarios" / "paper.toml"), "--junit", str(target)])
    line = one_error_line(capsys)
    assert code == 2 and "--junit" in line
    assert capsys.readouterr().out == ""  # nothing ran
    if kind == "foreign file":
        assert target.read_text() == "<mine/>"


def test_bench_json_to_an_unwritable_place_exits_2_at_once(tmp_path, capsys):
    (tmp_path / "afile").write_text("x")
    code = main(["bench", "--quick", "--json", str(tmp_path / "afile" / "b.json")])
    line = one_error_line(capsys)
    assert code == 2 and "--json" in line and "not a folder" in line
