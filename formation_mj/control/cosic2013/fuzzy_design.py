"""The OAC and VAC fuzzy controllers' design: sets and rules (eqs. 6-7, Tables 1-2, Figs. 3-4).

Ćosić et al. 2013, Section 4.2 (obstacle avoiding controller, OAC) and
Section 4.3 (vehicle avoiding controller, VAC). Both are fuzzy logic
controllers whose crisp output is the normalised angular-velocity correction
dw' in [-1, 1]; the caller scales it by the gain (dw = K_OAC dw'_OAC,
dw = K_VAC dw'_VAC) and the combined controller (eqs. 8-9) blends it in.

The paper prints the rule bases (Tables 1-2) but only *draws* the
membership functions (Figs. 3 and 4): the sets here are a documented design
choice, all of whose numbers live in :class:`FuzzyDesign` (``docs/fuzzy.md``
and ``docs/membership_functions.png``). The inference itself (Mamdani:
``min`` for AND, clipping implication, ``max`` aggregation, centroid
defuzzification on skfuzzy's discretised universe; also a **choice**, the
paper only says "FLC") is :mod:`formation_mj.control.cosic2013.fuzzy`; the
same design built with scikit-fuzzy, the independent reference, is
:mod:`formation_mj.control.cosic2013.fuzzy_reference`.

Inputs
------
======================  =====  ==========================================
input                   unit   meaning
======================  =====  ==========================================
gap d_TO / d_TV         m      footprint gap (eq. 6 / eq. 7), < 0 overlapping
bearing a_TO / a_TV     rad    wrap(atan2(...) - phi) in (-pi, pi], > 0 left
closing speed v_TV      m/s    -d/dt d_TV (VAC only), > 0 approaching
======================  =====  ==========================================

Positive dw' turns the robot left (right wheel faster, eq. 8): an object on
the right (bearing < 0) gives dw' > 0.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

Trapezoid = tuple[float, float, float, float]
"""Piecewise-linear set (a, b, c, d): 0 below a, rising to 1 at b, 1 on [b, c],
falling to 0 at d. a == b (or c == d) is a vertical edge / shoulder."""

DISTANCE_LABEL = "close"
BEARING_LABELS: tuple[str, ...] = (
    "right_back",
    "right",
    "right_front",
    "left_front",
    "left",
    "left_back",
)
VELOCITY_LABELS: tuple[str, ...] = ("medium", "large")
OUTPUT_LABELS: tuple[str, ...] = (
    "large_neg",
    "medium_neg",
    "small_neg",
    "small_pos",
    "medium_pos",
    "large_pos",
)

OAC_RULES: tuple[tuple[str, str], ...] = (
    ("right_back", "small_pos"),
    ("right", "medium_pos"),
    ("right_front", "large_pos"),
    ("left_front", "large_neg"),
    ("left", "medium_neg"),
    ("left_back", "small_neg"),
)
"""Table 1 (OAC), (bearing, output); every rule also requires d_TO is close."""

VAC_RULES: tuple[tuple[str, str, str], ...] = (
    ("large", "right_back", "medium_pos"),
    ("large", "right", "large_pos"),
    ("large", "right_front", "large_pos"),
    ("large", "left_front", "large_neg"),
    ("large", "left", "medium_neg"),
    ("large", "left_back", "small_neg"),
    ("medium", "right_back", "small_pos"),
    ("medium", "right", "medium_pos"),
    ("medium", "right_front", "large_pos"),
    ("medium", "left_front", "large_neg"),
    ("medium", "left", "medium_neg"),
    ("medium", "left_back", "small_neg"),
)
"""Table 2 (VAC) exactly as printed, (closing velocity, bearing, output); every
rule also requires d_TV is close. The Large row is not mirror-symmetric
(right_back -> medium_pos but left_back -> small_neg; right -> large_pos but
left -> medium_neg); it is kept as printed."""

@dataclass(frozen=True)
class FuzzyDesign:
    """Every numeric parameter of the OAC/VAC membership functions (Figs. 3-4).

    The paper only draws the sets; these defaults are this project's choice
    (``docs/fuzzy.md``). The activation distance d_k is *not* here: it is a
    per-robot constructor parameter of :class:`ObstacleFuzzy` /
    :class:`VehicleFuzzy` (paper: d_kO = 0.6 m leader, 0.4 m followers;
    d_kV = 0.6 m).

    Attributes
    ----------
    distance_universe : tuple[float, float]
        (lower, upper) ends of the gap universe of d_TO, d_TV [m]. ``close``
        is 1 for gap <= 0 and falls linearly to 0 at d_k, so it needs
        ``lower < 0 < d_k < upper``.
    distance_points : int
        Samples of the gap universe. Both implementations fuzzify by linear
        interpolation of the sets' samples (as skfuzzy does); the breakpoints
        0 and d_k are always added, so the count only changes rounding.
    bearing_peaks : tuple[float, ...]
        Six increasing peaks in (-pi, pi) [rad] of right_back, right,
        right_front, left_front, left, left_back. Neighbouring triangles
        overlap so that the memberships sum to 1; right_back is 1 on
        [-pi, peak_0] and left_back 1 on [peak_5, pi] (back sets saturate).
    bearing_points : int
        Samples of the bearing universe [-pi, pi] (breakpoints always added).
    velocity_universe : tuple[float, float]
        (lower, upper) ends of the closing-velocity universe of v_TV [m/s];
        the default +-3.3 m/s covers two followers head-on at their top speed
        (2 x 27 rad/s x 0.06 m = 3.24 m/s).
    velocity_ramp : tuple[float, float]
        (v_lo, v_hi) [m/s]: ``medium`` is 1 for v_TV <= v_lo and falls to 0 at
        v_hi; ``large`` is its complement (0 below v_lo, 1 above v_hi).
        Default (0.3, 1.5): crossover at 0.9 m/s, the leader's top speed
        (15 rad/s x 0.06 m), full ``large`` near a follower's top speed
        (1.62 m/s).
    velocity_points : int
        Samples of the velocity universe (breakpoints always added).
    output_small, output_medium, output_large : tuple[float, float, float]
        Triangles (left foot, peak, right foot) of small_pos, medium_pos and
        large_pos on the output universe [-1, 1]; the negative sets are their
        mirror images. Default: peaks at 1/3, 2/3, 1 with half-width 1/3
        (large_pos is a right shoulder ending at the universe end 1).
    output_points : int
        Samples of the output universe [-1, 1]. Unlike the input counts this
        one changes the result: the centroid is taken, as in skfuzzy, over the
        piecewise-linear interpolant of the aggregated set through these
        samples, the set breakpoints and the points where each clipped set
        crosses its cut level.
    """

    distance_universe: tuple[float, float] = (-0.5, 1.5)
    distance_points: int = 201
    bearing_peaks: tuple[float, ...] = (
        -5.0 * math.pi / 6.0,
        -math.pi / 2.0,
        -math.pi / 6.0,
        math.pi / 6.0,
        math.pi / 2.0,
        5.0 * math.pi / 6.0,
    )
    bearing_points: int = 361
    velocity_universe: tuple[float, float] = (-3.3, 3.3)
    velocity_ramp: tuple[float, float] = (0.3, 1.5)
    velocity_points: int = 661
    output_small: tuple[float, float, float] = (0.0, 1.0 / 3.0, 2.0 / 3.0)
    output_medium: tuple[float, float, float] = (1.0 / 3.0, 2.0 / 3.0, 1.0)
    output_large: tuple[float, float, float] = (2.0 / 3.0, 1.0, 1.0)
    output_points: int = 201

    def __post_init__(self) -> None:
        lo, hi = self.distance_universe
        if not lo < 0.0 < hi:
            raise ValueError(f"distance_universe must satisfy lower < 0 < upper, got {lo, hi}")
        peaks = self.bearing_peaks
        if len(peaks) != len(BEARING_LABELS):
            raise ValueError(f"bearing_peaks needs {len(BEARING_LABELS)} values, got {peaks}")
        if not (-math.pi < peaks[0] and peaks[-1] < math.pi) or any(
            p >= q for p, q in itertools.pairwise(peaks)
        ):
            raise ValueError(f"bearing_peaks must increase strictly inside (-pi, pi): {peaks}")
        v_lo, v_hi = self.velocity_universe
        r_lo, r_hi = self.velocity_ramp
        if not v_lo < r_lo < r_hi < v_hi:
            raise ValueError(
                "need velocity_universe[0] < velocity_ramp[0] < velocity_ramp[1] < "
                f"velocity_universe[1], got {self.velocity_universe}, {self.velocity_ramp}"
            )
        for name in ("output_small", "output_medium", "output_large"):
            a, b, c = getattr(self, name)
            if not (-1.0 <= a < b <= c <= 1.0 and (b < c or c == 1.0)):
                raise ValueError(
                    f"{name} must be a triangle -1 <= a < b <= c <= 1 (b == c only at 1), "
                    f"got {(a, b, c)}"
                )
        for name in ("distance_points", "bearing_points", "velocity_points", "output_points"):
            if getattr(self, name) < 2:
                raise ValueError(f"{name} must be >= 2")

    # -- the sets, as (a, b, c, d) trapezoids -----------------------------------------------

    def distance_set(self, activation_distance: float) -> Trapezoid:
        """``close`` of d_TO / d_TV (eqs. 6, 7) for activation distance d_k [m].

        1 on [lower, 0], linear to 0 at d_k; (lower, lower, 0, d_k).
        """
        d_k = float(activation_distance)
        lo, hi = self.distance_universe
        if not 0.0 < d_k < hi:
            raise ValueError(f"activation distance must lie in (0, {hi}) m, got {d_k}")
        return (lo, lo, 0.0, d_k)

    def bearing_sets(self) -> tuple[Trapezoid, ...]:
        """Six sets of a_TO / a_TV [rad] in :data:`BEARING_LABELS` order (Tables 1-2)."""
        p = (-math.pi, *self.bearing_peaks, math.pi)
        sets = [(p[i], p[i + 1], p[i + 1], p[i + 2]) for i in range(len(BEARING_LABELS))]
        sets[0] = (-math.pi, -math.pi, p[1], p[2])
        sets[-1] = (p[-3], p[-2], math.pi, math.pi)
        return tuple(sets)

    def velocity_sets(self) -> tuple[Trapezoid, ...]:
        """``medium`` and ``large`` of v_TV [m/s] (Table 2), :data:`VELOCITY_LABELS` order."""
        v_lo, v_hi = self.velocity_universe
        r_lo, r_hi = self.velocity_ramp
        return ((v_lo, v_lo, r_lo, r_hi), (r_lo, r_hi, v_hi, v_hi))

    def output_sets(self) -> tuple[Trapezoid, ...]:
        """Six sets of dw' on [-1, 1] in :data:`OUTPUT_LABELS` order (Tables 1-2)."""
        tri = (self.output_small, self.output_medium, self.output_large)
        pos = [(a, b, b, c) for a, b, c in tri]
        neg = [(-d, -c, -b, -a) for a, b, c, d in pos]
        return (neg[2], neg[1], neg[0], pos[0], pos[1], pos[2])

    # -- universes ------------------------------------------------------------------------

    def distance_universe_array(self, activation_distance: float) -> NDArray[np.float64]:
        """Sampled gap universe [m], including the breakpoints 0 and d_k."""
        lo, hi = self.distance_universe
        return _universe(lo, hi, self.distance_points, self.distance_set(activation_distance))

    def bearing_universe_array(self) -> NDArray[np.float64]:
        """Sampled bearing universe [-pi, pi] [rad], including every set breakpoint."""
        return _universe(-math.pi, math.pi, self.bearing_points, *self.bearing_sets())

    def velocity_universe_array(self) -> NDArray[np.float64]:
        """Sampled closing-velocity universe [m/s], including the ramp ends."""
        lo, hi = self.velocity_universe
        return _universe(lo, hi, self.velocity_points, *self.velocity_sets())

    def output_universe_array(self) -> NDArray[np.float64]:
        """Sampled output universe [-1, 1], including every set breakpoint.

        Shared by the evaluators and the skfuzzy reference: the centroid
        depends on it.
        """
        return _universe(-1.0, 1.0, self.output_points, *self.output_sets())


def _universe(lo: float, hi: float, points: int, *sets: Trapezoid) -> NDArray[np.float64]:
    """``linspace(lo, hi, points)`` united with the sets' breakpoints (sorted, unique)."""
    breaks = np.asarray(sets, dtype=float).ravel()
    return np.union1d(np.linspace(lo, hi, points), breaks[(breaks >= lo) & (breaks <= hi)])


def trapezoid_membership(x: ArrayLike, sets: Sequence[Trapezoid]) -> NDArray[np.float64]:
    """Memberships of x in trapezoidal sets, shape ``(len(sets),) + x.shape``.

    Parameters
    ----------
    x : array_like
        Crisp values (any unit; the sets' unit).
    sets : sequence of (a, b, c, d)
        Sets as returned by the :class:`FuzzyDesign` methods. a == b means
        1 for every x >= a on the rising side (vertical edge), likewise c == d.

    Returns
    -------
    ndarray
        Membership degrees in [0, 1], one row per set.
    """
    return _SetArrays.of(sets).membership(np.asarray(x, dtype=float))


@dataclass(frozen=True)
class _SetArrays:
    """A group of k trapezoids as (k, 1) column arrays, for vectorised evaluation."""

    a: NDArray[np.float64]
    b: NDArray[np.float64]
    c: NDArray[np.float64]
    d: NDArray[np.float64]
    inv_rise: NDArray[np.float64]  # 1/(b - a), 0 where a == b
    inv_fall: NDArray[np.float64]  # 1/(d - c), 0 where c == d

    @classmethod
    def of(cls, sets: Sequence[Trapezoid]) -> _SetArrays:
        a, b, c, d = (np.asarray(col, dtype=float)[:, None] for col in zip(*sets, strict=True))
        rise, fall = b - a, d - c
        inv_rise = np.divide(1.0, rise, out=np.zeros_like(rise), where=rise > 0)
        inv_fall = np.divide(1.0, fall, out=np.zeros_like(fall), where=fall > 0)
        for arr in (a, b, c, d, inv_rise, inv_fall):
            arr.flags.writeable = False
        return cls(a, b, c, d, inv_rise, inv_fall)

    def membership(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """mu(x) of every set, shape ``(k,) + x.shape`` (x of any shape)."""
        shape = x.shape
        xf = x.reshape(1, -1)
        rise = np.where(xf >= self.b, 1.0, (xf - self.a) * self.inv_rise)
        fall = np.where(xf <= self.c, 1.0, (self.d - xf) * self.inv_fall)
        # min(rise, fall) <= 1 by construction; only the feet need clipping at 0.
        return np.maximum(np.minimum(rise, fall), 0.0).reshape((-1, *shape))


def _sample_like_skfuzzy(x: NDArray[np.float64], s: Trapezoid) -> NDArray[np.float64]:
    """Set s sampled on universe x with the arithmetic of skfuzzy's ``trimf``/``trapmf``.

    Bit-for-bit the samples :func:`build_skfuzzy_oac` / :func:`build_skfuzzy_vac`
    get from ``skfuzzy.trimf(x, [a, b, d])`` (b == c) or ``trapmf(x, [a, b, c, d])``.
    Every breakpoint is a sample, so the linear interpolant of the samples *is*
    the trapezoid; sampling only fixes the rounding.
    """
    a, b, c, d = (float(v) for v in s)
    y = np.zeros(x.size)
    if b == c:  # trimf
        if a != b:
            m = (a < x) & (x < b)
            y[m] = (x[m] - a) / (b - a)
        if b != d:
            m = (b < x) & (x < d)
            y[m] = (d - x[m]) / (d - b)
        y[x == b] = 1.0
        return y
    y[:] = 1.0  # trapmf: plateau, then the two trimf flanks
    left = x <= b
    y[left] = 0.0
    if a != b:
        m = left & (a < x) & (x < b)
        y[m] = (x[m] - a) / (b - a)
    y[x == b] = 1.0
    right = x >= c
    y[right] = 0.0
    if c != d:
        m = right & (c < x) & (x < d)
        y[m] = (d - x[m]) / (d - c)
    y[x == c] = 1.0
    y[(x < a) | (x > d)] = 0.0
    return y


