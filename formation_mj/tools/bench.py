"""``formation-mj bench``: what the testbed costs against bare MuJoCo stepping.

Every figure is the median of several repetitions measured side by side in
one process, because the machines this runs on are shared and noisy: the
targets are *ratios* (closed loop over bare physics), absolute seconds are
reported for reference only.

Keys written by ``--json`` (see README "Performance"):

``bare_physics_s``
    The paper scenario's compiled model stepped for the same number of
    physics steps with constant wheel commands, nothing else.
``closed_loop_s``
    The full paper run on the MuJoCo plant (controllers, references,
    switching, contact classification, metrics), sinks off.
``closed_loop_over_bare``, ``with_sinks_over_bare``, ``figures_s``,
``real_time_factor``
    Ratios and the figure-drawing time (the sinks' run writes rrd, mcap,
    parquet and metrics; figures are timed on their own).
``fuzzy_per_eval_us``, ``skfuzzy_per_eval_us``, ``fuzzy_speedup_vs_skfuzzy``,
``fuzzy_max_abs_diff``
    The batched OAC/VAC against skfuzzy's ``ControlSystemSimulation.compute()``
    on the same inputs, per robot-evaluation.
``scaling``
    N = 3, 10, 30, 100 robots (a leader and N-1 followers in a generated
    grid formation) among 2N obstacles: bare and closed-loop seconds, their
    ratio, and the controller time per control step: everything in
    ``simulate`` but ``plant.step`` (reading the plant, the compiled control
    step, recording), metrics excluded.
``safety``
    The CBF safety filter (``[safety] filter = "cbf"``, default settings):
    the paper scenario's closed loop with it over the same bare physics
    (``paper_over_bare``, its spread over the repetitions), and the N = 3,
    10, 30, 100 cases with it (``scaling``: ratio and spread); every entry
    with ``filter_us_per_step``, the wall time of the filter's calls per
    control step. ``solvers``: the same filter with each QP solver it
    offers (``[safety.cbf] solver``) on the library's ``crossing-mirror``
    (the ideal plant, where the QP runs on most steps) and on the N = 30
    case: ``filter_us_per_qp_step``, the filter's wall time per step that
    needed a QP.
``sensing``
    The sensing layer (:data:`SENSING_CASES`): ``ekf_comms`` (an EKF on 5 mm
    pose fixes at 100 Hz, the radio at 20 Hz with 50 ms latency and 10 %
    loss) and ``lidar180`` (the OAC on a 180-ray scan with 1 cm noise), each
    on the paper scenario and the N = 3 and 100 scaling cases: ``ratio``
    (closed loop over bare physics, its spread) and ``sensing_us_per_step``,
    the layer's own wall time per control step.
``lidar_methods`` (with ``--lidar``)
    The planar scan three ways — MuJoCo ``rangefinder`` sensors, one
    ``mj_multiRay`` per robot, the analytic scan — at N = 3, 10, 30, 100 and
    60, 180, 360 rays: µs per control period and their agreement
    (:mod:`formation_mj.tools.bench_lidar`).
``jit_warmup_s``
    The process's first (short) simulate, before any repetition: loading
    the numba-compiled kernels from their cache, or compiling them on a
    fresh install.
``peak_rss_mb``
    Peak resident memory of a child process running the N = 100 case for
    60 s of simulated time.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from formation_mj.scenario import Scenario, load_scenario
from formation_mj.tools.scaling import scaling_scenario

__all__ = ["run_bench", "scaling_scenario"]

#: The ``tool`` key of every ``--json`` file (how it is recognised as ours).
BENCH_TOOL = "formation-mj bench"
PAPER = Path(__file__).resolve().parents[2] / "scenarios" / "paper.toml"


def _paper_path() -> Path:
    """The paper scenario: from a source checkout, else the installed copy."""
    for p in (PAPER, Path.cwd() / "scenarios" / "paper.toml"):
        if p.exists():
            return p
    raise FileNotFoundError("scenarios/paper.toml not found (run from the repository)")


def _median(fn: Callable[[], float], reps: int) -> float:
    return statistics.median(fn() for _ in range(reps))


def bare_seconds(sc: Scenario) -> float:
    """Seconds to step the scenario's compiled model with constant commands."""
    import mujoco

    from formation_mj.simulation import prepare

    plant = prepare(sc).plant
    m, d = plant.model, plant.data
    d.ctrl[:] = 5.0
    steps = sc.n_steps * sc.n_substeps
    # One call for every step: no Python between the physics steps at all
    # (the closed loop calls mj_step once per control period, or per physics
    # step while a contact is possible).
    t0 = time.perf_counter()
    mujoco.mj_step(m, d, steps)
    return time.perf_counter() - t0


class _TimedPlant:
    """Plant proxy that accumulates the wall time spent in ``step``."""

    def __init__(self, plant: Any) -> None:
        self._plant = plant
        self.step_s = 0.0

    def __getattr__(self, name: str) -> Any:
        return getattr(self._plant, name)

    def step(self, cmd: np.ndarray) -> None:
        t0 = time.perf_counter()
        self._plant.step(cmd)
        self.step_s += time.perf_counter() - t0


def closed_loop(sc: Scenario) -> tuple[float, float, float, float, float]:
    """(seconds for simulate + metrics, of it in plant.step, of it in compute_metrics,
    of it in the safety filter's calls, of it in the sensing layer's)."""
    import dataclasses

    from formation_mj.simulation import prepare
    from formation_mj.tools.pipeline import run

    prep = prepare(sc)
    timed = _TimedPlant(prep.plant)
    res = run(dataclasses.replace(prep, plant=timed))
    s = res.seconds
    return (s["simulate"] + s["metrics"], timed.step_s, s["metrics"], res.record.safety_s,
            res.record.sensing_s)


def with_sinks(sc: Scenario, out: Path) -> tuple[float, float]:
    """(seconds for the closed loop writing rrd, mcap, parquet and metrics; figure seconds).

    The same work as :func:`closed_loop` plus every sink of ``formation-mj
    run`` (through :func:`formation_mj.tools.pipeline.run` into ``out``); the
    figures are drawn afterwards from the written folder and timed on their own.
    """
    from formation_mj.simulation import prepare
    from formation_mj.sinks.figures import figure_data_from_dir, write_figures
    from formation_mj.tools.pipeline import run

    res = run(prepare(sc), out, sinks=["mcap", "rrd"])
    s = res.seconds
    total = s["simulate"] + s["metrics"] + s["outputs"]
    t0 = time.perf_counter()
    write_figures(out, figure_data_from_dir(out))
    return total, time.perf_counter() - t0


def fuzzy_numbers(n_inputs: int, batch: int, n_sk: int, seed: int = 0) -> dict[str, float]:
    """Batched OAC/VAC against skfuzzy on the same random inputs."""
    import warnings

    from formation_mj.control.cosic2013.fuzzy import ObstacleFuzzy, VehicleFuzzy
    from formation_mj.control.cosic2013.fuzzy_reference import (
        build_skfuzzy_oac,
        build_skfuzzy_vac,
        evaluate_skfuzzy,
        random_inputs,
    )

    oac, vac = ObstacleFuzzy(0.4), VehicleFuzzy(0.6)
    sk_oac = build_skfuzzy_oac(oac.design, 0.4)
    sk_vac = build_skfuzzy_vac(vac.design, 0.6)
    rng = np.random.default_rng(seed)
    d, a, _ = random_inputs(rng, n_inputs, 0.4, oac.design)
    d2, a2, v2 = random_inputs(rng, n_inputs, 0.6, vac.design)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref = evaluate_skfuzzy(sk_oac, d, a)
        ref_v = evaluate_skfuzzy(sk_vac, d2, a2, v2)
        t0 = time.perf_counter()
        evaluate_skfuzzy(sk_oac, d[:n_sk], a[:n_sk])
        evaluate_skfuzzy(sk_vac, d2[:n_sk], a2[:n_sk], v2[:n_sk])
        sk_us = (time.perf_counter() - t0) / (2 * n_sk) * 1e6
    diff = max(float(np.max(np.abs(oac.evaluate(d, a) - ref))),
               float(np.max(np.abs(vac.evaluate(d2, a2, v2) - ref_v))))
    db, ab = d[:batch], a[:batch]
    d2b, a2b, v2b = d2[:batch], a2[:batch], v2[:batch]

    def one() -> float:
        t0 = time.perf_counter()
        for _ in range(20):
            oac.evaluate(db, ab)
            vac.evaluate(d2b, a2b, v2b)
        return (time.perf_counter() - t0) / (2 * 20 * batch) * 1e6

    ours_us = _median(one, 5)
    return {
        "fuzzy_per_eval_us": ours_us,
        "skfuzzy_per_eval_us": sk_us,
        "fuzzy_speedup_vs_skfuzzy": sk_us / ours_us,
        "fuzzy_max_abs_diff": diff,
        "fuzzy_batch": batch,
        "fuzzy_inputs": n_inputs,
    }


def scaling(ns: tuple[int, ...], duration: float, reps: int) -> list[dict[str, Any]]:
    out = []
    for n in ns:
        sc = scaling_scenario(n, duration)
        bare = _median(lambda sc=sc: bare_seconds(sc), reps)
        runs = [closed_loop(sc) for _ in range(reps)]
        loop = statistics.median(r[0] for r in runs)
        # Everything in simulate but the physics: reading the plant, the
        # compiled control step, recording (the metrics afterwards excluded).
        ctrl = statistics.median(r[0] - r[1] - r[2] for r in runs)
        out.append({
            "n_robots": n, "n_obstacles": 2 * n, "sim_time_s": duration,
            "bare_s": bare, "closed_loop_s": loop, "ratio": loop / bare,
            "controller_us_per_step": ctrl / sc.n_steps * 1e6,
        })
    return out


def _spread(values: list[float]) -> list[float]:
    return [min(values), max(values)]


def safety_filter(paper: Scenario, bare: float, ns: tuple[int, ...], duration: float,
                  reps: int, name: str = "cbf") -> dict[str, Any]:
    """The closed loop with the safety filter ``name``: paper scenario and scaling cases.

    Each case's bare physics is measured again beside it, so every ratio is
    one of two numbers taken in the same stretch of machine time.
    """
    sc = parse_scenario_like(paper, {"safety.filter": name})
    closed_loop(sc)  # the filter's kernels: loaded (or compiled) outside the timing
    runs = [closed_loop(sc) for _ in range(reps)]
    bares = [bare_seconds(paper) for _ in range(reps)]
    ratios = [r[0] / b for r, b in zip(runs, bares, strict=True)]
    out: dict[str, Any] = {
        "filter": name,
        "paper_closed_loop_s": statistics.median(r[0] for r in runs),
        "paper_over_bare": statistics.median(ratios),
        "paper_over_bare_spread": _spread(ratios),
        "paper_filter_us_per_step": statistics.median(r[3] for r in runs) / sc.n_steps * 1e6,
        "scaling": [],
    }
    for n in ns:
        case = scaling_scenario(n, duration, safety=name)
        runs = [closed_loop(case) for _ in range(reps)]
        bares = [bare_seconds(case) for _ in range(reps)]
        ratios = [r[0] / b for r, b in zip(runs, bares, strict=True)]
        filt = [r[3] / case.n_steps * 1e6 for r in runs]
        out["scaling"].append({
            "n_robots": n, "sim_time_s": duration,
            "bare_s": statistics.median(bares),
            "closed_loop_s": statistics.median(r[0] for r in runs),
            "ratio": statistics.median(ratios), "ratio_spread": _spread(ratios),
            "filter_us_per_step": statistics.median(filt),
            "filter_us_per_step_spread": _spread(filt),
        })
    return out


def solver_comparison(reps: int, n_grid: int = 30, duration: float = 10.0
                      ) -> list[dict[str, Any]]:
    """The CBF filter's wall time per QP step with each of its solvers (installed ones)."""
    import dataclasses
    import importlib.util

    from formation_mj.safety.cbf import SOLVERS
    from formation_mj.scenario import library

    mirror = load_scenario(library.resolve("crossing-mirror"), plant="kinematic")
    grid = scaling_scenario(n_grid, duration, safety="cbf")
    out = []
    for case, base in (("crossing-mirror", mirror), (f"scaling N={n_grid}", grid)):
        for solver in SOLVERS:
            package = "proxsuite" if solver.startswith("proxsuite") else solver
            if solver != "gi" and importlib.util.find_spec(package) is None:
                out.append({"case": case, "solver": solver, "error": "not installed"})
                continue
            cfg = dataclasses.replace(base.safety.config, solver=solver)
            sc = dataclasses.replace(base, safety=dataclasses.replace(base.safety, config=cfg))
            from formation_mj.tools.pipeline import run

            run(sc)  # imports and compilation outside the timing
            per_qp = []
            for _ in range(reps):
                res = run(sc)
                qp = max(1, res.metrics["safety"]["qp_steps"])
                per_qp.append(res.record.safety_s / qp * 1e6)
            out.append({"case": case, "solver": solver,
                        "qp_steps": res.metrics["safety"]["qp_steps"],
                        "filter_us_per_qp_step": statistics.median(per_qp),
                        "spread": _spread(per_qp)})
    return out


def peak_rss_mb(n: int, duration: float) -> float:
    """Peak RSS [MB] of a child process running the N-robot case."""
    code = (
        "import resource, sys\n"
        "from formation_mj.tools.scaling import scaling_scenario\n"
        "from formation_mj.tools.pipeline import run\n"
        f"sc = scaling_scenario({n}, {duration})\n"
        "run(sc)\n"
        "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    return int(res.stdout.strip().splitlines()[-1]) / 1024.0


def controllers(paper: Scenario, bare: float, reps: int) -> list[dict[str, Any]]:
    """The paper scenario's closed loop with every registered controller.

    Per controller: ``closed_loop_s`` (median of ``reps``), ``over_bare`` (to
    the same scenario's bare physics) and ``controller_us_per_step``
    (everything in the loop but ``plant.step``, metrics excluded), or the
    ``error`` that stopped it (a controller that cannot be loaded or run).
    """
    from formation_mj.scenario import ScenarioError, registry

    out = []
    for name in registry.names():
        try:
            sc = parse_scenario_like(paper, {"control.controller": name})
            closed_loop(sc)  # its first run: a plug-in's imports and compilation
            runs = [closed_loop(sc) for _ in range(reps)]
        except ScenarioError as exc:
            out.append({"controller": name, "error": str(exc)})
            continue
        loop = statistics.median(r[0] for r in runs)
        ctrl = statistics.median(r[0] - r[1] - r[2] for r in runs)
        out.append({"controller": name, "closed_loop_s": loop, "over_bare": loop / bare,
                    "controller_us_per_step": ctrl / sc.n_steps * 1e6})
    return out


#: The sensing cases of ``formation-mj bench`` and their targets (closed loop over bare).
SENSING_CASES: dict[str, tuple[dict[str, Any], float]] = {
    "ekf_comms": ({"sensing.estimator": "ekf", "sensing.pose.std_m": 0.005,
                   "sensing.pose.rate_hz": 100, "sensing.neighbours": "comms",
                   "comms.rate_hz": 20, "comms.latency_s": 0.05, "comms.loss": 0.1}, 2.5),
    "lidar180": ({"sensing.obstacles": "lidar", "sensing.lidar.rays": 180,
                  "sensing.lidar.std_m": 0.01}, 3.5),
}


def sensing_layers(paper: Scenario, ns: tuple[int, ...], duration: float,
                   reps: int) -> list[dict[str, Any]]:
    """The closed loop with the sensing layer of each :data:`SENSING_CASES` case.

    The paper scenario (N = 3) and the scaling cases ``ns``, each ratio over
    bare physics measured beside it; ``sensing_us_per_step`` is the layer's
    own wall time per control step (pose fixes, encoders and gyro, the EKF,
    the radio, the scan and its attribution).
    """
    import dataclasses

    out = []
    for case, (overrides, target) in SENSING_CASES.items():
        cases = [("paper", parse_scenario_like(paper, overrides))]
        cases += [(f"N={n}", scaling_scenario(n, duration, overrides=overrides)) for n in ns]
        closed_loop(dataclasses.replace(cases[0][1], duration=0.5))  # kernels loaded
        for label, sc in cases:
            runs = [closed_loop(sc) for _ in range(reps)]
            bares = [bare_seconds(sc) for _ in range(reps)]
            ratios = [r[0] / b for r, b in zip(runs, bares, strict=True)]
            layer = [r[4] / sc.n_steps * 1e6 for r in runs]
            out.append({
                "case": case, "scenario": label, "n_robots": len(sc.robot_names),
                "sim_time_s": sc.duration, "target": target,
                "closed_loop_s": statistics.median(r[0] for r in runs),
                "ratio": statistics.median(ratios), "ratio_spread": _spread(ratios),
                "sensing_us_per_step": statistics.median(layer),
                "sensing_us_per_step_spread": _spread(layer),
            })
    return out


def parse_scenario_like(sc: Scenario, overrides: dict[str, Any]) -> Scenario:
    """``sc`` read again from its file with ``overrides`` on top of its duration."""
    return load_scenario(sc.source, overrides={"duration": sc.duration, **overrides})


def run_bench(quick: bool) -> dict[str, Any]:
    paper = load_scenario(_paper_path())
    if quick:
        paper = load_scenario(_paper_path(), overrides={"duration": 8.0})
    reps = 3 if quick else 5
    # The first simulate of a process loads (or, on a fresh install, compiles)
    # the numba kernels: timed on its own, outside every repetition below.
    t0 = time.perf_counter()
    closed_loop(load_scenario(_paper_path(), overrides={"duration": 0.1}))
    warmup = time.perf_counter() - t0
    bare = _median(lambda: bare_seconds(paper), reps)
    loops = [closed_loop(paper)[0] for _ in range(reps)]
    loop = statistics.median(loops)
    with tempfile.TemporaryDirectory() as tmp:
        sinks = [with_sinks(paper, Path(tmp) / str(i)) for i in range(reps)]
    sinks_s = statistics.median(s[0] for s in sinks)
    figures_s = statistics.median(s[1] for s in sinks)
    result: dict[str, Any] = {
        "tool": BENCH_TOOL,
        "machine": {"cpus": _cpu_count(), "platform": platform.platform(),
                    "python": platform.python_version(), "processor": platform.processor()},
        "quick": quick,
        "paper_sim_time_s": paper.duration,
        "bare_physics_s": bare,
        "closed_loop_s": loop,
        "closed_loop_over_bare": loop / bare,
        "with_sinks_s": sinks_s,
        "with_sinks_over_bare": sinks_s / bare,
        "figures_s": figures_s,
        "real_time_factor": paper.duration / loop,
        "jit_warmup_s": warmup,
    }
    result.update(fuzzy_numbers(n_inputs=1000 if quick else 10_000, batch=100,
                                n_sk=50 if quick else 300))
    result["controllers"] = controllers(paper, bare, reps)
    ns = (3, 10) if quick else (3, 10, 30, 100)
    result["scaling"] = scaling(ns, duration=4.0 if quick else 20.0, reps=1 if quick else 3)
    result["safety"] = safety_filter(paper, bare, ns, duration=4.0 if quick else 20.0,
                                     reps=2 if quick else 3)
    if not quick:
        result["safety"]["solvers"] = solver_comparison(reps=3)
    result["sensing"] = sensing_layers(paper, (10,) if quick else (100,),
                                       duration=4.0 if quick else 20.0, reps=2 if quick else 3)
    result["peak_rss_mb"] = peak_rss_mb(10 if quick else 100, 5.0 if quick else 60.0)
    result["peak_rss_case"] = {"n_robots": 10 if quick else 100,
                               "sim_time_s": 5.0 if quick else 60.0}
    return result


def _cpu_count() -> int:
    import os

    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (
        os.cpu_count() or 1)


def print_table(r: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    t = Table(title=f"formation-mj bench ({'quick' if r['quick'] else 'full'}; "
              f"{r['machine']['cpus']} cpus)")
    t.add_column("measure")
    t.add_column("value", justify="right")
    t.add_column("target", justify="right")
    rows = [
        ("bare_physics_s", f"{r['bare_physics_s']:.3f}", ""),
        ("closed_loop_s", f"{r['closed_loop_s']:.3f}", ""),
        ("closed_loop_over_bare", f"{r['closed_loop_over_bare']:.2f}", "<= 2.0"),
        ("with_sinks_over_bare", f"{r['with_sinks_over_bare']:.2f}", "<= 3.0"),
        ("figures_s", f"{r['figures_s']:.3f}", ""),
        ("real_time_factor", f"{r['real_time_factor']:.1f}", ""),
        ("jit_warmup_s (first simulate)", f"{r['jit_warmup_s']:.2f}", ""),
        ("fuzzy_per_eval_us", f"{r['fuzzy_per_eval_us']:.2f}", ""),
        ("skfuzzy_per_eval_us", f"{r['skfuzzy_per_eval_us']:.0f}", ""),
        ("fuzzy_speedup_vs_skfuzzy", f"{r['fuzzy_speedup_vs_skfuzzy']:.0f}", ">= 50"),
        ("fuzzy_max_abs_diff", f"{r['fuzzy_max_abs_diff']:.1e}", "<= 1e-9"),
        ("peak_rss_mb", f"{r['peak_rss_mb']:.0f}", ""),
    ]
    for row in rows:
        t.add_row(*row)
    for s in r["scaling"]:
        t.add_row(f"scaling N={s['n_robots']}: bare / loop [s]",
                  f"{s['bare_s']:.2f} / {s['closed_loop_s']:.2f}", "")
        t.add_row(f"scaling N={s['n_robots']}: ratio, ctrl us/step",
                  f"{s['ratio']:.2f}, {s['controller_us_per_step']:.0f}",
                  "<= 2.5 at 100" if s["n_robots"] == 100 else "")
    f = r["safety"]
    t.add_row(f"safety {f['filter']}: paper over bare (spread)",
              f"{f['paper_over_bare']:.2f} ({f['paper_over_bare_spread'][0]:.2f}-"
              f"{f['paper_over_bare_spread'][1]:.2f})", "<= 3.0")
    t.add_row(f"safety {f['filter']}: paper filter us/step",
              f"{f['paper_filter_us_per_step']:.0f}", "")
    for s in f["scaling"]:
        t.add_row(f"safety {f['filter']} N={s['n_robots']}: ratio (spread), filter us/step",
                  f"{s['ratio']:.2f} ({s['ratio_spread'][0]:.2f}-{s['ratio_spread'][1]:.2f}),"
                  f" {s['filter_us_per_step']:.0f}",
                  "<= 3.5 at 100" if s["n_robots"] == 100 else "")
    for v in f.get("solvers", []):
        t.add_row(f"safety {f['filter']} {v['case']}: {v['solver']} us/QP step",
                  v.get("error") or f"{v['filter_us_per_qp_step']:.0f}", "")
    for v in r.get("sensing", []):
        t.add_row(f"sensing {v['case']} {v['scenario']}: ratio (spread), layer us/step",
                  f"{v['ratio']:.2f} ({v['ratio_spread'][0]:.2f}-{v['ratio_spread'][1]:.2f}),"
                  f" {v['sensing_us_per_step']:.0f}", f"<= {v['target']:g}")
    for v in r.get("lidar_methods", []):
        t.add_row(f"lidar N={v['n_robots']} R={v['rays']}: rangefinder / multiRay / "
                  f"analytic us", f"{v['rangefinder_extra_us']:.0f} / {v['multiray_us']:.0f} / "
                  f"{v['analytic_us']:.0f}", "")
    for c in r["controllers"]:
        if "error" in c:
            t.add_row(f"controller {c['controller']}", "error", c["error"][:40])
            continue
        t.add_row(f"controller {c['controller']}: over bare, us/step",
                  f"{c['over_bare']:.2f}, {c['controller_us_per_step']:.0f}", "")
    Console().print(t)


def is_our_json(head: bytes) -> bool:
    """Whether a file starting with ``head`` is a ``--json`` file this command wrote."""
    return f'"tool": "{BENCH_TOOL}"'.encode() in head


def cmd_bench(args: argparse.Namespace) -> int:
    from formation_mj.tools.outputs import atomic_write, check_output_file

    if args.json:  # before the benchmark runs
        check_output_file(args.json, args.overwrite, "--json", is_our_json)
    result = run_bench(quick=args.quick)
    if args.lidar:
        from formation_mj.tools.bench_lidar import lidar_methods

        result["lidar_methods"] = (lidar_methods((3,), (60, 180), budget_s=0.1, reps=2)
                                   if args.quick else
                                   lidar_methods((3, 10, 30, 100), (60, 180, 360)))
    print_table(result)
    if args.json:
        atomic_write(Path(args.json), (json.dumps(result, indent=2) + "\n").encode())
    return 0


def add_parser(sub: Any) -> None:
    """Register ``bench`` on the CLI's subparsers."""
    p = sub.add_parser("bench", help="measure the closed loop against bare MuJoCo stepping")
    p.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    p.add_argument("--quick", action="store_true", help="reduced version (< 30 s)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace --json FILE even if formation-mj did not write it")
    p.add_argument("--lidar", action="store_true",
                   help="also measure the planar scan three ways (rangefinder sensors, "
                        "mj_multiRay, the analytic scan) at N = 3-100 and 60-360 rays "
                        "(minutes; key lidar_methods)")
    p.set_defaults(func=cmd_bench)
