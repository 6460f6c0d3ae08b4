"""The record of a run: every robot's series at every control step, preallocated.

The columns, once for every sink and the metrics:

* :data:`COMMON`: the true pose x, y [m], φ [rad]; the reference the
  controller gave (NaN where it has none; φ* wrapped to (-π, π]); the wheel
  commands sent to the plant [rad/s] (after the loop's limit); the actual
  wheel speeds [rad/s];
* :data:`DERIVED`: what the loop computes from the truth at each step: the
  tracking error |e_z| (eq. 3) against the reference [m], the footprint gaps
  to the nearest obstacle d_TO (eq. 6) and robot d_TV (eq. 7) [m], and the
  formation-shape slot of eq. (2) on the leader's realised path [m] (for the
  formation error; not written to the parquet table);
* the controller's declared signals (:class:`formation_mj.control.interface.Signal`);
* per step and robot ``saturated``; per step ``mode`` (an index into the
  controller's mode labels, 0 = the formation shape is held).

:func:`record_step` writes one row in one compiled call.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numba import njit

from formation_mj.control.neighbours import nearest_obstacles_into, nearest_robots_into
from formation_mj.control.references import PathState, path_append_state, slot_pose_state
from formation_mj.world.contacts import ContactSamples
from formation_mj.world.geometry import GridTables, wrap1

#: Per-robot columns every run records, in table order.
COMMON: tuple[str, ...] = (
    "x", "y", "phi", "ref_x", "ref_y", "ref_phi", "cmd_left", "cmd_right",
    "wheel_left", "wheel_right",
)
#: Per-robot columns the loop derives from the truth, after :data:`COMMON`.
DERIVED: tuple[str, ...] = ("tracking_error", "d_to", "d_tv", "formation_x", "formation_y")
#: The columns of ``timeseries.parquet`` before the controller's signals.
TIMESERIES: tuple[str, ...] = (*COMMON, *DERIVED[:3])
(_X, _Y, _PHI, _RX, _RY, _RPHI, _CL, _CR, _WL, _WR, _ERR, _DTO, _DTV, _FX, _FY) = range(
    len(COMMON) + len(DERIVED))
_FIRST_SIGNAL = len(COMMON) + len(DERIVED)


@dataclass
class Record:
    """Preallocated recording of a run.

    Attributes
    ----------
    t : (steps,) control-step times [s].
    table : (columns, steps, robots) every column, :data:`COMMON`,
        :data:`DERIVED`, then the signals.
    series : column name → (steps, robots) view of ``table``.
    saturated : (steps, robots) a wheel command was limited (by the controller
        or by the loop).
    mode : (steps,) index into ``modes``.
    signal_names : the controller's signals, in ``table`` order.
    modes : the controller's mode labels.
    steps : number of steps actually run.
    mode_switches : ``{"t", "to"}`` of every mode the controller switched to.
    contacts, final_pose, failure, wall_time_s : filled at the end of the run.
    controller_s, safety_s, sensing_s : wall time spent in the controller's, the
        safety filter's and the sensing layer's step calls [s] (timing only: not
        part of a run's result).
    safety : the safety filter's run summary (its ``summary()``), None without one.
    sensing : the sensing layer's run summary, None without one.
    scans : (step, ranges (robots, rays) [m]) of the scans kept for review.
    drops : (step, indices of the robots whose broadcast was lost) per lossy broadcast.
    """

    t: np.ndarray
    table: np.ndarray
    series: dict[str, np.ndarray]
    saturated: np.ndarray
    mode: np.ndarray
    signal_names: tuple[str, ...] = ()
    modes: tuple[str, ...] = ("formation",)
    steps: int = 0
    mode_switches: list[dict[str, Any]] = field(default_factory=list)
    contacts: ContactSamples | None = None
    final_pose: np.ndarray | None = None
    failure: str | None = None
    wall_time_s: float = 0.0
    controller_s: float = 0.0
    safety_s: float = 0.0
    sensing_s: float = 0.0
    safety: dict[str, Any] | None = None
    sensing: dict[str, Any] | None = None
    scans: list[tuple[int, np.ndarray]] = field(default_factory=list)
    drops: list[tuple[int, np.ndarray]] = field(default_factory=list)

    @classmethod
    def allocate(cls, steps: int, robots: int, signal_names: tuple[str, ...] = (),
                 modes: tuple[str, ...] = ("formation",)) -> Record:
        """Zeroed arrays for ``steps`` control steps; ``series`` are views of ``table``."""
        names = (*COMMON, *DERIVED, *signal_names)
        table = np.zeros((len(names), steps, robots))
        return cls(np.zeros(steps), table, {k: table[i] for i, k in enumerate(names)},
                   np.zeros((steps, robots), dtype=bool), np.zeros(steps, dtype=np.int8),
                   tuple(signal_names), tuple(modes))

    @property
    def columns(self) -> tuple[str, ...]:
        """The per-robot columns of ``timeseries.parquet``: :data:`TIMESERIES` and the signals."""
        return (*TIMESERIES, *self.signal_names)

    def mode_labels(self) -> np.ndarray:
        """The mode of every step as its label, shape (steps,)."""
        return np.asarray(self.modes, dtype=object)[self.mode[: self.steps]]

    def trimmed(self) -> Record:
        """View of the first ``steps`` rows (after a run that stopped early)."""
        n = self.steps
        table = self.table[:, :n]
        names = (*COMMON, *DERIVED, *self.signal_names)
        return replace(self, t=self.t[:n], table=table,
                       series={k: table[i] for i, k in enumerate(names)},
                       saturated=self.saturated[:n], mode=self.mode[:n], steps=n)


@njit(cache=True)
def record_step(k: int, t: float, truth: np.ndarray, wheels: np.ndarray, cmd: np.ndarray,
                sat_ctrl: np.ndarray, ref: np.ndarray, signals: np.ndarray, mode: np.ndarray,
                wmax: np.ndarray, footprint: np.ndarray, plain_obstacles: tuple,
                plain_path: tuple, p_form: np.ndarray, q_form: np.ndarray, scratch: np.ndarray,
                times: np.ndarray, table: np.ndarray, saturated: np.ndarray,
                modes: np.ndarray) -> int:
    """Check and limit a step's commands and write row ``k`` of the record.

    ``cmd`` (n, 2) [rad/s] is clipped to ±``wmax`` in place (a clipped robot
    counts as saturated, as do those the controller flagged in ``sat_ctrl``,
    which is cleared for the next step). The derived columns are computed
    from the true poses ``truth`` (n, 3): the tracking error against ``ref``
    (n, 3) [m], the gaps of eqs. (6)-(7) with ``footprint`` (n,) [m], and
    the formation slots (p_form, q_form) of eq. (2) on the leader's true
    path (appended in place). The obstacles' :class:`GridTables` and the
    path's :class:`PathState` come as plain tuples
    (:func:`~formation_mj.world.geometry.plain`). ``scratch`` is (3, n).

    Returns
    -------
    -1 when every command is finite (the row is written), else the index of
    the first robot with a non-finite command (nothing is written).
    """
    obstacles = GridTables(*plain_obstacles)
    path = PathState(*plain_path)
    n = truth.shape[0]
    for i in range(n):
        if not (np.isfinite(cmd[i, 0]) and np.isfinite(cmd[i, 1])):
            return i
    times[k] = t
    for i in range(n):
        sat = sat_ctrl[i]
        for j in range(2):
            if cmd[i, j] > wmax[i]:
                cmd[i, j], sat = wmax[i], True
            elif cmd[i, j] < -wmax[i]:
                cmd[i, j], sat = -wmax[i], True
        saturated[k, i] = sat
        sat_ctrl[i] = False
        table[_X, k, i], table[_Y, k, i], table[_PHI, k, i] = truth[i, 0], truth[i, 1], truth[i, 2]
        table[_RX, k, i], table[_RY, k, i] = ref[i, 0], ref[i, 1]
        table[_RPHI, k, i] = wrap1(ref[i, 2])
        table[_CL, k, i], table[_CR, k, i] = cmd[i, 0], cmd[i, 1]
        table[_WL, k, i], table[_WR, k, i] = wheels[i, 0], wheels[i, 1]
        table[_ERR, k, i] = np.hypot(ref[i, 0] - truth[i, 0], ref[i, 1] - truth[i, 1])
        for s in range(signals.shape[0]):
            table[_FIRST_SIGNAL + s, k, i] = signals[s, i]
    modes[k] = mode[0]
    gap, bearing, closing = scratch[0], scratch[1], scratch[2]
    index = np.empty(n, np.int64)
    nearest_obstacles_into(truth, footprint, obstacles, gap, bearing, index)
    for i in range(n):
        table[_DTO, k, i] = gap[i]
    nearest_robots_into(truth, np.zeros((n, 2)), footprint, gap, bearing, index, closing)
    for i in range(n):
        table[_DTV, k, i] = gap[i]
    path_append_state(path, truth[0, 0], truth[0, 1], truth[0, 2])
    s_now = path.s[path.count[0] - 1]
    table[_FX, k, 0], table[_FY, k, 0] = truth[0, 0], truth[0, 1]
    for i in range(p_form.size):
        x, y, _ = slot_pose_state(path, s_now, p_form[i], q_form[i])
        table[_FX, k, i + 1], table[_FY, k, i + 1] = x, y
    return -1
