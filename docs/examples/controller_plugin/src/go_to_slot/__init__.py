"""``go_to_slot``: every robot steers proportionally toward its reference, no avoidance.

The naive lower bound every avoidance controller of formation-mj should
beat. The leader's reference is the planned trajectory at the current time;
each follower's is its formation slot (p_i, q_i) of Ćosić et al. (2013),
eq. (2), on the leader's realised path. For every robot, with e = (x* - x,
y* - y) and v_ref the reference's velocity:

    u   = v_ref + k_position · e                  wanted velocity [m/s]
    α   = wrap(atan2(u_y, u_x) - φ)                heading error [rad]
    v   = |u| · max(cos α, 0)                      forward speed [m/s]
    ω   = k_heading · α                            yaw rate [rad/s]
    ω_R = (v + b ω) / r,   ω_L = (v - b ω) / r     wheel speeds (eq. 1 inverted)

and both wheels are scaled by one factor to the wheel limit (keeps the
curvature). r, b and the limits come from the compiled model through the
setup. Nothing looks at obstacles or other robots.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from formation_mj.control.interface import (
    ControlSetup,
    Observation,
    Signal,
    StepOutput,
)
from formation_mj.control.references import LeaderPath, slot_poses
from formation_mj.scenario.validation import positive, table


@dataclass(frozen=True)
class GoToSlotConfig:
    """``[control.go_to_slot]``.

    Attributes
    ----------
    k_position : gain on the position error [1/s].
    k_heading : gain on the heading error [1/s].
    """

    k_position: float = 2.0
    k_heading: float = 4.0


class GoToSlot:
    """Each robot steers proportionally toward its reference; no avoidance at all."""

    description: ClassVar[str] = ("naive lower bound: each robot steers proportionally to its "
                                  "reference (leader: the plan; followers: eq. 2 slots), "
                                  "no avoidance")
    signals: ClassVar[tuple[Signal, ...]] = (
        Signal("speed", "m/s", "commanded forward speed v", "go_to_slot"),
        Signal("heading_error", "rad", "heading error α to the wanted velocity", "go_to_slot"),
    )
    modes: ClassVar[tuple[str, ...]] = ("formation",)
    metrics: ClassVar[tuple[Any, ...]] = ()

    @classmethod
    def parse_config(cls, raw: dict[str, Any], key: str) -> GoToSlotConfig:
        """Validate ``[control.go_to_slot]`` (unknown keys are errors naming the key)."""
        return GoToSlotConfig(**table(raw, key, {"k_position": positive,
                                                 "k_heading": positive}))

    def reset(self, setup: ControlSetup) -> None:
        self._cfg = setup.config or GoToSlotConfig()
        g = setup.geometry
        self._r, self._b, self._wmax = g.wheel_radius, g.half_track, g.wheel_speed_max
        self._plan = setup.plan
        self._p, self._q = setup.p, setup.q
        self._h = setup.control_period
        self._path = LeaderPath(setup.start[0], capacity=setup.steps + 1)
        self._prev: np.ndarray | None = None

    def step(self, obs: Observation, out: StepOutput) -> None:
        pose = obs.pose
        n = pose.shape[0]
        self._path.append(pose[0])
        ref = np.empty((n, 3))
        v_ref = np.zeros((n, 2))
        xy, phi, vel = self._plan.sample(np.array([obs.t]))
        ref[0, :2], ref[0, 2], v_ref[0] = xy[0], phi[0], vel[0]
        if n > 1:
            ref[1:, :2], ref[1:, 2] = slot_poses(self._path, self._p, self._q)
            if self._prev is not None:
                v_ref[1:] = (ref[1:, :2] - self._prev) / self._h
            self._prev = ref[1:, :2].copy()
        e = ref[:, :2] - pose[:, :2]
        u = v_ref + self._cfg.k_position * e
        alpha = np.angle(np.exp(1j * (np.arctan2(u[:, 1], u[:, 0]) - pose[:, 2])))
        v = np.hypot(u[:, 0], u[:, 1]) * np.maximum(np.cos(alpha), 0.0)
        w = self._cfg.k_heading * alpha
        right = (v + self._b * w) / self._r
        left = (v - self._b * w) / self._r
        peak = np.maximum(np.abs(left), np.abs(right))
        scale = np.maximum(peak / self._wmax, 1.0)
        out.cmd[:, 0], out.cmd[:, 1] = left / scale, right / scale
        out.saturated[:] = scale > 1.0
        out.reference[:] = ref
        out.signals[0], out.signals[1] = v / scale, alpha
        out.mode[0] = 0
