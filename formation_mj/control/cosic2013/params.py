"""The paper's gains (eqs. 10-11) and the ``[control.cosic2013]`` table.

Every gain of the paper's controllers has its default here, once, as frozen
dataclasses. Names follow the paper's notation (Ćosić et al. 2013, eqs. 3-11),
so ``[control.cosic2013.followers] k_oac = 21`` reads like the paper's
``K_ΔOAC = 21``. The older spelling of the same keys, ``[control] preset``,
``[control] saturation``, ``[control.leader]`` and ``[control.followers]``,
is accepted as an alias (``Cosic2013.control_aliases``).

Two gain presets are defined, selected by ``preset``:

``"paper"``
    Eqs. (10)-(11) verbatim: a_v = 66.68, a_phi = 9.33. a_v is four times the
    kinematic value 1/r = 16.67 rad/m and a_phi 3.7 times b/r = 2.5, so the
    unsaturated heading loop of eq. (5) has a per-period gain of
    (r/b)·a_phi = 3.73 > 2: it is only held by wheel saturation (bang-bang).
``"smooth"``
    The documented well-behaved alternative: a_v = 1/r (eq. (4) inverts
    eq. (1) exactly for the speed) and a_phi = 0.2·b/r, so the heading error
    of eq. (5) closes by 20 % per control period (a time constant of about
    45 ms at Ts = 0.01 s, which the wheels can follow without sitting on
    their limits). r and b are each robot's, read from the compiled model.
    Everything else as the paper.

See README "Gain presets" for what each does on both plants, measured.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

from formation_mj.scenario.validation import (
    Checker,
    Invalid,
    at_most,
    choice,
    fraction,
    nonneg,
    positive,
    table,
)

#: Names of the selectable gain presets.
PRESETS: tuple[str, ...] = ("paper", "smooth")
#: Saturation policies of eq. (9)'s output (the kernels take their index).
SATURATIONS: tuple[str, ...] = ("clip", "scale")
#: What the controllers' distances (eqs. 6, 7, 9, 11, the switching) subtract: the
#: model's bumper radius, or the paper's robot dimension b (the half track).
FOOTPRINTS: tuple[str, ...] = ("bumper", "b")
#: How v* (eq. 2) and the velocities of eq. (7) are taken from consecutive poses.
DERIVATIVES: tuple[str, ...] = ("difference", "filtered")


def gain(default: float, check: Checker) -> Any:
    """A gain field: its default and, next to it, the checker of its scenario key."""
    return field(default=default, metadata={"check": check})


@dataclass(frozen=True)
class LeaderGains:
    """Leader controller parameters, eq. (10).

    Attributes
    ----------
    kp : TTC proportional gain Kp [1/s].
    ti : TTC integral time constant Ti [s].
    k : dead-zone shrink gain k [s/m]: d = min(d0, d0 / (k |v*|)).
    d0 : dead-zone size at rest d0 [m].
    a_v : weight of |v_z| in the wheel command, eq. (4) [rad/m].
    a_phi : weight of Δφ_z in the wheel command, eq. (4) [rad/rad] (wheel rad/s per rad/s).
    k_oac : OAC output gain K_ΔOAC [rad/s], eq. (6).
    k1_min : minimum TTC weight K1_min, eq. (9).
    k2_max : maximum OAC weight K2_max, eq. (9).
    d_ko : OAC activation distance d_kO [m], eq. (9).
    """

    kp: float = gain(5.0, positive)
    ti: float = gain(0.5, positive)
    k: float = gain(10.0, positive)
    d0: float = gain(0.05, positive)
    a_v: float = gain(66.68, positive)
    a_phi: float = gain(9.33, positive)
    k_oac: float = gain(7.5, nonneg)
    k1_min: float = gain(0.5, fraction)
    k2_max: float = gain(0.7, fraction)
    d_ko: float = gain(0.6, positive)


@dataclass(frozen=True)
class FollowerGains:
    """Followers' controller parameters, eq. (11).

    The paper prints only Kp's schedule, the OAC/VAC gains and the CC
    weights for the followers; **choice**: the other TTC gains (Ti, k, d0,
    a_v, a_phi) are the leader's.

    Attributes
    ----------
    kp_min, kp_max : scheduled Kp range [1/s]; Kp = kp_max at d_min <= d_c1,
        kp_min at d_min >= d_c2, linear between (eq. 11).
    d_c1, d_c2 : Kp schedule distances [m].
    ti, k, d0, a_v, a_phi : as :class:`LeaderGains`.
    k_oac : OAC output gain [rad/s].
    k_vac : VAC output gain K_ΔVAC [rad/s], eq. (7).
    k1_min, k2_max, k3_max : CC weights, eq. (9).
    d_ko, d_kv : OAC / VAC activation distances [m].
    """

    kp_min: float = gain(2.0, nonneg)
    kp_max: float = gain(8.0, positive)
    d_c1: float = gain(0.225, nonneg)
    d_c2: float = gain(0.6, positive)
    ti: float = gain(0.5, positive)
    k: float = gain(10.0, positive)
    d0: float = gain(0.05, positive)
    a_v: float = gain(66.68, positive)
    a_phi: float = gain(9.33, positive)
    k_oac: float = gain(21.0, nonneg)
    k_vac: float = gain(27.0, nonneg)
    k1_min: float = gain(0.5, fraction)
    k2_max: float = gain(0.8, fraction)
    k3_max: float = gain(0.8, fraction)
    d_ko: float = gain(0.4, positive)
    d_kv: float = gain(0.6, positive)


def preset_gains(preset: str, wheel_radius: float, half_track: float) -> dict[str, float]:
    """The gains a preset sets, for a robot of wheel radius r [m] and half track b [m].

    ``"paper"`` sets none (the dataclass defaults are eq. (10)-(11)); ``"smooth"``
    sets a_v = 1/r [rad/m] and a_phi = 0.2·b/r.
    """
    if preset == "smooth":
        return {"a_v": 1.0 / wheel_radius, "a_phi": 0.2 * half_track / wheel_radius}
    if preset == "paper":
        return {}
    raise ValueError(f"unknown preset {preset!r} (expected one of {PRESETS})")


Values = tuple[tuple[str, float], ...]


@dataclass(frozen=True)
class Cosic2013Config:
    """The validated ``[control.cosic2013]`` table.

    Attributes
    ----------
    preset : the gain preset the defaults start from (:data:`PRESETS`).
    saturation : ``"clip"`` each wheel to ±ω_max (what a motor driver does)
        or ``"scale"`` both wheels by one factor (keeps the curvature).
    heading_ts : the T_s that divides the heading error in eq. (5) [s];
        None: the control period (the paper's "sampling time").
    footprint : ``"bumper"`` (the model's bumper radius, 0.18 m: what touches)
        or ``"b"`` (the paper's robot dimension b = the half track, 0.15 m,
        with which the paper tuned d_kO, d_kV, d_c1, d_c2): the distance the
        controllers subtract in eqs. (6), (7), (9), (11) and the switching.
        The bumper stays the physical collider.
    derivative : ``"difference"`` (the paper's reading: v* of eq. (2) and the
        robots' velocities of eq. (7) are one-period backward differences of
        consecutive poses) or ``"filtered"`` (the same through a first-order
        low-pass of time constant ``derivative_tau``).
    derivative_tau : the filter's time constant τ [s]: v ← v + h/(τ+h)·(v_raw − v).
    leader, followers : the gains the scenario sets itself, over the preset.
    """

    preset: str = "paper"
    saturation: str = "clip"
    heading_ts: float | None = None
    footprint: str = "bumper"
    derivative: str = "difference"
    derivative_tau: float = 0.1
    leader: Values = ()
    followers: Values = field(default=())

    def gains(self, wheel_radius: float, half_track: float) -> tuple[LeaderGains, FollowerGains]:
        """The gains in effect for a robot of wheel radius r and half track b [m]."""
        base = preset_gains(self.preset, wheel_radius, half_track)
        return (LeaderGains(**{**base, **dict(self.leader)}),
                FollowerGains(**{**base, **dict(self.followers)}))

    def as_dict(self) -> dict[str, Any]:
        """For ``metrics.json``: the preset, the policy and the scenario's own gains."""
        return {"preset": self.preset, "saturation": self.saturation,
                "heading_ts": self.heading_ts, "footprint": self.footprint,
                "derivative": self.derivative, "derivative_tau": self.derivative_tau,
                "leader": dict(self.leader), "followers": dict(self.followers)}


def _gain_schema(cls: type) -> dict[str, Checker]:
    return {f.name: f.metadata["check"] for f in fields(cls)}


def _gains_table(raw: Any, key: str, cls: type) -> Values:
    if isinstance(raw, dict) and "wheel_speed_max" in raw:
        robot = "leader" if cls is LeaderGains else "followers[i]"
        raise Invalid(f"{key}.wheel_speed_max", f"a wheel limit is the robot's, not a gain: "
                                                f"set {robot}.wheel_speed_max")
    return tuple(table(raw, key, _gain_schema(cls)).items())


def parse_config(raw: Mapping[str, Any], key: str) -> Cosic2013Config:
    """Validate a ``[control.cosic2013]`` table.

    Raises
    ------
    Invalid
        An unknown key, a wrong type or range (key path from ``key``), or
        d_c2 <= d_c1, kp_min > kp_max.
    """
    top = table(dict(raw), key, {"preset": choice(PRESETS), "saturation": choice(SATURATIONS),
                                 "heading_ts": at_most(positive, 100.0, " s"),
                                 "footprint": choice(FOOTPRINTS),
                                 "derivative": choice(DERIVATIVES),
                                 "derivative_tau": at_most(positive, 100.0, " s"),
                                 "leader": lambda v, k: v, "followers": lambda v, k: v})
    cfg = Cosic2013Config(
        preset=top.get("preset", Cosic2013Config.preset),
        saturation=top.get("saturation", Cosic2013Config.saturation),
        heading_ts=top.get("heading_ts"),
        footprint=top.get("footprint", Cosic2013Config.footprint),
        derivative=top.get("derivative", Cosic2013Config.derivative),
        derivative_tau=top.get("derivative_tau", Cosic2013Config.derivative_tau),
        leader=_gains_table(top.get("leader", {}), f"{key}.leader", LeaderGains),
        followers=_gains_table(top.get("followers", {}), f"{key}.followers", FollowerGains),
    )
    fg = FollowerGains(**dict(cfg.followers))
    if fg.d_c2 <= fg.d_c1:
        raise Invalid(f"{key}.followers.d_c2", f"must be > d_c1 = {fg.d_c1}, got {fg.d_c2}")
    if fg.kp_min > fg.kp_max:
        raise Invalid(f"{key}.followers.kp_min",
                      f"must be <= kp_max = {fg.kp_max}, got {fg.kp_min}")
    return cfg
