"""Pose measurement and wheel actuation noise of ``[noise]``, seeded.

The controllers see the measured poses; the record keeps the true ones.
"""

from __future__ import annotations

import numpy as np

from formation_mj.scenario import Scenario
from formation_mj.world.geometry import wrap_angle


class SensorActuatorNoise:
    """White Gaussian noise on the measured poses and on the wheel commands.

    Parameters
    ----------
    rng : the run's noise stream.
    pose_std : (3,) standard deviations of x, y [m] and φ [rad].
    wheel_std : standard deviation of the actuation error [rad/s].
    """

    def __init__(self, rng: np.random.Generator, pose_std: np.ndarray,
                 wheel_std: float) -> None:
        self._rng = rng
        self._pose_std = pose_std
        self._wheel_std = wheel_std

    @classmethod
    def from_scenario(cls, sc: Scenario, rng: np.random.Generator) -> SensorActuatorNoise | None:
        """The scenario's noise, or None when it has none (the noise-free loop)."""
        nz = sc.noise
        if nz.position_std == 0.0 and nz.heading_std == 0.0 and nz.wheel_speed_std == 0.0:
            return None
        return cls(rng, np.array([nz.position_std, nz.position_std, nz.heading_std]),
                   nz.wheel_speed_std)

    def measure(self, pose: np.ndarray) -> np.ndarray:
        """Measured poses (n, 3): truth + white Gaussian noise, heading wrapped."""
        if not self._pose_std.any():
            return pose
        out = pose + self._rng.standard_normal(pose.shape) * self._pose_std
        out[:, 2] = wrap_angle(out[:, 2])
        return out

    def actuate(self, cmd: np.ndarray) -> np.ndarray:
        """Wheel commands (n, 2) with the actuation error added [rad/s]."""
        if self._wheel_std == 0.0:
            return cmd
        return cmd + self._rng.standard_normal(cmd.shape) * self._wheel_std
