"""The figures: sizes, content, `formation-mj plot`, and no heavy imports without sinks."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO, SCENARIOS

from formation_mj.cli import main

FIGURES = ("trajectory.png", "states.png", "controls.png")


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("fig") / "paper"
    assert main(["run", str(SCENARIOS / "paper.toml"), "--out", str(out), "--duration", "6",
                 "--no-rrd", "--no-mcap"]) == 0
    return out


def _image(path: Path) -> np.ndarray:
    from PIL import Image

    with Image.open(path) as im:
        assert im.format == "PNG"
        return np.asarray(im.convert("RGB"))


def test_figures_have_the_expected_size_and_content(run_dir):
    from formation_mj.sinks.figures import SIZES_PX

    assert set(SIZES_PX) == set(FIGURES)
    for name in FIGURES:
        img = _image(run_dir / name)
        w, h = SIZES_PX[name]
        assert img.shape == (h, w, 3), name
        # Not blank: a white background with a fair amount of drawing on it.
        ink = (img < 200).any(axis=2).mean()
        assert 0.01 < ink < 0.6, (name, ink)


def _has_colour(img: np.ndarray, rgb: tuple[int, int, int], tol: int = 40) -> int:
    return int((np.abs(img.astype(int) - rgb).sum(axis=2) < tol).sum())


def test_trajectory_draws_obstacles_and_every_robot(run_dir):
    from formation_mj.sinks.shapes import ROBOT_COLORS

    img = _image(run_dir / "trajectory.png")
    assert _has_colour(img, (140, 90, 64), tol=60) > 2000  # obstacle fill
    for rgb in ROBOT_COLORS[:3]:
        assert _has_colour(img, rgb) > 200, rgb


def test_figure_data_from_the_folder_equals_the_run(run_dir):
    """`plot` re-draws from timeseries.parquet: the same data, hence the same PNG bytes."""
    before = {n: (run_dir / n).read_bytes() for n in FIGURES}
    for n in FIGURES:
        (run_dir / n).unlink()
    assert main(["plot", str(run_dir)]) == 0
    for n in FIGURES:
        assert (run_dir / n).read_bytes() == before[n], n
    assert not list(run_dir.glob(".*.tmp"))


def test_snapshots_every_five_seconds(run_dir):
    import json

    from formation_mj.sinks.figures import SNAPSHOT_PERIOD, draw_trajectory, figure_data_from_dir

    d = figure_data_from_dir(run_dir)
    assert d.robot_names == ("leader", "follower1", "follower2")
    fig = draw_trajectory(d)
    ax = fig.axes[0]
    fp = json.loads((run_dir / "metrics.json").read_text())["footprint_radius_m"]
    snaps = [p for p in ax.patches if getattr(p, "radius", None) == pytest.approx(fp)]
    assert SNAPSHOT_PERIOD == 5.0
    assert len(snaps) == 3 * 2  # t = 0 and 5 s for three robots (6 s run)
    dashed = [p for p in ax.patches if p.get_linestyle() == "--"]
    assert len(dashed) == 5  # obstacle + footprint borders
    texts = " ".join(t.get_text() for t in ax.texts)
    assert "0 s" in texts and "5 s" in texts
    assert "paper" in ax.get_title() and "mujoco" in ax.get_title()
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "leader realised" in labels and "reference (robot colour)" in labels


def test_plot_of_a_folder_without_a_run_is_a_usage_error(tmp_path, capsys):
    assert main(["plot", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(tmp_path / "metrics.json") in err[0]


def test_no_figures_flag_and_no_heavy_imports_without_sinks(tmp_path):
    out = tmp_path / "bare"
    code = (
        "import sys\n"
        "from formation_mj.cli import main\n"
        f"rc = main(['run', {str(SCENARIOS / 'paper.toml')!r}, '--out', {str(out)!r},"
        " '--duration', '0.5', '--no-rrd', '--no-mcap', '--no-figures'])\n"
        "heavy = [m for m in ('rerun', 'mcap', 'mcap_protobuf', 'foxglove_schemas_protobuf',"
        " 'matplotlib') if m in sys.modules]\n"
        "print(heavy)\n"
        "sys.exit(rc)\n"
    )
    env = dict(os.environ, PYTHONPATH=str(REPO))
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip().splitlines()[-1] == "[]"
    assert sorted(p.name for p in out.iterdir()) == [".formation-mj.json", "metrics.json",
                                                     "timeseries.parquet"]
