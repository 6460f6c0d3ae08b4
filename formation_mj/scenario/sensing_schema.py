"""The ``[sensing]``, ``[comms]`` and ``[actuation]`` tables (docs/sensing.md).

Every key is optional; a scenario without these tables is the ideal testbed
(the controllers see the true poses, at once). The older ``[noise]``
``position_std`` / ``heading_std`` are the same model as
``[sensing.pose] std_m`` / ``heading_std_rad`` with a fix every control step
and no latency; a scenario may give them in one place only.

Times are counted in control periods h: a rate's period and a latency must
be whole numbers of them (an error names the key otherwise; nothing is
rounded).
"""

from __future__ import annotations

import math
from typing import Any

from formation_mj.scenario.params import (
    ESTIMATORS,
    MAX_DURATION_S,
    NEIGHBOUR_SOURCES,
    OBSTACLE_SOURCES,
    ActuationConfig,
    CommsConfig,
    EkfSettings,
    EncoderSensing,
    GyroSensing,
    LidarSensing,
    NoiseConfig,
    PoseSensing,
    SensingConfig,
)
from formation_mj.scenario.validation import (
    Invalid,
    at_most,
    boolean,
    choice,
    fraction,
    nonneg,
    positive,
    table,
    type_name,
)

#: Longest latency accepted [s]; most rays per scan; most encoder ticks per revolution.
MAX_LATENCY_S = 10.0
MAX_RAYS = 10_000
MAX_TICKS = 10_000_000
_SAMPLINGS = ("distance", "progress")


def _count(low: int, high: int):
    def check(v: Any, key: str) -> int:
        if isinstance(v, bool) or not isinstance(v, int):
            raise Invalid(key, f"expected an integer, got {type_name(v)} {v!r}")
        if not low <= v <= high:
            raise Invalid(key, f"must be in {low}..{high}, got {v!r}")
        return int(v)

    return check


_POSE = {"std_m": at_most(nonneg, 10.0, " m"), "heading_std_rad": at_most(nonneg, 2 * math.pi,
                                                                        " rad"),
         "heading": boolean, "rate_hz": at_most(positive, 1e4, " Hz"),
         "latency_s": at_most(nonneg, MAX_LATENCY_S, " s")}
_ENCODERS = {"ticks_per_rev": _count(0, MAX_TICKS)}
_GYRO = {"std_rad_s": at_most(nonneg, 100.0, " rad/s"),
         "bias_rad_s": at_most(nonneg, 100.0, " rad/s")}
_EKF = {"q_xy": at_most(positive, 1.0, " m²"), "q_phi": at_most(positive, 10.0, " rad²")}
_LIDAR = {"rays": _count(1, MAX_RAYS), "range_m": at_most(positive, 100.0, " m"),
          "std_m": at_most(nonneg, 10.0, " m"), "dropout": fraction,
          "margin_m": at_most(nonneg, 10.0, " m")}
_COMMS = {"rate_hz": at_most(positive, 1e4, " Hz"),
          "latency_s": at_most(nonneg, MAX_LATENCY_S, " s"), "loss": fraction}
_ACTUATION = {"latency_s": at_most(nonneg, MAX_LATENCY_S, " s")}
_SUBTABLES = {"pose": (_POSE, PoseSensing), "encoders": (_ENCODERS, EncoderSensing),
              "gyro": (_GYRO, GyroSensing), "ekf": (_EKF, EkfSettings),
              "lidar": (_LIDAR, LidarSensing)}


def period_steps(rate_hz: float | None, period: float, key: str) -> int:
    """Control periods between two samples at ``rate_hz`` (None: 1), exactly.

    Raises
    ------
    Invalid
        1 / rate_hz is shorter than the control period, not a whole number of them, or
        longer than the longest run.
    """
    if rate_hz is None:
        return 1
    if 1.0 / rate_hz > MAX_DURATION_S:
        raise Invalid(key, f"{rate_hz:g} Hz is slower than one per {MAX_DURATION_S:g} s (the "
                      f"longest run)")
    ratio = 1.0 / (rate_hz * period)
    whole = round(ratio)
    if whole < 1:
        raise Invalid(key, f"{rate_hz:g} Hz is faster than the control rate "
                      f"({1.0 / period:g} Hz)")
    if abs(ratio - whole) > 1e-9 * max(1.0, ratio):
        raise Invalid(key, f"1/{rate_hz:g} Hz = {1.0 / rate_hz:g} s is not a whole number of "
                      f"control periods ({period:g} s); formation-mj does not round it")
    return whole


def latency_steps(latency_s: float, period: float, key: str) -> int:
    """Control periods of a latency, exactly (see :func:`period_steps`)."""
    ratio = latency_s / period
    whole = round(ratio)
    if abs(ratio - whole) > 1e-9 * max(1.0, ratio):
        raise Invalid(key, f"{latency_s:g} s is not a whole number of control periods "
                      f"({period:g} s); formation-mj does not round it")
    return whole


def parse_sensing(raw: Any, noise: NoiseConfig, period: float) -> SensingConfig:
    """``[sensing]`` with the older ``[noise]`` pose noise folded in."""
    if not isinstance(raw, dict):
        raise Invalid("sensing", f"expected a table, got {type_name(raw)}")
    raw = dict(raw)
    given = bool(raw)
    subs = {k: raw.pop(k) for k in list(raw) if k in _SUBTABLES}
    top = table(raw, "sensing", {"estimator": choice(ESTIMATORS),
                                 "obstacles": choice(OBSTACLE_SOURCES),
                                 "neighbours": choice(NEIGHBOUR_SOURCES),
                                 "path_sampling": choice(_SAMPLINGS)})
    parts: dict[str, Any] = {}
    for name, (schema, cls) in _SUBTABLES.items():
        sub = subs.get(name, {})
        if not isinstance(sub, dict):
            raise Invalid(f"sensing.{name}", f"expected a table, got {type_name(sub)}")
        parts[name] = cls(**table(sub, f"sensing.{name}", schema))
    pose = parts["pose"]
    pose_given = {k for k in subs.get("pose", {}) if k in ("std_m", "heading_std_rad")}
    for old, new in (("position_std", "std_m"), ("heading_std", "heading_std_rad")):
        if getattr(noise, old) and pose_given:
            raise Invalid(f"noise.{old}", f"the pose fixes' noise is set in [sensing.pose] "
                          f"({', '.join(sorted(pose_given))}); give it there only "
                          f"(noise.{old} is the older name of sensing.pose.{new})")
    if noise.position_std or noise.heading_std:
        pose = PoseSensing(std_m=noise.position_std, heading_std_rad=noise.heading_std,
                           heading=pose.heading, rate_hz=pose.rate_hz,
                           latency_s=pose.latency_s)
    period_steps(pose.rate_hz, period, "sensing.pose.rate_hz")
    latency_steps(pose.latency_s, period, "sensing.pose.latency_s")
    estimator = top.get("estimator", "none")
    if not pose.heading and estimator == "none":
        raise Invalid("sensing.pose.heading", "position-only fixes need an estimator to "
                      "give the heading (sensing.estimator = \"ekf\")")
    return SensingConfig(estimator=estimator, obstacles=top.get("obstacles", "map"),
                         neighbours=top.get("neighbours", "truth"),
                         path_sampling=top.get("path_sampling"), pose=pose,
                         encoders=parts["encoders"], gyro=parts["gyro"], ekf=parts["ekf"],
                         lidar=parts["lidar"], given=given)


def parse_comms(raw: Any, period: float) -> CommsConfig:
    cfg = CommsConfig(**table(raw, "comms", _COMMS))
    period_steps(cfg.rate_hz, period, "comms.rate_hz")
    latency_steps(cfg.latency_s, period, "comms.latency_s")
    return cfg


def parse_actuation(raw: Any, period: float) -> ActuationConfig:
    cfg = ActuationConfig(**table(raw, "actuation", _ACTUATION))
    latency_steps(cfg.latency_s, period, "actuation.latency_s")
    return cfg
