"""Property: whatever document or ``--set`` a user brings, the tool keeps its promises.

Hypothesis generates scenario documents (the minimal scenario with lines
dropped, repeated or added) and ``--set`` overrides (known keys and unknown
ones; valid, almost valid and absurd values: huge, negative, NaN, infinite,
wrong types, deep nesting), runs ``formation-mj run`` on each in a fresh
folder and asserts what docs/promises.md says:

- the exit status is 0, 1 or 2 (argparse's own errors included);
- never a traceback, and never formation-mj's own "internal error";
- on 2: one line, ``formation-mj: error: ...``, and nothing written;
- on 0 or 1: the outputs complete and readable (metrics.json, the parquet
  table, the MCAP file through their libraries' readers) and ``completed``
  agreeing with the status;
- nothing outside the output folder touched;
- each case done within a bound of time.

Seeded and derandomised: the same examples on every run. The number of
examples is ``FORMATION_MJ_PROPERTY_EXAMPLES`` (default 150; more on demand),
and ``FORMATION_MJ_PROPERTY_RANDOM=1`` draws fresh ones.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import tempfile
import time
from pathlib import Path

import pyarrow.parquet as pq
from conftest import MINIMAL
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from formation_mj.cli import main

EXAMPLES = int(os.environ.get("FORMATION_MJ_PROPERTY_EXAMPLES", "150"))
#: ``FORMATION_MJ_PROPERTY_RANDOM=1``: fresh random examples (to explore), not the fixed ones.
FIXED = os.environ.get("FORMATION_MJ_PROPERTY_RANDOM", "") != "1"
#: Wall-time bound of one case [s] (a run here simulates at most 1 s).
CASE_SECONDS = 60.0

KEYS = (
    "duration", "seed", "plant", "name", "description",
    "path.start", "path.goal", "path.speed", "path.accel", "path.clearance",
    "path.corner_radius", "path.goal_tolerance", "path.waypoints",
    "leader.start", "leader.wheel_speed_max",
    "followers.1.start", "followers.1.p", "followers.1.q", "followers.1.name",
    "followers.1.wheel_speed_max", "followers[1].q", "followers.2.p",
    "obstacles.1.center", "obstacles.1.radius", "obstacles.0.radius",
    "control.controller", "control.control_period", "control.cosic2013.preset",
    "control.cosic2013.saturation", "control.cosic2013.heading_ts",
    "control.cosic2013.leader.kp", "control.cosic2013.followers.k_vac", "control.preset",
    "control.orca.time_horizon", "control.orca.obstacle_sides",
    "physics.timestep", "switching.enabled", "switching.margin",
    "noise.position_std", "noise.heading_std", "noise.wheel_speed_std", "noise.friction",
    "noise.payload_mass", "noise.leader.friction",
    "safety.filter", "safety.cbf.gamma", "safety.cbf.safety_distance", "safety.cbf.order",
    "safety.cbf.wheel_accel_max", "safety.cbf.solver",
    "sensing.estimator", "sensing.obstacles", "sensing.neighbours", "sensing.path_sampling",
    "sensing.pose.std_m", "sensing.pose.rate_hz", "sensing.pose.latency_s",
    "sensing.pose.heading", "sensing.encoders.ticks_per_rev", "sensing.gyro.std_rad_s",
    "sensing.ekf.q_xy", "sensing.lidar.rays", "sensing.lidar.range_m", "sensing.lidar.dropout",
    "comms.rate_hz", "comms.latency_s", "comms.loss", "actuation.latency_s",
    "expect.max_robot_robot_contacts", "expect.reach_goal_within_s", "expect.follower1",
    "expect.max_pose_error_m", "sensing.bogus",
    "bogus", "path.bogus", "control.bogus", "safety.bogus", "noise.bogus",
)
WORDS = ("cosic2013", "orca", "cbf", "none", "smooth", "paper", "clip", "scale", "mujoco",
         "kinematic", "model", "gi", "osqp", "go_to_slot", "x", "ekf", "lidar", "comms",
         "truth", "map", "progress", "distance")
JUNK = ("[[[", "{a=", "=", "", "[1, 2", '"unterminated', "[" * 40 + "]" * 40, "{}", "[]")
LINES = ("[control]", "x = 1", "duration = -1", "[[followers]]", "name = 5",
         '[safety]\nfilter = "cbf"', "[noise]\nposition_std = 0.005", "\x00", "duration = nan",
         "[expect]\nmax_robot_robot_contacts = 0", "[[obstacles]]\ncenter = [0.5, 0.0]\n"
         "radius = 0.1", '[control]\ncontroller = "orca"', "[path]",
         '[sensing]\nestimator = "ekf"\nobstacles = "lidar"', "[comms]\nrate_hz = 20",
         '[sensing]\nneighbours = "comms"')


def _float(x: float) -> str:
    if math.isnan(x):
        return "nan"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    text = repr(x)
    return text if any(c in text for c in ".en") else text + ".0"


numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(_float),
    st.sampled_from([1e308, -1e308, 1e9, -1.0, 0.0, 1e-12, 0.05, 0.4, 3.0]).map(_float),
    st.integers(min_value=-(2**63), max_value=2**63 - 1).map(str),
)
vectors = st.lists(numbers, min_size=0, max_size=4).map(lambda xs: "[" + ", ".join(xs) + "]")
values = st.one_of(
    numbers, vectors, st.booleans().map(lambda b: "true" if b else "false"),
    st.sampled_from(WORDS), st.sampled_from(JUNK),
    st.text(max_size=12).map(json.dumps),
    st.lists(vectors, max_size=3).map(lambda xs: "[" + ", ".join(xs) + "]"),
)
def _between(lo: float, hi: float) -> st.SearchStrategy[str]:
    return st.floats(lo, hi).map(_float)


def _point(lo: float = -2.0, hi: float = 2.0, n: int = 2) -> st.SearchStrategy[str]:
    return st.lists(_between(lo, hi), min_size=n, max_size=n).map(
        lambda xs: "[" + ", ".join(xs) + "]")


#: Values a user would plausibly give each key: most of these runs go through.
PLAUSIBLE: dict[str, st.SearchStrategy[str]] = {
    "seed": st.integers(0, 20).map(str),
    "plant": st.sampled_from(["mujoco", "kinematic"]),
    "path.goal": _point(0.5, 3.0), "path.speed": _between(0.05, 1.0),
    "path.clearance": _between(0.0, 0.3),
    "leader.start": _point(-0.2, 0.2, 3), "followers.1.p": _between(0.3, 1.5),
    "followers.1.q": _between(-1.0, 1.0), "obstacles.1.radius": _between(0.05, 0.6),
    "obstacles.1.center": _point(-3.0, 3.0),
    "control.controller": st.sampled_from(["cosic2013", "orca"]),
    "control.cosic2013.preset": st.sampled_from(["paper", "smooth"]),
    "control.cosic2013.saturation": st.sampled_from(["clip", "scale"]),
    "control.cosic2013.heading_ts": _between(0.01, 0.1),
    "control.cosic2013.leader.kp": st.sampled_from(["0.1", "5.0", "1e30", "1e300"]),
    "control.orca.time_horizon": _between(0.2, 5.0),
    "physics.timestep": st.sampled_from(["0.001", "0.002", "0.005"]),
    "noise.position_std": _between(0.0, 0.02), "noise.heading_std": _between(0.0, 0.05),
    "noise.wheel_speed_std": _between(0.0, 2.0), "noise.friction": _between(0.3, 3.0),
    "noise.payload_mass": _between(0.0, 3.0),
    "safety.filter": st.sampled_from(["none", "cbf"]),
    "safety.cbf.gamma": _between(0.5, 30.0), "safety.cbf.safety_distance": _between(0, 0.1),
    "safety.cbf.order": st.sampled_from(["1", "2"]),
    "safety.cbf.wheel_accel_max": st.sampled_from(["model", "none", "40.0"]),
    "expect.max_robot_robot_contacts": st.integers(0, 3).map(str),
}
plausible = st.sampled_from(sorted(PLAUSIBLE)).flatmap(
    lambda k: PLAUSIBLE[k].map(lambda v: (k, v)))
anything = st.tuples(st.sampled_from(KEYS), values)
overrides = st.lists(st.one_of(plausible, plausible, plausible, anything), max_size=4)
edits = st.one_of(st.just([]), st.just([]), st.lists(st.one_of(
    st.tuples(st.just("drop"), st.integers(0, 30)),
    st.tuples(st.just("repeat"), st.integers(0, 30)),
    st.tuples(st.just("add"), st.sampled_from(LINES)),
), max_size=3))


def document(changes: list[tuple[str, object]]) -> str:
    lines = MINIMAL.splitlines()
    for what, arg in changes:
        if what == "add":
            lines.append(str(arg))
        elif lines:
            i = int(arg) % len(lines)
            if what == "drop":
                del lines[i]
            else:
                lines.insert(i, lines[i])
    return "\n".join(lines) + "\n"


def tree(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*")
            if p.is_file()}


@settings(max_examples=EXAMPLES, derandomize=FIXED, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(changes=edits, sets=overrides, duration=st.sampled_from(["0.05", "0.3", "1.0"]))
def test_every_input_gets_a_documented_answer(changes, sets, duration):
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        scenario = work / "scenario.toml"
        scenario.write_text(document(changes), encoding="utf-8", errors="surrogatepass")
        (work / "notes.txt").write_text("the user's")
        before = tree(work)
        out = work / "out"
        argv = ["run", str(scenario), "--out", str(out), "--no-figures",
                "--set", f"duration={duration}"]
        for key, value in sets:
            argv += ["--set", f"{key}={value}"]
        err, std = io.StringIO(), io.StringIO()
        t0 = time.perf_counter()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(std):
            try:
                code = main(argv)
            except SystemExit as done:  # argparse
                code = done.code
        elapsed = time.perf_counter() - t0
        text = err.getvalue()
        assert code in (0, 1, 2), (code, argv, text)
        assert "Traceback" not in text and "internal error" not in text, (argv, text)
        assert elapsed < CASE_SECONDS, (elapsed, argv)
        if code == 2:
            lines = [ln for ln in text.splitlines() if ln.strip()]
            assert len(lines) == 1 and lines[0].startswith("formation-mj: error: "), text
            assert not out.exists(), argv
        else:
            m = json.loads((out / "metrics.json").read_text())
            assert m["completed"] == (code == 0), (code, m["failure"])
            table = pq.read_table(out / "timeseries.parquet")
            assert table.num_rows == m["control_steps"] * len(m["robots"])
            from mcap.reader import make_reader

            with open(out / "run.mcap", "rb") as fh:
                assert make_reader(fh).get_summary() is not None
            assert (out / "run.rrd").stat().st_size > 0
            assert json.loads((out / ".formation-mj.json").read_text())["kind"] == "run"
        after = tree(work)
        assert {k: v for k, v in after.items() if not k.startswith("out/")} == before, argv
