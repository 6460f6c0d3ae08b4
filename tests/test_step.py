"""The compiled control step equals the same step composed from the modules' APIs.

``reference_simulate`` is the closed loop written out in Python from the
public functions of every controller module (eqs. 2-11: ``slot_poses``,
``nearest_obstacle``, ``nearest_robot``, ``scheduled_kp``, ``ttc``, the fuzzy
controllers' ``evaluate``, ``cc_weights``, ``combine``, ``saturate``,
``integrate_error``, ``FormationSwitch.update``), one numpy call at a time, as
the loop was before it was compiled. ``simulate`` must record the same run.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import SCENARIOS

from formation_mj.control.cosic2013.combined import cc_weights, combine, saturate
from formation_mj.control.cosic2013.fuzzy import ObstacleFuzzy, VehicleFuzzy
from formation_mj.control.cosic2013.params import Cosic2013Config
from formation_mj.control.cosic2013.ttc import integrate_error, scheduled_kp, ttc
from formation_mj.control.neighbours import nearest_obstacle, nearest_robot
from formation_mj.control.references import LeaderPath, slot_poses
from formation_mj.control.switching import FormationSwitch
from formation_mj.scenario import load_scenario
from formation_mj.simulation import Prepared, Record, prepare, simulate
from formation_mj.world.geometry import ObstacleIndex, wrap_angle


def gain_rows(sc, g) -> tuple[dict[str, np.ndarray], object, object]:
    """Per-robot gain arrays (row 0 the leader) and the leader's / followers' gains."""
    cfg = sc.control.config or Cosic2013Config()
    lg, fg = cfg.gains(float(g.wheel_radius[0]), float(g.half_track[0]))
    nf = g.n_robots - 1

    def row(leader: float, follower: float) -> np.ndarray:
        return np.array([leader] + [follower] * nf, dtype=float)

    return {
        "ti": row(lg.ti, fg.ti), "k": row(lg.k, fg.k), "d0": row(lg.d0, fg.d0),
        "a_v": row(lg.a_v, fg.a_v), "a_phi": row(lg.a_phi, fg.a_phi),
        "k_oac": row(lg.k_oac, fg.k_oac), "k_vac": row(0.0, fg.k_vac),
        "k1_min": row(lg.k1_min, fg.k1_min), "k2_max": row(lg.k2_max, fg.k2_max),
        "k3_max": row(0.0, fg.k3_max), "d_ko": row(lg.d_ko, fg.d_ko),
        "d_kv": row(1.0, fg.d_kv),
    }, lg, fg


def reference_simulate(prep: Prepared) -> Record:
    sc, plant, traj = prep.scenario, prep.plant, prep.trajectory
    g = plant.geometry
    n, nf = g.n_robots, g.n_robots - 1
    h = sc.control.control_period
    steps = sc.n_steps
    gains, lg, fg = gain_rows(sc, g)
    fp = g.footprint_radius
    oac_leader = ObstacleFuzzy(lg.d_ko)
    oac_followers = ObstacleFuzzy(fg.d_ko)
    vac = VehicleFuzzy(fg.d_kv)
    index = ObstacleIndex(g.obstacle_centers, g.obstacle_radii)
    rec = Record.allocate(steps, n, ("k1", "k2", "k3", "kp", "dw_oac", "dw_vac", "convoy"),
                          ("formation", "ramp", "convoy"))
    ser = rec.series
    pose = plant.poses()
    path = LeaderPath(pose[0], capacity=steps + 1)
    p_form = np.array([f.p for f in sc.followers], dtype=float)
    q_form = np.array([f.q for f in sc.followers], dtype=float)
    sw = sc.switching
    switch = FormationSwitch(
        p_form, q_form, fp[1:], g.obstacle_centers, g.obstacle_radii, sw.convoy_spacing,
        sw.ramp_distance, sw.margin, sw.lookahead, sw.hold_distance, traj.path.s,
        traj.path.xy, traj.path.heading, enabled=sw.enabled)
    switch.check_start(pose[0, :2], float(pose[0, 2]))
    t_all = np.arange(steps) * h
    lead_xy, lead_phi, lead_vel = traj.sample(t_all)
    lead_sigma = traj.s_at(t_all)
    e_int = np.zeros((n, 2))
    kp = np.full(n, lg.kp)
    prev_pose = pose.copy()
    prev_ref = None
    for k in range(steps):
        pose = plant.poses()
        wheels = plant.wheel_speeds()
        path.append(pose[0])
        obs = nearest_obstacle(pose, fp, g.obstacle_centers, g.obstacle_radii, index)
        ref_xy, ref_phi = np.empty((n, 2)), np.empty(n)
        ref_xy[0], ref_phi[0] = lead_xy[k], lead_phi[k]
        state = switch.update(pose[0, :2], float(pose[0, 2]), path.length,
                              float(lead_sigma[k]), float(obs.gap[0] + fp[0]))
        if state.switched:
            rec.mode_switches.append({"t": round(k * h, 9), "to": state.mode})
        both_xy, both_phi = slot_poses(path, np.concatenate((state.p, p_form)),
                                       np.concatenate((state.q, q_form)))
        ref_xy[1:], ref_phi[1:] = both_xy[:nf], both_phi[:nf]
        v_ref = np.empty((n, 2))
        v_ref[0] = lead_vel[k]
        v_ref[1:] = 0.0 if prev_ref is None else (ref_xy[1:] - prev_ref) / h
        prev_ref = ref_xy[1:].copy()
        vel = (pose[:, :2] - prev_pose[:, :2]) / h
        prev_pose = pose
        veh = nearest_robot(pose, vel, fp)
        d_tv = veh.gap.copy()
        d_tv[0] = np.inf
        kp[1:] = scheduled_kp(np.minimum(obs.gap[1:], veh.gap[1:]), fg.kp_min, fg.kp_max,
                              fg.d_c1, fg.d_c2)
        out = ttc(pose, ref_xy, ref_phi, v_ref, e_int, kp, gains["ti"], gains["k"],
                  gains["d0"], gains["a_v"], gains["a_phi"], h)
        dw_oac, dw_vac = np.zeros(n), np.zeros(n)
        if obs.gap[0] < gains["d_ko"][0]:
            dw_oac[0] = oac_leader.evaluate(obs.gap[:1], obs.bearing[:1])[0]
        fol = np.flatnonzero(obs.gap[1:] < gains["d_ko"][1:]) + 1
        if fol.size:
            dw_oac[fol] = oac_followers.evaluate(obs.gap[fol], obs.bearing[fol])
        close = np.flatnonzero(d_tv < gains["d_kv"])
        if close.size:
            dw_vac[close] = vac.evaluate(veh.gap[close], veh.bearing[close],
                                         veh.closing_velocity[close])
        dw_oac *= gains["k_oac"]
        dw_vac *= gains["k_vac"]
        k1, k2, k3 = cc_weights(obs.gap, d_tv, gains["k1_min"], gains["k2_max"],
                                gains["k3_max"], gains["d_ko"], gains["d_kv"])
        w_l, w_r = combine(out.w_left, out.w_right, dw_oac, dw_vac, k1, k2, k3)
        w_l, w_r, sat = saturate(w_l, w_r, g.wheel_speed_max, sc.control.config.saturation)
        e_int = integrate_error(e_int, out, sat, h)
        rec.t[k] = k * h
        for name, val in (
            ("x", pose[:, 0]), ("y", pose[:, 1]), ("phi", pose[:, 2]),
            ("ref_x", ref_xy[:, 0]), ("ref_y", ref_xy[:, 1]), ("ref_phi", wrap_angle(ref_phi)),
            ("cmd_left", w_l), ("cmd_right", w_r), ("wheel_left", wheels[:, 0]),
            ("wheel_right", wheels[:, 1]), ("k1", k1), ("k2", k2), ("k3", k3),
            ("kp", kp), ("dw_oac", dw_oac), ("dw_vac", dw_vac),
            ("tracking_error", np.hypot(out.error[:, 0], out.error[:, 1])),
            ("d_to", obs.gap), ("d_tv", veh.gap),
        ):
            ser[name][k] = val
        ser["formation_x"][k, 1:] = both_xy[nf:, 0]
        ser["formation_y"][k, 1:] = both_xy[nf:, 1]
        ser["formation_x"][k, 0], ser["formation_y"][k, 0] = pose[0, 0], pose[0, 1]
        rec.saturated[k] = sat
        ser["convoy"][k] = state.lam
        rec.mode[k] = 0 if state.lam <= 0.0 else 2 if state.lam >= 1.0 else 1
        plant.step(np.stack([w_l, w_r], axis=1))
        rec.steps = k + 1
    return rec


@pytest.mark.parametrize(("plant", "duration"), [("kinematic", 45.0), ("mujoco", 12.0)])
def test_compiled_step_equals_the_composed_reference(plant: str, duration: float) -> None:
    """The paper scenario through the convoy switch: every recorded series agrees."""
    sc = load_scenario(SCENARIOS / "paper.toml",
                       overrides={"plant": plant, "duration": duration})
    ref = reference_simulate(prepare(sc))
    got = simulate(prepare(sc))
    assert got.steps == ref.steps == sc.n_steps
    assert got.mode_switches == ref.mode_switches
    assert got.mode_switches  # the run passes the gate: the switching is exercised
    np.testing.assert_array_equal(got.saturated, ref.saturated)
    np.testing.assert_array_equal(got.mode, ref.mode)
    for name, series in ref.series.items():
        np.testing.assert_allclose(got.series[name], series, rtol=0, atol=1e-9, err_msg=name)
    # The fuzzy controllers and the VAC really acted in this run.
    assert np.abs(got.series["dw_oac"]).max() > 0.1
    assert np.abs(got.series["dw_vac"][:, 1:]).max() > 0.01


def test_with_pose_noise_the_record_holds_the_truth() -> None:
    """The controllers see noisy poses; the recorded error and gaps are the true ones."""
    sc = load_scenario(SCENARIOS / "paper.toml", overrides={
        "plant": "kinematic", "duration": 6.0, "noise.position_std": 0.002})
    prep = prepare(sc)
    rec = simulate(prep)
    g = prep.geometry
    s = rec.series
    err = np.hypot(s["ref_x"] - s["x"], s["ref_y"] - s["y"])
    np.testing.assert_allclose(s["tracking_error"], err, rtol=0, atol=1e-12)
    index = ObstacleIndex(g.obstacle_centers, g.obstacle_radii)
    for k in range(0, rec.steps, 50):
        pose = np.column_stack([s["x"][k], s["y"][k], s["phi"][k]])
        truth = nearest_obstacle(pose, g.footprint_radius, g.obstacle_centers,
                                 g.obstacle_radii, index)
        np.testing.assert_array_equal(s["d_to"][k], truth.gap)
        robots = nearest_robot(pose, np.zeros((g.n_robots, 2)), g.footprint_radius)
        np.testing.assert_array_equal(s["d_tv"][k], robots.gap)
    # ... and the controllers did see something else: the noise-free run differs.
    clean = simulate(prepare(load_scenario(SCENARIOS / "paper.toml", overrides={
        "plant": "kinematic", "duration": 6.0})))
    assert np.abs(clean.series["cmd_left"] - s["cmd_left"]).max() > 0.01
