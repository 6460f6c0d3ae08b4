"""``formation-mj bench --quick``: every key is there and the fuzzy agreement holds.

No wall-time threshold here: speed is what the benchmark reports (README
"Performance"), not something a test on a shared machine can assert.
"""

import json

from formation_mj.cli import main

KEYS = {
    "bare_physics_s", "closed_loop_s", "closed_loop_over_bare", "with_sinks_over_bare",
    "figures_s", "real_time_factor", "fuzzy_per_eval_us", "skfuzzy_per_eval_us",
    "fuzzy_speedup_vs_skfuzzy", "fuzzy_max_abs_diff", "scaling", "peak_rss_mb", "jit_warmup_s",
    "controllers",
}


def test_quick_bench_writes_every_key(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert main(["bench", "--quick", "--json", str(out)]) == 0
    r = json.loads(out.read_text())
    assert KEYS <= set(r)
    assert r["fuzzy_max_abs_diff"] <= 1e-9
    assert r["fuzzy_inputs"] >= 1000
    for key in KEYS - {"scaling", "controllers"}:
        assert r[key] > 0, key
    assert r["closed_loop_over_bare"] == r["closed_loop_s"] / r["bare_physics_s"]
    assert [s["n_robots"] for s in r["scaling"]] == [3, 10]
    for s in r["scaling"]:
        assert s["n_obstacles"] == 2 * s["n_robots"]
        assert s["ratio"] == s["closed_loop_s"] / s["bare_s"]
    # One line per registered controller, the built-in one first.
    from formation_mj.scenario.registry import names

    assert [c["controller"] for c in r["controllers"]] == list(names())
    first = r["controllers"][0]
    assert first["controller"] == "cosic2013" and first["controller_us_per_step"] > 0
    assert first["over_bare"] == first["closed_loop_s"] / r["bare_physics_s"]
    sensing = r["sensing"]
    assert [(v["case"], v["scenario"]) for v in sensing] == [
        ("ekf_comms", "paper"), ("ekf_comms", "N=10"), ("lidar180", "paper"),
        ("lidar180", "N=10")]
    for v in sensing:
        assert v["ratio_spread"][0] <= v["ratio"] <= v["ratio_spread"][1]
        assert v["sensing_us_per_step"] > 0 and v["target"] in (2.5, 3.5)
    out = capsys.readouterr().out
    assert "closed_loop_over_bare" in out and "controller cosic2013" in out
    assert "sensing lidar180 paper" in out
