"""``formation-mj bench --lidar``: the three scans agree, and each is timed."""

from __future__ import annotations

from formation_mj.tools.bench_lidar import lidar_methods


def test_rangefinders_multiray_and_the_analytic_scan_agree():
    (row,) = lidar_methods((3,), (60,), budget_s=0.02, reps=1)
    assert row["n_robots"] == 3 and row["rays"] == 60 and row["n_obstacles"] == 6
    # MuJoCo's rangefinder sensors, its mj_multiRay and the analytic ray-circle scan
    # see the same returns (the chassis' sub-micrometre resting sink aside)
    assert row["same_misses"] and row["hits"] > 10
    assert row["max_range_difference_m"] < 1e-9
    for key in ("bare_period_us", "multiray_us", "analytic_us"):
        assert row[key] > 0.0
    assert row["rangefinder_over_multiray"] == row["rangefinder_extra_us"] / row["multiray_us"]
