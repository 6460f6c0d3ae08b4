"""The sensing layer in the loop: its keys, its sensors, and what it must hold on the paper.

The acceptance numbers (README "Sensing, estimation, communication"): the
paper scenario with 5 mm pose fixes at 100 Hz reaches the goal without a
robot-robot contact when an EKF runs, and with hundreds of them when it
does not; with the OAC on a 180-ray scan it reaches the goal without a
contact.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import MINIMAL, SCENARIOS

from formation_mj.cli import main
from formation_mj.scenario import ScenarioError, load_scenario
from formation_mj.simulation import prepare, simulate
from formation_mj.testing import run_scenario

PAPER = SCENARIOS / "paper.toml"
FIX_5MM = {"sensing.pose.std_m": 0.005, "sensing.pose.rate_hz": 100}


@pytest.mark.parametrize(("extra", "key", "words"), [
    ("[sensing.pose]\nrate_hz = 0\n", "sensing.pose.rate_hz", "must be > 0"),
    ("[sensing.pose]\nrate_hz = -5\n", "sensing.pose.rate_hz", "must be > 0"),
    ("[sensing.pose]\nrate_hz = 30\n", "sensing.pose.rate_hz", "not a whole number"),
    ("[sensing.pose]\nrate_hz = 1000\n", "sensing.pose.rate_hz", "faster than the control"),
    ("[sensing.pose]\nrate_hz = 1e-300\n", "sensing.pose.rate_hz", "slower than one per"),
    ("[sensing]\nneighbours = \"comms\"\n[comms]\nrate_hz = 1e-9\n", "comms.rate_hz",
     "slower than one per"),
    ("[sensing.pose]\nlatency_s = 0.015\n", "sensing.pose.latency_s", "not a whole number"),
    ("[actuation]\nlatency_s = 0.013\n", "actuation.latency_s", "not a whole number"),
    ("[actuation]\nlatency_s = -0.01\n", "actuation.latency_s", "must be >= 0"),
    ("[sensing]\nneighbours = \"comms\"\n[comms]\nloss = 1.5\n", "comms.loss", "[0, 1]"),
    ("[sensing]\nneighbours = \"comms\"\n[comms]\nloss = -0.1\n", "comms.loss", "[0, 1]"),
    ("[sensing]\nneighbours = \"comms\"\n[comms]\nrate_hz = 0\n", "comms.rate_hz",
     "must be > 0"),
    ("[sensing]\nneighbours = \"comms\"\n[comms]\nlatency_s = 0.025\n", "comms.latency_s",
     "not a whole number"),
    ("[sensing.lidar]\nrays = 0\n", "sensing.lidar.rays", "must be in 1.."),
    ("[sensing.lidar]\nrays = 1.5\n", "sensing.lidar.rays", "expected an integer"),
    ("[sensing.lidar]\ndropout = 2\n", "sensing.lidar.dropout", "[0, 1]"),
    ("[sensing]\nestimator = \"ukf\"\n", "sensing.estimator", "one of"),
    ("[sensing.gyro]\nstd = 0.1\n", "sensing.gyro.std", "unknown key"),
    ("[comms]\nrate_hz = 20\n", "comms", "neighbours"),
    ("[sensing.pose]\nstd_m = 0.01\n[noise]\nposition_std = 0.01\n", "noise.position_std",
     "sensing.pose"),
])
def test_bad_sensing_keys(write_scenario, extra, key, words):
    with pytest.raises(ScenarioError) as info:
        load_scenario(write_scenario(MINIMAL + extra))
    assert info.value.key == key, info.value
    assert words in info.value.problem, info.value.problem


def test_bad_key_is_one_line_and_exit_2(write_scenario, capsys):
    path = write_scenario(MINIMAL + "[sensing.lidar]\nrays = 0\n")
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "sensing.lidar.rays" in err[0] and str(path) in err[0]


def test_a_controller_that_does_not_read_the_scan_is_refused(write_scenario):
    path = write_scenario(MINIMAL + "[control]\ncontroller = \"orca\"\n"
                          "[sensing]\nobstacles = \"lidar\"\n")
    with pytest.raises(ScenarioError) as info:
        prepare(load_scenario(path))
    assert info.value.key == "sensing.obstacles" and "orca" in info.value.problem


def test_set_reaches_the_sensing_keys(write_scenario):
    sc = load_scenario(write_scenario(MINIMAL), overrides={
        "sensing.estimator": "ekf", "sensing.pose.rate_hz": 50, "sensing.lidar.rays": 90,
        "actuation.latency_s": 0.02})
    assert sc.sensing.estimator == "ekf" and sc.sensing.pose.rate_hz == 50
    assert sc.sensing.lidar.rays == 90 and sc.actuation.latency_s == 0.02


def test_older_noise_keys_are_the_pose_fixes(write_scenario):
    """``[noise] position_std`` is ``[sensing.pose] std_m`` with a fix every step:
    the same draws, the same run, bit for bit."""
    old = simulate(prepare(load_scenario(write_scenario(
        MINIMAL + "[noise]\nposition_std = 0.003\nheading_std = 0.002\n"), plant="kinematic")))
    new = simulate(prepare(load_scenario(write_scenario(
        MINIMAL + "[sensing.pose]\nstd_m = 0.003\nheading_std_rad = 0.002\n"),
        plant="kinematic")))
    for key in ("x", "y", "phi", "cmd_left", "cmd_right", "pose_error"):
        np.testing.assert_array_equal(old.series[key], new.series[key])


def test_an_empty_sensing_table_is_the_ideal_run(write_scenario):
    plain = simulate(prepare(load_scenario(write_scenario(MINIMAL))))
    empty = simulate(prepare(load_scenario(write_scenario(
        MINIMAL + "[sensing]\nestimator = \"none\"\n[actuation]\nlatency_s = 0.0\n"))))
    assert set(plain.series) == set(empty.series)
    for key, col in plain.series.items():
        np.testing.assert_array_equal(col, empty.series[key])


def test_actuation_latency_delays_the_commands_exactly(write_scenario):
    """On the ideal plant the wheels take the command at once: with a 50 ms latency
    the wheels turn at step k's start at the command of step k - 6 (the record
    holds the wheel speed before step k's command is applied; zero before)."""
    sc = load_scenario(write_scenario(MINIMAL + "[actuation]\nlatency_s = 0.05\n"),
                       plant="kinematic")
    rec = simulate(prepare(sc)).trimmed()
    cmd, wheel = rec.series["cmd_left"], rec.series["wheel_left"]
    delay = round(0.05 / sc.control.control_period)
    assert delay == 5
    np.testing.assert_array_equal(wheel[:delay + 1], 0.0)
    np.testing.assert_allclose(wheel[delay + 1:], cmd[:-delay - 1], rtol=0, atol=1e-12)
    assert np.abs(cmd[:-delay - 1]).max() > 1.0


def test_model_sensors_read_the_state(write_scenario):
    """Encoders are the wheel hinge angles, the gyro's z the yaw rate, on the MuJoCo
    plant (the ideal plant: the next test)."""
    prep = prepare(load_scenario(write_scenario(MINIMAL)))
    plant = prep.plant
    plant.enable_sensors()
    cmd = np.array([[4.0, 6.0], [-3.0, 5.0]])
    for _ in range(30):
        plant.step(cmd)
    m = plant.model
    adr = [[m.jnt_qposadr[m.joint(f"{robot}/{side}_wheel").id] for side in ("left", "right")]
           for robot in ("leader", "follower1")]
    angles = plant.wheel_angles()
    # computed before the last physics step: within one timestep of motion
    np.testing.assert_allclose(angles, plant.data.qpos[np.array(adr)], rtol=0,
                               atol=sc_timestep(prep) * 27)
    assert np.abs(angles).max() > 0.5
    r, b = prep.geometry.wheel_radius, prep.geometry.half_track
    w = plant.wheel_speeds()
    expected = r / (2 * b) * (w[:, 1] - w[:, 0])
    np.testing.assert_allclose(plant.yaw_rates(), expected, rtol=0.05, atol=0.02)


def sc_timestep(prep) -> float:
    return prep.scenario.physics.timestep


def _paper(seed: int | None, **settings):
    over = {"plant": "mujoco", **settings}
    if seed is not None:
        over["seed"] = seed
    return run_scenario(PAPER, overrides=over)


@pytest.fixture(scope="module")
def noiseless():
    return _paper(None)


@pytest.mark.parametrize("seed", range(5))
def test_ekf_on_5mm_fixes_holds_the_paper(noiseless, seed):
    res = _paper(seed, **FIX_5MM, **{"sensing.estimator": "ekf"})
    m = res.metrics
    assert m["reached_goal"]
    assert res.robot_robot_events == []
    for name, entry in m["robots"].items():
        ref = noiseless.metrics["robots"][name]["rms_tracking_error_m"]
        assert entry["rms_tracking_error_m"] <= 1.5 * ref, name
        # the estimate, not the raw 5 mm fix (about 7 mm RMS in the plane)
        assert entry["rms_pose_error_m"] < 0.003, name
    assert m["sensing"]["pose_fixes_taken"] == m["control_steps"]


def test_without_an_estimator_the_raw_fixes_still_break_the_paper():
    res = _paper(0, **FIX_5MM)
    assert len(res.robot_robot_events) > 50
    assert res.metrics["robots"]["follower1"]["rms_pose_error_m"] == pytest.approx(
        0.005 * np.sqrt(2), rel=0.1)


def test_lidar_obstacles_hold_the_paper():
    res = _paper(0, **{"sensing.obstacles": "lidar", "sensing.lidar.rays": 180,
                       "sensing.lidar.std_m": 0.01})
    assert res.metrics["reached_goal"]
    assert res.events == []
    # the scan's gap is eq. (6)'s gap to within a ray's spacing and the range noise
    gap = res.record.trimmed().series["scan_gap"]
    d_to = res.record.trimmed().series["d_to"]
    seen = np.isfinite(gap) & (d_to < 1.0)
    assert seen.mean() > 0.2
    assert np.abs(gap[seen] - d_to[seen]).max() < 0.05
    assert len(res.record.scans) >= 370  # one every 0.1 s, kept for review


def test_ideal_plant_sensors_integrate_the_commands(write_scenario):
    prep = prepare(load_scenario(write_scenario(MINIMAL), plant="kinematic"))
    plant, g = prep.plant, prep.geometry
    cmd = np.array([[4.0, 6.0], [-3.0, 30.0]])  # 30 is clipped to 27
    for _ in range(30):
        plant.step(cmd)
    applied = np.clip(cmd, -g.wheel_speed_max[:, None], g.wheel_speed_max[:, None])
    h = prep.scenario.control.control_period
    np.testing.assert_allclose(plant.wheel_angles(), 30 * h * applied, rtol=1e-12)
    r, b = g.wheel_radius, g.half_track
    np.testing.assert_allclose(plant.yaw_rates(), r / (2 * b) * (applied[:, 1] - applied[:, 0]),
                               rtol=1e-12)


def test_a_scan_too_large_to_keep_is_refused(write_scenario):
    """The kept scans (every 0.1 s) are bounded like the record: exit 2 naming the key."""
    with pytest.raises(ScenarioError) as info:
        load_scenario(write_scenario(MINIMAL.replace("duration = 4.0", "duration = 40000.0")
                                     + "[sensing]\nobstacles = \"lidar\"\n"
                                     "[sensing.lidar]\nrays = 100\n"))
    assert info.value.key == "sensing.lidar.rays" and "scan ranges" in info.value.problem
