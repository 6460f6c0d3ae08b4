"""``formation-mj compare``: the report's numbers against the two runs' outputs."""

from __future__ import annotations

import json
import re

import numpy as np
import pyarrow.parquet as pq
import pytest
from conftest import SCENARIOS

from formation_mj.cli import main
from formation_mj.tools.compare import ORDER, ROBOT_METRICS, path_difference, point_to_polyline


def _brute_polyline(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    a, b = poly[:-1], poly[1:]
    ab = b - a
    ap = points[:, None, :] - a[None]
    t = np.clip((ap * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-300), 0.0, 1.0)
    return np.sqrt(((ap - t[..., None] * ab) ** 2).sum(-1)).min(-1)


def _positions(folder, names):
    t = pq.read_table(folder / "timeseries.parquet").to_pydict()
    robot = np.array([str(r) for r in t["robot"]])
    x, y = np.array(t["x"]), np.array(t["y"])
    return {n: np.stack([x[robot == n], y[robot == n]], axis=1) for n in names}


@pytest.fixture(scope="module")
def compared(tmp_path_factory):
    out = tmp_path_factory.mktemp("compare") / "cmp"
    # 6 s: the followers converge, the convoy switch happens, follower1 nears obstacle 1.
    code = main(["compare", str(SCENARIOS / "paper.toml"), "--out", str(out),
                 "--duration", "6", "--seed", "2", "--set", "noise.position_std=0.002"])
    assert code == 0
    return out


def test_outputs_written(compared):
    for f in ("compare.md", "compare.json", "compare.png", "mujoco/metrics.json",
              "mujoco/timeseries.parquet", "kinematic/metrics.json",
              "kinematic/timeseries.parquet"):
        assert (compared / f).is_file(), f
    assert (compared / "compare.png").read_bytes()[:4] == b"\x89PNG"
    for plant in ORDER:
        m = json.loads((compared / plant / "metrics.json").read_text())
        assert m["plant"] == plant and m["seed"] == 2 and m["sim_time_s"] == pytest.approx(6.0)


def test_report_numbers_equal_the_recomputed_ones(compared):
    numbers = json.loads((compared / "compare.json").read_text())
    metrics = {p: json.loads((compared / p / "metrics.json").read_text()) for p in ORDER}
    names = list(metrics["mujoco"]["robots"])
    assert list(numbers["robots"]) == names
    xy = {p: _positions(compared / p, names) for p in ORDER}
    md = (compared / "compare.md").read_text()
    for name in names:
        e = numbers["robots"][name]
        a, b = xy["mujoco"][name], xy["kinematic"][name]
        assert len(a) == len(b) == e["steps"] == 600
        d = np.hypot(*(a - b).T)
        assert e["path_rms_m"] == pytest.approx(np.sqrt(np.mean(d**2)), rel=1e-12)
        assert e["path_max_m"] == pytest.approx(d.max(), rel=1e-12)
        assert e["path_final_m"] == pytest.approx(d[-1], rel=1e-12)
        shape = np.concatenate([_brute_polyline(a, b), _brute_polyline(b, a)])
        assert e["shape_rms_m"] == pytest.approx(np.sqrt(np.mean(shape**2)), rel=1e-9)
        assert 0 < e["shape_rms_m"] <= e["path_rms_m"]
        for p in ORDER:
            m = metrics[p]["robots"][name]
            for k in ROBOT_METRICS:
                assert e[p][k] == m.get(k), (name, p, k)
            assert e[p]["contacts"] == sum(
                1 for ev in metrics[p]["contacts"] if name in (ev["a"], ev["b"]))
        # The markdown rows carry the same numbers (4 decimals, saturation in %).
        row = next(line for line in md.splitlines() if line.startswith(f"| {name} | {e['steps']}"))
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert cells[2:] == [f"{e[k]:.4f}" for k in ("path_rms_m", "path_max_m",
                                                     "path_final_m", "shape_rms_m")]
        row = [line for line in md.splitlines() if line.startswith(f"| {name} |")][1]
        cells = [c.strip() for c in row.strip("|").split("|")]
        mm, mk = metrics["mujoco"]["robots"][name], metrics["kinematic"]["robots"][name]
        assert cells[1] == f"{mm['rms_tracking_error_m']:.4f}"
        assert cells[2] == f"{mk['rms_tracking_error_m']:.4f}"
        assert cells[7] == f"{100 * mm['saturation_fraction']:.1f} %"
        assert cells[8] == f"{100 * mk['saturation_fraction']:.1f} %"
        if name != "leader":
            assert cells[3] == f"{mm['rms_formation_error_m']:.4f}"
            assert cells[4] == f"{mk['rms_formation_error_m']:.4f}"
    for p in ORDER:
        assert numbers["runs"][p]["contacts"] == len(metrics[p]["contacts"])
    assert re.search(r"\| contact events \| \d+ \| \d+ \|", md)


def test_path_difference_separates_lag_from_shape():
    # Two straight paths 0.1 m apart, the second 0.05 m behind along x.
    x = np.linspace(0.0, 1.0, 101)
    a = np.stack([x, np.zeros_like(x)], axis=1)
    b = np.stack([x - 0.05, np.full_like(x, 0.1)], axis=1)
    r = path_difference(a, b)
    assert r["steps"] == 101
    assert r["path_rms_m"] == pytest.approx(np.hypot(0.05, 0.1))
    assert r["path_final_m"] == pytest.approx(np.hypot(0.05, 0.1))
    # Shape: 0.1 everywhere except the 5 samples of each end beyond the other path.
    assert 0.1 <= r["shape_rms_m"] < np.hypot(0.05, 0.1)
    rng = np.random.default_rng(0)
    poly = np.cumsum(rng.normal(size=(400, 2)) * 0.02, axis=0)
    poly = np.concatenate([poly, np.repeat(poly[-1:], 50, axis=0)])
    pts = poly[::2] + rng.normal(size=(225, 2)) * 0.05
    assert np.allclose(point_to_polyline(pts, poly), _brute_polyline(pts, poly), atol=1e-12)


def test_invalid_scenario_exits_2_and_writes_nothing(write_scenario, tmp_path, capsys):
    out = tmp_path / "cmp"
    code = main(["compare", str(write_scenario()), "--out", str(out),
                 "--set", "control.followers.k_oac=-1"])
    assert code == 2
    assert "control.followers.k_oac: must be >= 0" in capsys.readouterr().err
    assert not out.exists()
