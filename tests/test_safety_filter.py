"""The ``[safety]`` seam and the ``cbf`` filter in the closed loop.

The filter's own numbers (the QP against brute force and other solvers, the
barrier rows against finite differences) are in tests/test_cbf.py; here:
the acceleration limit read from the model against MuJoCo, the recorded
commands against every barrier and box constraint, what the hard library
cases need the filter for, the failure paths, the config errors and the
outputs.
"""

from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq
import pytest
from conftest import SCENARIOS

from formation_mj.cli import main
from formation_mj.metrics import TIMING_KEYS
from formation_mj.safety import CbfFilter, CbfParams
from formation_mj.safety.cbf_filter import Cbf
from formation_mj.scenario import load_scenario
from formation_mj.scenario.validation import Invalid
from formation_mj.simulation import prepare
from formation_mj.simulation.loop import setup_of
from formation_mj.simulation.prepare import _safety_filter
from formation_mj.testing import run_scenario
from formation_mj.tools.expectations import evaluate
from formation_mj.world.plants import make_plant

MIRROR = SCENARIOS / "crossing-mirror.toml"
PAPER = SCENARIOS / "paper.toml"


def contacts(m: dict) -> tuple[int, int]:
    """(robot-robot, robot-obstacle) contact events of a metrics dict."""
    robots = set(m["robots"])
    rr = sum(1 for c in m["contacts"] if c["a"] in robots and c["b"] in robots)
    return rr, len(m["contacts"]) - rr


# -- the actuators, from the model ---------------------------------------------------------

def test_wheel_accel_max_is_what_the_mujoco_wheels_reach():
    """α = 2 τ_max / (sᵀ M s) = 2.4 / (2.2·0.06² + 2·(0.01 + 1.8e-4)) = 84.87 rad/s².

    From rest, a step command of 27 rad/s saturates the velocity servo
    (kv·27 = 135 N m ≫ 1.2 N m), so the wheels accelerate at α less the
    joint damping's share, c ω / J with c = 0.002 N m s/rad and J = sᵀMs / 2
    = 0.01414 kg m² per wheel. Measured over control periods 2-10 (the first
    one holds the wheels' settling on the floor), within 0.5 %.
    """
    plant = make_plant("mujoco", ["leader"], np.zeros((1, 3)), np.array([27.0]),
                       np.zeros((0, 2)), np.zeros(0), 0.002, 0.01)
    a = plant.geometry.wheel_accel_max
    inertia = 2.2 * 0.06**2 + 2 * (0.01 + 1.8e-4)  # sᵀ M s [kg m²]
    assert a == pytest.approx([2.4 / inertia], rel=1e-9)
    speeds = []
    for _ in range(10):
        plant.step(np.array([[27.0, 27.0]]))
        speeds.append(plant.wheel_speeds()[0])
    speeds = np.array(speeds)
    measured = (speeds[9] - speeds[1]) / 0.08
    damping = 0.002 * 0.5 * (speeds[9] + speeds[1]) / (inertia / 2)
    np.testing.assert_allclose(measured, a[0] - damping, rtol=0.005)
    assert np.all(measured < a[0])  # the bound holds


def test_the_ideal_plant_reports_the_robots_own_limit():
    kin = make_plant("kinematic", ["leader"], np.zeros((1, 3)), np.array([15.0]),
                     np.zeros((0, 2)), np.zeros(0), 0.002, 0.01)
    assert kin.geometry.wheel_accel_max == pytest.approx([84.8656], rel=1e-5)


# -- without a filter ----------------------------------------------------------------------

def test_no_filter_is_the_default_and_metrics_say_so():
    r = run_scenario(PAPER, plant="kinematic", duration=1.0)
    m = r.metrics
    assert r.scenario.safety.filter == "none" and r.prepared.safety is None
    assert m["safety"] is None and m["safety_infeasible_steps"] is None
    assert m["safety_us_per_step"] is None and m["controller_us_per_step"] > 0
    assert "cbf_delta" not in r.record.series


# -- in the loop ---------------------------------------------------------------------------

@pytest.fixture(scope="module")
def mirror_kinematic():
    return run_scenario(MIRROR, plant="kinematic", duration=6.0)


def test_every_recorded_command_keeps_every_barrier_and_box(mirror_kinematic):
    """Recompute the rows from the recorded poses and wheel speeds (no noise: the
    poses the filter saw) and check the commands that went to the plant."""
    r = mirror_kinematic
    g = r.prepared.geometry
    h = r.scenario.control.control_period
    check = CbfFilter(r.scenario.safety.config, g.wheel_radius, g.half_track,
                      g.footprint_radius, g.wheel_speed_max, g.obstacle_centers,
                      g.obstacle_radii, h, wheel_accel_max=g.wheel_accel_max)
    s = r.record.series
    pose = np.stack([s["x"], s["y"], s["phi"]], axis=-1)
    wheels = np.stack([s["wheel_left"], s["wheel_right"]], axis=-1)
    cmd = np.stack([s["cmd_left"], s["cmd_right"]], axis=-1)
    box = g.wheel_accel_max[:, None] * h
    worst_row, worst_box, acted = 0.0, 0.0, 0
    for k in range(r.record.steps):
        m = check.rows(pose[k], wheels[k])
        for q in range(m):
            i, j = check.ri[q], check.rj[q]
            val = check.coef[q, :2] @ cmd[k, i]
            if j >= 0:
                val += check.coef[q, 2:] @ cmd[k, j]
            worst_row = max(worst_row, check.rhs[q] - val)
        assert np.all(np.abs(cmd[k]) <= g.wheel_speed_max[:, None] + 1e-12)
        if r.record.series["cbf_active"][k].any():
            acted += 1
            qp = r.record.series["cbf_delta"][k] > 0
            worst_box = max(worst_box, float(np.max((np.abs(cmd[k] - wheels[k]) - box)[qp])))
    assert worst_row <= 1e-6, worst_row
    assert worst_box <= 1e-9, worst_box
    assert acted > 50  # the filter did act in this case
    assert r.metrics["safety_infeasible_steps"] == 0


def test_the_adapter_is_the_engine(mirror_kinematic):
    """One step of the registered filter equals CbfFilter on the same inputs."""
    prep = prepare(load_scenario(MIRROR, plant="kinematic"))
    setup = setup_of(prep)
    from dataclasses import replace

    cbf = Cbf()
    cbf.reset(replace(setup, config=prep.scenario.safety.config))
    g = prep.geometry
    engine = CbfFilter(CbfParams(), g.wheel_radius, g.half_track, g.footprint_radius,
                       g.wheel_speed_max, g.obstacle_centers, g.obstacle_radii, 0.01,
                       wheel_accel_max=g.wheel_accel_max)
    pose = np.array([[0.0, 0.0, 0.0], [0.05, 0.5, -1.2], [0.1, -0.52, 1.3]])
    wheels = np.array([[10.0, 10.0], [20.0, 20.0], [20.0, 19.0]])
    nominal = wheels + 0.4
    from formation_mj.control.interface import Observation

    cmd = nominal.copy()
    signals = np.zeros((2, 3))
    cbf.filter(Observation(0, 0.0, pose, wheels), cmd, signals)
    want = np.empty((3, 2))
    info = engine.filter(pose, nominal, wheels, want)
    assert info.rows_qp > 0 and info.active > 0
    np.testing.assert_array_equal(cmd, want)
    np.testing.assert_allclose(signals[0], np.linalg.norm(cmd - nominal, axis=1), atol=1e-12)
    np.testing.assert_array_equal(signals[1], info.active_per_robot)


def test_the_hard_crossing_needs_the_filter():
    """crossing-mirror on the MuJoCo plant: contacts without the filter, none with it."""
    bare = run_scenario(MIRROR, plant="mujoco", duration=6.0, safety__filter="none")
    safe = run_scenario(MIRROR, plant="mujoco", duration=6.0)
    assert contacts(bare.metrics)[0] > 10
    assert bare.metrics["min_robot_gap_m"] < 0.0
    assert contacts(safe.metrics) == (0, 0)
    assert safe.metrics["min_robot_gap_m"] > 0.1


def test_the_paper_controller_and_orca_take_the_filter_on_every_library_scenario():
    for path in sorted(SCENARIOS.glob("*.toml")):
        for ctrl in ("cosic2013", "orca"):
            sc = load_scenario(path, overrides={"control.controller": ctrl,
                                                "safety.filter": "cbf"})
            assert sc.safety.filter == "cbf" and sc.safety.config == CbfParams(), path


def test_filtered_reruns_are_byte_identical():
    a, b = (run_scenario(MIRROR, plant="mujoco", duration=4.0) for _ in range(2))
    assert a.record.table.tobytes() == b.record.table.tobytes()
    ma, mb = dict(a.metrics), dict(b.metrics)
    for k in TIMING_KEYS:
        ma.pop(k), mb.pop(k)
    assert ma == mb


def test_robots_started_inside_the_margin_are_infeasible_not_a_crash(tmp_path, capsys):
    """A follower 1 cm in front of the leader, facing it (inside 2l + d_s = 0.13 m):
    no command the wheels can reach within a period restores the barrier, so the
    filter relaxes it (slack), counts the steps and the run goes on."""
    text = """
name = "tight"
duration = 1.0
[path]
start = [0.0, 0.0]
goal = [2.0, 0.0]
[leader]
start = [0.0, 0.0, 0.0]
[[followers]]
start = [0.37, 0.0, 3.141592653589793]
p = 0.8
q = 0.0
[safety]
filter = "cbf"
"""
    path = tmp_path / "tight.toml"
    path.write_text(text)
    out = tmp_path / "o"
    code = main(["run", str(path), "--plant", "kinematic", "--no-rrd", "--no-mcap",
                 "--no-figures", "--out", str(out)])
    printed = capsys.readouterr().out
    m = json.loads((out / "metrics.json").read_text())
    assert code == 0 and m["completed"]
    assert m["safety_infeasible_steps"] > 0
    assert m["safety"]["infeasible_steps"] == m["safety_infeasible_steps"]
    assert m["safety"]["max_slack_m_s"] > 1e-5
    assert f"{m['safety_infeasible_steps']} infeasible step(s)" in printed


# -- failures part-way ---------------------------------------------------------------------

def _run_failing(tmp_path, monkeypatch, bad):
    real = Cbf.filter
    calls = {"n": 0}

    def filter_(self, obs, cmd, signals):
        calls["n"] += 1
        real(self, obs, cmd, signals)
        if calls["n"] > 30:
            bad(cmd)

    monkeypatch.setattr(Cbf, "filter", filter_)
    out = tmp_path / "fail"
    code = main(["run", str(MIRROR), "--plant", "kinematic", "--no-rrd", "--no-mcap",
                 "--no-figures", "--out", str(out)])
    return code, json.loads((out / "metrics.json").read_text()), out


def test_a_filter_that_raises_ends_the_run_with_exit_1(tmp_path, monkeypatch, capsys):
    def boom(cmd):
        raise RuntimeError("solver exploded")

    code, m, out = _run_failing(tmp_path, monkeypatch, boom)
    assert code == 1 and not m["completed"] and m["control_steps"] == 30
    assert m["failure"].startswith("safety filter 'cbf' raised RuntimeError: solver exploded")
    assert "control step 30" in m["failure"]
    assert pq.read_table(out / "timeseries.parquet").num_rows == 30 * 3
    assert m["safety"]["steps"] == 31  # the summary is still written
    capsys.readouterr()


def test_a_filter_that_returns_nan_ends_the_run_with_exit_1(tmp_path, monkeypatch, capsys):
    def nan(cmd):
        cmd[2, 1] = np.nan

    code, m, _ = _run_failing(tmp_path, monkeypatch, nan)
    assert code == 1 and m["control_steps"] == 30
    assert m["failure"].startswith("safety filter 'cbf' gave a non-finite wheel command "
                                   "for follower2")
    capsys.readouterr()


# -- bad input -----------------------------------------------------------------------------

@pytest.mark.parametrize(("override", "message"), [
    ("safety.filter=bogus", "safety.filter: unknown safety filter 'bogus' (registered: cbf"),
    ("safety.filter=1", "safety.filter: expected a string"),
    ("safety.cbf.safety_distance=-0.1", "safety.cbf.safety_distance: must be >= 0"),
    ("safety.cbf.gamma=0", "safety.cbf.gamma: must be > 0"),
    ("safety.cbf.gamma=1e9", "safety.cbf.gamma: must be <= 10000"),
    ("safety.cbf.order=3", "safety.cbf.order: must be 1 or 2"),
    ("safety.cbf.pairs=some", "safety.cbf.pairs: must be one of"),
    ("safety.cbf.wheel_accel_max=fast", "safety.cbf.wheel_accel_max: expected a number"),
    ("safety.cbf.solver=cvxpy", "safety.cbf.solver: must be one of"),
    ("safety.cbf.gama=8", "safety.cbf.gama: unknown key"),
    ("safety.cbff.gamma=8", "safety.cbff: unknown key"),
    ("safety.cbf=3", "safety.cbf: expected the table of safety filter 'cbf'"),
])
def test_bad_safety_input_exits_2_naming_the_key(tmp_path, capsys, override, message):
    out = tmp_path / "o"
    code = main(["run", str(PAPER), "--out", str(out), "--set", override])
    err = capsys.readouterr().err
    assert code == 2
    assert message in err, err
    assert "Traceback" not in err
    assert not out.exists()


def test_a_solver_that_is_not_installed_is_a_bad_setting(monkeypatch):
    import importlib.util

    from formation_mj.safety import cbf_filter

    real = importlib.util.find_spec
    monkeypatch.setattr(cbf_filter.importlib.util, "find_spec",
                        lambda name, *a: None if name == "osqp" else real(name, *a))
    with pytest.raises(Invalid) as bad:
        cbf_filter.parse_config({"solver": "osqp"}, "safety.cbf")
    assert bad.value.key == "safety.cbf.solver"
    assert "needs the 'osqp' package" in bad.value.problem
    assert cbf_filter.parse_config({"solver": "clarabel"}, "safety.cbf").solver == "clarabel"


def test_settings_reach_the_filter():
    sc = load_scenario(PAPER, overrides={"safety.filter": "cbf", "safety.cbf.gamma": 4,
                                         "safety.cbf.wheel_accel_max": "none",
                                         "safety.cbf.pairs": "robots"})
    assert sc.safety.config == CbfParams(gamma=4.0, wheel_accel_max=None, pairs="robots")
    # Settings of a filter that is not selected are still checked, and kept.
    sc = load_scenario(PAPER, overrides={"safety.cbf.gamma": 2})
    assert sc.safety.filter == "none" and dict(sc.safety.tables)["cbf"].gamma == 2.0


def test_a_filter_whose_signal_the_controller_declares_is_refused():
    from formation_mj.control.interface import Signal

    class Clash:
        signals = (Signal("cbf_delta", "1", "mine"),)

        def reset(self, setup): ...

        def step(self, obs, out): ...

    sc = load_scenario(PAPER, overrides={"safety.filter": "cbf"})
    with pytest.raises(Invalid) as bad:
        _safety_filter(sc, Clash)
    assert bad.value.key == "safety.filter" and "cbf_delta" in bad.value.problem


# -- expectations, listing, outputs --------------------------------------------------------

def test_the_infeasible_steps_expectation(mirror_kinematic):
    sc = load_scenario(PAPER)
    none = run_scenario(PAPER, plant="kinematic", duration=0.5)
    limits = sc.expect.limits("kinematic")
    lim = [x for x in load_scenario(MIRROR).expect.limits("kinematic")
           if x.key == "max_safety_infeasible_steps"]
    assert lim and not [x for x in limits if x.key == "max_safety_infeasible_steps"]
    row = evaluate(lim, none.metrics)[1]
    assert row.passed and row.measured_text == "n/a (none)"
    row = evaluate(lim, mirror_kinematic.metrics)[1]
    assert row.passed and row.measured == 0


def test_the_controllers_command_lists_the_filter(capsys):
    assert main(["controllers"]) == 0
    out = capsys.readouterr().out
    assert "safety filters" in out
    line = next(ln for ln in out.splitlines() if ln.strip().startswith("cbf "))
    assert "CBF-QP safety filter" in line


def test_filter_signals_reach_every_output(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["run", str(MIRROR), "--plant", "kinematic", "--duration", "2",
                 "--out", str(out)]) == 0
    capsys.readouterr()
    cols = pq.read_table(out / "timeseries.parquet").column_names
    assert "cbf_delta" in cols and "cbf_active" in cols
    m = json.loads((out / "metrics.json").read_text())
    assert m["safety"]["filter"] == "cbf" and m["safety"]["label"].startswith("cbf")
    assert m["safety"]["config"]["gamma"] == 8.0
    assert m["robots"]["follower1"]["max_cbf_delta_rad_s"] > 1.0
    from mcap.reader import make_reader

    with open(out / "run.mcap", "rb") as f:
        meta = {r.name: r.metadata for r in make_reader(f).iter_metadata()}
    signals = json.loads(meta["formation-mj"]["controller_signals"])
    assert signals["cbf_delta"] == "rad/s" and signals["cbf_active"] == "count"
    assert meta["formation-mj"]["safety_filter"] == "cbf"
