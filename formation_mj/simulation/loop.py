"""The closed loop: plant → measurement → controller → wheel commands → record → plant.

Per control step, for all robots at once:

1. read the true poses and the wheel speeds from the plant;
2. the measured poses (``[noise]``, else the truth) go to the controller
   (:mod:`formation_mj.control.interface`): one Python call, which for
   ``cosic2013`` is one compiled call;
3. with ``[safety] filter``, the filter (:mod:`formation_mj.safety.interface`)
   sees the same observation and replaces the controller's commands with
   the ones to send (one Python call);
4. :func:`~formation_mj.simulation.record.record_step` checks the commands
   (finite, within the model's wheel limits) and records the row, with the
   tracking error, gaps and formation slot computed from the truth: one
   compiled call;
5. the plant advances one control period.

A controller or filter that raises, a non-finite command or a
:class:`~formation_mj.world.plants.PhysicsError` ends the run: the record
then holds the steps done and ``failure`` says why. Observers (the MCAP
sink, the CLI's signal handling) see every step as it is recorded and are
closed however the loop ends.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any, Protocol

import numpy as np

from formation_mj.control.interface import ControlSetup, Observation, StepOutput
from formation_mj.control.references import LeaderPath
from formation_mj.sensing.layer import Sensing
from formation_mj.sensing.layer import active as sensing_active
from formation_mj.simulation.prepare import Prepared, prepare, streams
from formation_mj.simulation.record import Record, record_step
from formation_mj.world.contacts import ContactSamples, concat_samples, merge_events
from formation_mj.world.geometry import ObstacleIndex, plain
from formation_mj.world.plants import PhysicsError

__all__ = ["Prepared", "Record", "StepObserver", "contact_events", "prepare", "setup_of",
           "simulate"]

ProgressFn = Callable[[int, int], None]
#: Asked after every step; a reason (e.g. "interrupted by SIGTERM") stops the run there.
StopFn = Callable[[], "str | None"]


class StepObserver(Protocol):
    """Something that streams a run while it happens (e.g. the MCAP sink).

    ``on_step(k, rec)`` is called after row ``k`` of ``rec`` has been written
    (``rec.steps == k + 1``); ``close(rec)`` once at the end, also after a
    failure or an interrupt.
    """

    def on_step(self, k: int, rec: Record) -> None: ...

    def close(self, rec: Record) -> None: ...


def setup_of(prep: Prepared) -> ControlSetup:
    """What the scenario's controller gets at reset (:class:`ControlSetup`)."""
    sc, g = prep.scenario, prep.geometry
    return ControlSetup(
        robot_names=g.robot_names,
        roles=("leader", *("follower",) * (g.n_robots - 1)),
        geometry=g, plan=prep.trajectory,
        p=np.array([f.p for f in sc.followers], dtype=float),
        q=np.array([f.q for f in sc.followers], dtype=float),
        switching=sc.switching, control_period=sc.control.control_period,
        steps=sc.n_steps, start=prep.plant.poses(), rng=streams(sc.seed)[2],
        config=sc.control.config, path_sampling=sc.sensing.sampling)


def _summary(safety: Any, fname: str, rec: Record) -> dict[str, Any]:
    """The filter's run summary; a filter whose summary fails fails the run, outputs kept."""
    try:
        summary = dict(safety.summary())
    except Exception as exc:
        if rec.failure is None:
            rec.failure = f"safety filter {fname!r} summary raised {type(exc).__name__}: {exc}"
        return {"infeasible_steps": None}
    summary.setdefault("infeasible_steps", None)
    return summary


def _where(k: int, h: float) -> str:
    return f"at t = {k * h:.6g} s (control step {k})"


def simulate(prep: Prepared, progress: ProgressFn | None = None,
             observers: Sequence[StepObserver] = (), stop: StopFn | None = None) -> Record:
    """Run the closed loop for the scenario's duration (see the module docstring).

    ``stop`` is asked after every recorded step; when it gives a reason the
    run ends there with ``failure`` = that reason and where it stopped.
    """
    sc, plant = prep.scenario, prep.plant
    g = plant.geometry
    n = g.n_robots
    h = sc.control.control_period
    steps = sc.n_steps
    name = sc.control.controller
    setup = setup_of(prep)
    signals, modes, _ = prep.declared()
    rec = Record.allocate(steps, n, tuple(s.name for s in signals), modes)
    fname = sc.safety.filter
    controller: Any = None
    safety: Any = None
    try:  # a controller or filter that cannot start fails the run, with nothing recorded
        controller = prep.controller()
        controller.reset(setup)
    except Exception as exc:
        rec.failure = f"controller {name!r} raised {type(exc).__name__} at reset: {exc}"
    if rec.failure is None and prep.safety is not None:
        try:
            safety = prep.safety()
            safety.reset(replace(setup, config=sc.safety.config))
        except Exception as exc:
            rec.failure = (f"safety filter {fname!r} raised {type(exc).__name__} at reset: "
                           f"{exc}")
    # One signal table: the controller's rows, then the filter's (both fill them in place).
    out = StepOutput.allocate(n, len(signals))
    all_signals = out.signals
    nc, nf = prep.n_controller_signals, prep.n_filter_signals
    out.signals = all_signals[:nc]
    filter_signals, sensing_signals = all_signals[nc:nc + nf], all_signals[nc + nf:]
    nominal = np.empty((n, 2))
    pose = plant.poses()
    obs = Observation(0, 0.0, pose, plant.wheel_speeds())
    sensing = None
    if sensing_active(sc):
        rngs = streams(sc.seed)
        sensing = Sensing(sc, g, pose, rngs[1], rngs[3], rngs[4], rngs[5])
        sensing.reset(plant)
        # Live: the sinks that stream (MCAP) write them as they come.
        rec.scans, rec.drops = sensing.scans, sensing.drops
    # The recorded formation slots follow the leader's true path.
    truth_path = plain(LeaderPath(pose[0], capacity=steps + 1).state)
    p_form, q_form = setup.p, setup.q
    obstacles = ObstacleIndex(g.obstacle_centers, g.obstacle_radii).plain_tables
    wmax, fp = g.wheel_speed_max, g.footprint_radius
    scratch = np.empty((3, n))
    samples: list[ContactSamples] = []
    wall0 = time.perf_counter()
    try:
        for k in range(steps if rec.failure is None else 0):
            pose = plant.poses()
            wheels = plant.wheel_speeds()
            obs.k, obs.t, obs.wheels = k, k * h, wheels
            if sensing is None:
                obs.pose = pose
            else:
                ts = time.perf_counter()
                sensing.observe(k, pose, plant, obs, sensing_signals)
                rec.sensing_s += time.perf_counter() - ts
            t0 = time.perf_counter()
            try:
                event = controller.step(obs, out)
            except Exception as exc:  # the controller's failure ends the run, not the tool
                rec.failure = (f"controller {name!r} raised {type(exc).__name__}: {exc} "
                               f"{_where(k, h)}")
                break
            t1 = time.perf_counter()
            rec.controller_s += t1 - t0
            if safety is not None:
                np.copyto(nominal, out.cmd)
                try:
                    safety.filter(obs, out.cmd, filter_signals)
                except Exception as exc:  # as for the controller
                    rec.failure = (f"safety filter {fname!r} raised {type(exc).__name__}: "
                                   f"{exc} {_where(k, h)}")
                    break
                rec.safety_s += time.perf_counter() - t1
            bad = record_step(k, k * h, pose, wheels, out.cmd, out.saturated, out.reference,
                              all_signals, out.mode, wmax, fp, obstacles, truth_path, p_form,
                              q_form, scratch, rec.t, rec.table, rec.saturated, rec.mode)
            if bad >= 0:
                who = f"controller {name!r}"
                if safety is not None and np.isfinite(nominal[bad]).all():
                    who = f"safety filter {fname!r}"
                rec.failure = (f"{who} gave a non-finite wheel command for "
                               f"{g.robot_names[bad]} ({out.cmd[bad].tolist()}) {_where(k, h)}")
                break
            if event is not None:
                rec.mode_switches.append({"t": round(k * h, 9), "to": str(event)})
            plant.step(out.cmd if sensing is None else sensing.actuate(out.cmd))
            samples.append(plant.contact_samples())
            rec.steps = k + 1
            for obs_ in observers:
                obs_.on_step(k, rec)
            if progress is not None and (k & 63) == 0:
                progress(k + 1, steps)
            if stop is not None:
                why = stop()
                if why is not None:
                    rec.failure = (f"{why} at t = {rec.steps * h:.2f} s ({rec.steps} of "
                                   f"{steps} control steps)")
                    break
    except PhysicsError as exc:
        rec.failure = str(exc)
    finally:
        # Also on an interrupt: what was recorded, contacts included, is kept.
        rec.wall_time_s = time.perf_counter() - wall0
        rec.final_pose = plant.poses()
        rec.contacts = concat_samples(samples, geometric=plant.kind != "mujoco")
        if safety is not None:
            rec.safety = _summary(safety, fname, rec)
        if sensing is not None:
            rec.sensing = sensing.summary()
        for obs_ in observers:
            obs_.close(rec)
    if progress is not None:
        progress(rec.steps, steps)
    return rec


def contact_events(prep: Prepared, rec: Record) -> list[dict]:
    """Contact events of the run (merged per pair, see :mod:`formation_mj.world.contacts`)."""
    gap = (prep.scenario.physics.timestep if prep.plant.kind == "mujoco"
           else prep.scenario.control.control_period)
    assert rec.contacts is not None
    return merge_events(rec.contacts, prep.geometry.entity_names, gap=1.5 * gap)
