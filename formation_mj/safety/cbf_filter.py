"""``[safety] filter = "cbf"``: the CBF-QP filter of :mod:`formation_mj.safety.cbf` on the seam.

The scenario's ``[safety.cbf]`` table sets :class:`~formation_mj.safety.cbf.CbfParams`
(every key optional; the defaults are the measured ones of the module
docstring of :mod:`formation_mj.safety.cbf`). At reset the filter is built from
the compiled model's geometry (wheel radius, half track, bumper radius,
wheel limits, obstacles and, with ``wheel_accel_max = "model"``, each robot's
wheel acceleration, :func:`formation_mj.world.scene.wheel_accel_max`, on both
plants: the filter is designed for the robot, so the ideal plant, whose
wheels would follow any command, gets commands a real drive could follow);
each step it reads the poses the controller saw
(``obs.pose``) and the actual wheel speeds, and overwrites the controller's
commands with the QP's.

Declared signals: ``cbf_delta`` ‖u − u_nom‖ per robot [rad/s] and
``cbf_active`` the active barrier rows touching the robot [count]. The run
summary (``metrics.json`` ``safety``) counts the steps that needed a QP, the
infeasible steps (a slack was used: the rows could not all hold, e.g. robots
started inside the safety distance), the largest slack, the smallest barrier
value and the solver statuses.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Mapping
from dataclasses import replace
from typing import Any, ClassVar

import numpy as np

from formation_mj.control.interface import ControlSetup, Observation, RobotMetric, Signal
from formation_mj.safety.cbf import _PAIR_MODES, SOLVERS, CbfFilter, CbfParams
from formation_mj.scenario.validation import (
    Invalid,
    at_most,
    choice,
    nonneg,
    positive,
    table,
    type_name,
)

#: Upper bounds of the settings that are plausible at all (beyond them the
#: discretised barrier or the solver is meaningless, not merely aggressive).
_MAX_GAIN = 1e4  # [1/s]
_MAX_DISTANCE = 100.0  # [m]


def _order(v: Any, key: str) -> int:
    if isinstance(v, bool) or v not in (1, 2):
        raise Invalid(key, f"must be 1 or 2, got {type_name(v)} {v!r}")
    return int(v)


def _accel(v: Any, key: str) -> float | str | None:
    if v == "model":
        return "model"
    if v == "none":
        return None
    if isinstance(v, str):
        raise Invalid(key, f"expected a number [rad/s²], \"model\" or \"none\", got {v!r}")
    return at_most(positive, 1e6)(v, key)


def _vars(v: Any, key: str) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise Invalid(key, f"expected an integer, got {type_name(v)} {v!r}")
    if not 2 <= v <= 10_000:
        raise Invalid(key, f"must be in 2..10000, got {v!r}")
    return int(v)


#: The package each external solver needs (``"gi"`` is built in).
_PACKAGES = {"proxsuite": "proxsuite", "proxsuite-sparse": "proxsuite", "osqp": "osqp",
             "clarabel": "clarabel"}


def _solver(options: tuple[str, ...]):
    pick = choice(options)

    def check(v: Any, key: str) -> str:
        name = pick(v, key)
        package = _PACKAGES.get(name)
        if package is not None and importlib.util.find_spec(package) is None:
            raise Invalid(key, f"solver {name!r} needs the {package!r} package, which is not "
                          f"installed (pip install 'formation-mj[solvers]')")
        return name

    return check


_SCHEMA = {
    "safety_distance": at_most(nonneg, _MAX_DISTANCE),
    "gamma": at_most(positive, _MAX_GAIN),
    "gamma2": at_most(positive, _MAX_GAIN),
    "order": _order,
    "projection_distance": at_most(positive, _MAX_DISTANCE),
    "pairs": choice(_PAIR_MODES),
    "range_m": at_most(positive, _MAX_DISTANCE),
    "wheel_accel_max": _accel,
    "leader_weight": at_most(positive, 1e6),
    "slack_penalty": at_most(positive, 1e12),
    "slack_quadratic": at_most(positive, 1e12),
    "solver": _solver(SOLVERS),
    "large_solver": _solver(SOLVERS[1:]),
    "gi_max_vars": _vars,
}


def parse_config(raw: Mapping[str, Any], key: str) -> CbfParams:
    """Validate a ``[safety.cbf]`` table into :class:`CbfParams`.

    Raises
    ------
    Invalid
        An unknown key, a wrong type or a value out of range, naming the key
        path (``safety.cbf.gamma: must be > 0, got -1``).
    """
    values = table(dict(raw), key, _SCHEMA)
    try:
        return replace(CbfParams(), **values)
    except ValueError as exc:  # a combination CbfParams refuses
        raise Invalid(key, str(exc)) from None


class Cbf:
    """The CBF-QP safety filter (:mod:`formation_mj.safety.cbf`) as a scenario filter."""

    description: ClassVar[str] = (
        "CBF-QP safety filter: the least-squares closest wheel commands keeping every "
        "robot-robot and robot-obstacle barrier (point-offset unicycle, exponential CBF on "
        "the actual wheel speeds), within the wheel and acceleration limits")
    signals: ClassVar[tuple[Signal, ...]] = (
        Signal("cbf_delta", "rad/s", "|u - u_nom|: how much the CBF filter changed the "
               "robot's wheel commands", group="CBF filter: command change"),
        Signal("cbf_active", "count", "active barrier constraints touching the robot",
               group="CBF filter: active constraints"),
    )
    metrics: ClassVar[tuple[RobotMetric, ...]] = (
        RobotMetric("max_cbf_delta_rad_s", "cbf_delta", "max", "rad/s",
                    "largest change the CBF filter made to the wheel commands"),
        RobotMetric("rms_cbf_delta_rad_s", "cbf_delta", "rms", "rad/s",
                    "RMS change the CBF filter made to the wheel commands"),
    )

    @classmethod
    def parse_config(cls, table_: Mapping[str, Any], key: str) -> CbfParams:
        """Validate the ``[safety.cbf]`` table (:func:`parse_config`)."""
        return parse_config(table_, key)

    @classmethod
    def label(cls, config: CbfParams | None) -> str:
        """``"cbf, d_s = 0.03 m, γ = 8/s"``."""
        p = config or CbfParams()
        return f"cbf, d_s = {p.safety_distance:g} m, γ = {p.gamma:g}/s"

    def reset(self, setup: ControlSetup) -> None:
        """Build the filter from the compiled model's geometry and the control period."""
        params: CbfParams = setup.config if setup.config is not None else CbfParams()
        g = setup.geometry
        self._filter = CbfFilter(params, g.wheel_radius, g.half_track, g.footprint_radius,
                                 g.wheel_speed_max, g.obstacle_centers, g.obstacle_radii,
                                 setup.control_period, wheel_accel_max=g.wheel_accel_max)
        self._params = params
        self._names = setup.robot_names
        self._steps = self._qp_steps = self._infeasible = self._external = 0
        self._max_slack = 0.0
        self._min_h = np.inf
        self._max_active = self._max_iter = self._largest = 0
        self._status: dict[str, int] = {}

    def filter(self, obs: Observation, cmd: np.ndarray, signals: np.ndarray) -> None:
        """Overwrite ``cmd`` with the QP's answer; record ‖u − u_nom‖ and the active rows."""
        info = self._filter.filter(obs.pose, cmd, obs.wheels, cmd)
        signals[0] = info.delta
        signals[1] = info.active_per_robot
        self._steps += 1
        if info.rows_qp:
            self._qp_steps += 1
            self._status[info.status] = self._status.get(info.status, 0) + 1
            self._max_iter = max(self._max_iter, info.iterations)
            self._largest = max(self._largest, info.largest)
            self._external += int(info.external)
        if info.infeasible:
            self._infeasible += 1
        self._max_slack = max(self._max_slack, info.max_slack)
        self._min_h = min(self._min_h, info.min_h)
        self._max_active = max(self._max_active, info.active)

    def summary(self) -> dict[str, Any]:
        """Run-level numbers for ``metrics.json`` ``safety`` (see the module docstring)."""
        return {
            "infeasible_steps": self._infeasible,
            "steps": self._steps,
            "qp_steps": self._qp_steps,
            "external_solver_steps": self._external,
            "max_slack_m_s": float(self._max_slack),
            "min_barrier_h_m2": float(self._min_h) if np.isfinite(self._min_h) else None,
            "max_active_constraints": self._max_active,
            "max_iterations": self._max_iter,
            "largest_qp_variables": self._largest,
            "solver_status": dict(sorted(self._status.items())),
            "wheel_accel_max_rad_s2": {
                name: None if not np.isfinite(a) else float(a)
                for name, a in zip(self._names, self._filter.accel_dt / self._filter.T,
                                   strict=True)},
        }
