"""Mamdani fuzzy controllers of the OAC (eq. 6, Table 1) and the VAC (eq. 7, Table 2).

Ćosić et al. 2013, Section 4.2 (obstacle avoiding controller, OAC) and
Section 4.3 (vehicle avoiding controller, VAC). Both are fuzzy logic
controllers whose crisp output is the normalised angular-velocity correction
dw' in [-1, 1]; the caller scales it by the gain (dw = K_OAC dw'_OAC,
dw = K_VAC dw'_VAC) and the combined controller (eqs. 8-9) blends it in.

Inference is Mamdani: ``min`` for AND, clipping (``min``) implication, ``max``
aggregation, centroid defuzzification. The paper only *draws* the membership
functions (Figs. 3 and 4); the sets here are a documented design choice, all
of whose numbers live in :class:`FuzzyDesign` (see ``docs/fuzzy.md`` and the
figure ``docs/membership_functions.png``).

Inputs
------
======================  =====  ==========================================
input                   unit   meaning
======================  =====  ==========================================
gap d_TO / d_TV         m      footprint gap (eq. 6 / eq. 7), < 0 overlapping
bearing a_TO / a_TV     rad    wrap(atan2(...) - phi) in (-pi, pi], > 0 left
closing speed v_TV      m/s    -d/dt d_TV (VAC only), > 0 approaching
======================  =====  ==========================================

Three implementations of the same controllers are provided:

* :class:`ObstacleFuzzy` and :class:`VehicleFuzzy`: an exact evaluator, a
  numba-compiled kernel over precomputed tables (``.tables``).
  ``evaluate`` runs it for all robots at once (:func:`mamdani_batch`, about
  0.3-0.4 us per robot plus a few us per call), and other ``@njit`` code
  (the fused control step) calls it per robot with
  ``mamdani_one(oac.tables, gap, bearing, 0.0)``. It reproduces
  scikit-fuzzy's discretised centroid to rounding error (target <= 1e-9;
  measured <= 4.5e-15 over 10 000 random inputs each).
* ``evaluate_one`` of the same classes: an independent scalar reference in
  plain Python floats over the same tables, for the tests.
* :func:`build_skfuzzy_oac` and :func:`build_skfuzzy_vac`: the same
  controllers built independently with ``skfuzzy.control``, used as the
  reference by the tests and by the benchmark
  ``python -m formation_mj.control.cosic2013.fuzzy``.

Conventions
-----------
* Positive dw' turns the robot left (right wheel faster, eq. 8): an object on
  the right (bearing < 0) gives dw' > 0.
* When no rule fires (the gap is at or beyond the activation distance d_k, so
  ``close`` has membership 0) the output is 0.0. scikit-fuzzy has no output
  there (its defuzzifier raises an empty-membership error, which its lenient
  mode turns into a missing output); :func:`evaluate_skfuzzy` maps that to 0.0.
  Just inside d_k the output is not small: the centroid does not scale with
  the firing strength, so dw' jumps to 0 at d_k (the CC's K2, K3 of eq. 9
  vanish there, which makes K dw' continuous).
* With AND = min, once ``close`` < min(right_front, left_front) both Large
  sets are clipped at the same level and cancel: dw' = 0 for
  |a| <= (pi/6)(1 - 2 close) (default design), i.e. for an object nearly dead
  ahead while the gap exceeds d_k / 2.
* Inputs outside a universe are clipped to its ends, as scikit-fuzzy's
  ``ControlSystemSimulation(clip_to_bounds=True)`` does. A bearing is *not*
  wrapped: pass ``wrap(angle)`` as eq. 6 / eq. 7 define it.
* NaN inputs give NaN outputs.

This module never imports mujoco; scikit-fuzzy is imported lazily by the
reference builders only. The kernels are compiled on first use and cached in
``__pycache__`` (``cache=True``): the first compilation takes a few seconds,
loading it from the cache a fraction of a second.
"""

from __future__ import annotations

import argparse
import bisect
import itertools
import math
import statistics
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:  # pragma: no cover - typing only
    from skfuzzy.control import ControlSystem

__all__ = [
    "BEARING_LABELS",
    "DISTANCE_LABEL",
    "OAC_RULES",
    "OUTPUT_LABELS",
    "VAC_RULES",
    "VELOCITY_LABELS",
    "FuzzyDesign",
    "MamdaniTables",
    "ObstacleFuzzy",
    "VehicleFuzzy",
    "build_skfuzzy_oac",
    "build_skfuzzy_vac",
    "evaluate_skfuzzy",
    "mamdani_batch",
    "mamdani_one",
    "random_inputs",
    "trapezoid_membership",
]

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

_EPS = float(np.finfo(float).eps)
"""Floor on the aggregated area in the centroid, as skfuzzy's ``centroid``."""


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


class _Antecedent:
    """One antecedent's sets, fuzzified exactly as ``np.interp`` of their samples.

    skfuzzy fuzzifies with ``interp_membership`` (``np.interp`` of each set's
    samples, :func:`_sample_like_skfuzzy`). ``np.interp`` returns
    ``slope[j] * (x - u[j]) + mf[j]`` on the sample segment ``j`` holding x, with
    ``slope[j] = (mf[j+1] - mf[j]) / (u[j+1] - u[j])``, and ``mf[-1]`` at the last
    sample. Both are tabulated here by ``r = searchsorted(u, x, "right")`` in
    [1, M] (x clipped to the universe first), which reproduces it bit for bit.

    Attributes
    ----------
    universe : ndarray, shape (M,)
        Samples of the universe (read-only).
    bounds : tuple[float, float]
        Clipping range, the universe ends.
    base, slope, fp : ndarray, shapes (M + 1,), (M + 1, k), (M + 1, k)
        Per row r: left sample, slope and left value of every set (row 0 unused).
    active : tuple of tuples, length M + 1
        Per row r: ``(set, slope, base, fp)`` for the sets that are nonzero on
        that segment (the others are exactly 0 there), as Python floats.
    """

    def __init__(self, universe: NDArray[np.float64], sets: Sequence[Trapezoid]) -> None:
        mf = np.stack([_sample_like_skfuzzy(universe, s) for s in sets])  # (k, M)
        m = universe.size
        base = np.empty(m + 1)
        slope = np.zeros((m + 1, len(sets)))
        fp = np.empty((m + 1, len(sets)))
        base[1:m] = universe[:-1]
        slope[1:m] = ((mf[:, 1:] - mf[:, :-1]) / (universe[1:] - universe[:-1])).T
        fp[1:m] = mf[:, :-1].T
        base[m], fp[m] = universe[-1], mf[:, -1]  # x at the last sample: mf[-1]
        base[0], slope[0], fp[0] = base[1], slope[1], fp[1]  # unreachable after clipping
        nonzero = np.zeros((m + 1, len(sets)), dtype=bool)
        nonzero[1:m] = ((mf[:, :-1] != 0.0) | (mf[:, 1:] != 0.0)).T
        nonzero[m] = mf[:, -1] != 0.0
        nonzero[0] = nonzero[1]
        self.universe = universe.copy()
        self.bounds = (float(universe[0]), float(universe[-1]))
        self.base, self.slope, self.fp = base, slope, fp
        self.active = tuple(
            tuple(
                (int(s), float(slope[r, s]), float(base[r]), float(fp[r, s]))
                for s in np.flatnonzero(nonzero[r])
            )
            for r in range(m + 1)
        )
        for arr in (self.universe, base, slope, fp):
            arr.flags.writeable = False


# -- the numba kernel -----------------------------------------------------------------------

MamdaniTables = tuple[
    NDArray[np.float64],  # 0 in_grid
    NDArray[np.int64],  # 1 in_start
    NDArray[np.float64],  # 2 in_slope
    NDArray[np.float64],  # 3 in_value
    NDArray[np.int64],  # 4 rule_sets
    NDArray[np.int64],  # 5 rule_output
    NDArray[np.float64],  # 6 levels
    NDArray[np.float64],  # 7 out_grid
    NDArray[np.float64],  # 8 out_mf
    NDArray[np.float64],  # 9 out_slope
    NDArray[np.int64],  # 10 subset_members
    NDArray[np.float64],  # 11 subset_table
    NDArray[np.int64],  # 12 crossing_segment
    NDArray[np.int64],  # 13 segment_sets
    NDArray[np.int64],  # 14 segment_count
]
"""The precomputed tables of one controller, as :func:`mamdani_one` reads them.

A plain tuple of 15 read-only C-contiguous arrays (float64 or int64), so that
numba can type it and other ``@njit`` code can pass it on. J antecedents with
M samples in all and at most W sets each; R rules; K output sets on N output
samples with L distinct sample values; S overlapping subsets of output sets.

===  ======================  ===============  ====================================================
#    name                    shape            content
===  ======================  ===============  ====================================================
0    ``in_grid``             (M,)             the J input universes' samples, concatenated
1    ``in_start``            (J + 1,)         universe j is ``in_grid[in_start[j]:in_start[j+1]]``
2    ``in_slope``            (M, W)           per sample i: slope of each set of its antecedent on
                                              [u_i, u_i+1] (0 at the last sample; 0-padded to W)
3    ``in_value``            (M, W)           per sample i: each set's value u_i; ``np.interp`` is
                                              ``in_slope * (x - u_i) + in_value``
4    ``rule_sets``           (R, J)           set of each antecedent in each rule (Tables 1-2)
5    ``rule_output``         (R,)             output set of each rule (:data:`OUTPUT_LABELS` order)
6    ``levels``              (L,)             sorted distinct output sample values: the rank q of a
                                              cut c is ``searchsorted(levels, c)``
7    ``out_grid``            (N,)             output universe [-1, 1]
8    ``out_mf``              (K, N)           output sets sampled as skfuzzy samples them
9    ``out_slope``           (K, N - 1)       their slopes per grid segment
10   ``subset_members``      (S, width)       output sets of each subset (padded by repeating the
                                              last); the K singletons first
11   ``subset_table``        (S, L + 1, 4)    +-F_S at rank q: 2 x area = [0] + [1] c, 6 x moment
                                              = [2] + [3] c (the max-min identity's sign folded in)
12   ``crossing_segment``    (K, L + 1, 2)    grid segment where set k crosses a cut of rank q on
                                              its rising [0] / falling [1] side; -1 if none
13   ``segment_sets``        (N - 1, width)   the output sets nonzero on each grid segment
14   ``segment_count``       (N - 1,)         how many of them (the other sets are 0 there)
===  ======================  ===============  ====================================================
"""


@numba.njit(cache=True)
def _count_le(a: NDArray[np.float64], start: int, stop: int, x: float) -> int:
    """``start + searchsorted(a[start:stop], x, "right")`` (a sorted, x not NaN)."""
    lo, hi = start, stop
    while lo < hi:
        mid = (lo + hi) >> 1
        if a[mid] <= x:
            lo = mid + 1
        else:
            hi = mid
    return lo


@numba.njit(cache=True)
def _count_lt(a: NDArray[np.float64], x: float) -> int:
    """``searchsorted(a, x, "left")`` (a sorted, x not NaN)."""
    lo, hi = 0, a.size
    while lo < hi:
        mid = (lo + hi) >> 1
        if a[mid] < x:
            lo = mid + 1
        else:
            hi = mid
    return lo


@numba.njit(cache=True)
def _scratch_size(tables: MamdaniTables) -> int:
    """Floats of scratch :func:`_mamdani` needs: J x W memberships; per output set
    its cut and rank; two crossing points per output set and their segments."""
    return (tables[1].size - 1) * tables[2].shape[1] + 6 * tables[8].shape[0]


@numba.njit(cache=True, inline="always")
def _mamdani(
    tables: MamdaniTables, x0: float, x1: float, x2: float, scratch: NDArray[np.float64]
) -> float:
    """:func:`mamdani_one` with caller-provided scratch (``_scratch_size`` floats).

    Inlined (numba IR) into its two callers, so that a caller of
    :func:`mamdani_one` pays one call, not two with the 15 tables each.
    """
    (
        in_grid,
        in_start,
        in_slope,
        in_value,
        rule_sets,
        rule_output,
        levels,
        grid,
        mf,
        slope,
        subset_members,
        subset_table,
        crossing_segment,
        segment_sets,
        segment_count,
    ) = tables
    n_in = in_start.size - 1
    width = in_slope.shape[1]
    n_out = mf.shape[0]
    # scratch: [memberships | cuts | their ranks | crossing points | their segments]
    cut0 = n_in * width
    rank0 = cut0 + n_out
    pt0 = rank0 + n_out
    seg0 = pt0 + 2 * n_out
    # Fuzzification, clipped to the universes: np.interp of the sets' samples.
    for j in range(n_in):
        x = x0 if j == 0 else x1 if j == 1 else x2
        if x != x:
            return np.nan
        start, stop = in_start[j], in_start[j + 1]
        if x < in_grid[start]:
            x = in_grid[start]
        elif x > in_grid[stop - 1]:
            x = in_grid[stop - 1]
        row = _count_le(in_grid, start, stop, x) - 1
        t = x - in_grid[row]
        for k in range(width):
            scratch[j * width + k] = in_slope[row, k] * t + in_value[row, k]
    # Rules: AND = min over the antecedents; aggregation = max per output set.
    for k in range(n_out):
        scratch[cut0 + k] = 0.0
    fired = False
    for r in range(rule_output.size):
        f = scratch[rule_sets[r, 0]]
        for j in range(1, n_in):
            v = scratch[j * width + rule_sets[r, j]]
            if v < f:
                f = v
        if f > scratch[cut0 + rule_output[r]]:
            scratch[cut0 + rule_output[r]] = f
            fired = True
    if not fired:
        return 0.0
    # Crossing points (skfuzzy's _interp_universe_fast) at each positive cut's rank
    # q = searchsorted(levels, cut), insertion-sorted with their grid segments.
    n_pts = 0
    for k in range(n_out):
        c = scratch[cut0 + k]
        if c <= 0.0:
            continue
        q = _count_lt(levels, c)
        scratch[rank0 + k] = q
        for side in range(2):
            j = crossing_segment[k, q, side]
            if j < 0:
                continue
            p = (c - mf[k, j]) * (grid[j + 1] - grid[j]) / (mf[k, j + 1] - mf[k, j]) + grid[j]
            i = n_pts
            while i > 0 and scratch[pt0 + i - 1] > p:
                scratch[pt0 + i] = scratch[pt0 + i - 1]
                scratch[seg0 + i] = scratch[seg0 + i - 1]
                i -= 1
            scratch[pt0 + i] = p
            scratch[seg0 + i] = j
            n_pts += 1
    # Grid part of 2 x area and 6 x moment: +-F_S(c_S) over the overlapping subsets.
    # c_S is one member's cut, so its rank is that member's.
    area2 = moment6 = 0.0
    for s in range(subset_members.shape[0]):
        k = subset_members[s, 0]
        c = scratch[cut0 + k]
        for i in range(1, subset_members.shape[1]):
            m = subset_members[s, i]
            if scratch[cut0 + m] < c:
                k, c = m, scratch[cut0 + m]
        if c > 0.0:
            q = int(scratch[rank0 + k])
            area2 += subset_table[s, q, 0] + subset_table[s, q, 1] * c
            moment6 += subset_table[s, q, 2] + subset_table[s, q, 3] * c
    # Insert each point p between its neighbours (l, g_l), (r, g_r), left to right:
    # 2 x area += (p - l)(g_p - g_r) + (r - p)(g_p - g_l), 6 x moment += that (l + p + r).
    prev_seg = -1
    p_prev = g_prev = 0.0
    for i in range(n_pts):
        p = scratch[pt0 + i]
        j = int(scratch[seg0 + i])  # its crossing's segment, unless p rounded out of it
        if not grid[j] <= p < grid[j + 1]:
            j = max(_count_le(grid, 0, grid.size - 1, p) - 1, 0)
        x_l, x_r = grid[j], grid[j + 1]
        t = p - x_l
        g_l = g_r = g_p = 0.0  # the aggregated set at x_l, x_r and p
        for m in range(segment_count[j]):
            k = segment_sets[j, m]
            c = scratch[cut0 + k]
            v = mf[k, j]
            v = c if c < v else v
            if v > g_l:
                g_l = v
            v = mf[k, j + 1]
            v = c if c < v else v
            if v > g_r:
                g_r = v
            v = mf[k, j] + slope[k, j] * t  # np.interp at p
            v = c if c < v else v
            if v > g_p:
                g_p = v
        if j == prev_seg:  # the previous point shares the segment: it is the neighbour
            x_l, g_l = p_prev, g_prev
        d = (p - x_l) * (g_p - g_r) + (x_r - p) * (g_p - g_l)
        area2 += d
        moment6 += d * (x_r + p + x_l)
        prev_seg, p_prev, g_prev = j, p, g_p
    return moment6 / max(3.0 * area2, 6.0 * _EPS)


@numba.njit(cache=True)
def mamdani_one(tables: MamdaniTables, x0: float, x1: float, x2: float) -> float:
    """One robot's crisp dw' of the OAC (eq. 6, Table 1) or VAC (eq. 7, Table 2).

    Compiled with numba; callable from Python and from other ``@njit`` code,
    e.g. ``mamdani_one(oac.tables, gap, bearing, 0.0)`` per robot. The
    algorithm is the one described in ``_BatchedMamdani`` (the base class of
    :class:`ObstacleFuzzy` and :class:`VehicleFuzzy`); the result is what
    their ``evaluate`` returns for the same inputs, bit for bit. It allocates
    one scratch array of 54 floats (VAC; 48 for the OAC) per call, about
    30 ns; :func:`mamdani_batch` allocates one per batch.

    Parameters
    ----------
    tables : MamdaniTables
        ``ObstacleFuzzy(...).tables`` or ``VehicleFuzzy(...).tables``.
    x0, x1, x2 : float
        Gap d [m], bearing a [rad] and (VAC only; ignored by the OAC's tables)
        closing velocity v_TV [m/s], as for ``evaluate``.

    Returns
    -------
    float
        dw' (dimensionless, > 0 turns left); NaN if an input used is NaN;
        0.0 if no rule fires (gap >= d_k).
    """
    return _mamdani(tables, x0, x1, x2, np.empty(_scratch_size(tables)))


@numba.njit(cache=True)
def mamdani_batch(tables: MamdaniTables, x: NDArray[np.float64]) -> NDArray[np.float64]:
    """:func:`mamdani_one` for every column of x, shape (J, n) -> (n,).

    Row j of x is antecedent j (gap [m], bearing [rad][, closing velocity
    [m/s]]); rows beyond the controller's J are ignored.
    """
    n_in = tables[1].size - 1
    if x.shape[0] < n_in:
        raise ValueError("x needs one row per antecedent")
    n = x.shape[1]
    out = np.empty(n)
    scratch = np.empty(_scratch_size(tables))
    for i in range(n):
        x2 = x[2, i] if n_in > 2 else 0.0
        out[i] = _mamdani(tables, x[0, i], x[1, i], x2, scratch)
    return out


def _frozen(arr: ArrayLike, dtype: type) -> NDArray[Any]:
    """A read-only C-contiguous copy."""
    out = np.array(arr, dtype=dtype, order="C", copy=True)
    out.flags.writeable = False
    return out


def _input_tables(
    antecedents: Sequence[_Antecedent],
    rule_sets: Sequence[Sequence[int]],
    outputs: NDArray[np.intp],
) -> tuple[NDArray[Any], ...]:
    """Entries 0-5 of :data:`MamdaniTables`: the input universes, their sets and the rules.

    Sample i of an antecedent is row r = i + 1 of its :class:`_Antecedent`
    tables (``np.interp`` on segment i; the last sample has slope 0).
    """
    width = max(a.slope.shape[1] for a in antecedents)
    start = np.cumsum([0] + [a.universe.size for a in antecedents])
    in_slope = np.zeros((int(start[-1]), width))
    in_value = np.zeros_like(in_slope)
    for a, i0, i1 in zip(antecedents, start[:-1], start[1:], strict=True):
        in_slope[i0:i1, : a.slope.shape[1]] = a.slope[1:]
        in_value[i0:i1, : a.fp.shape[1]] = a.fp[1:]
    return (
        _frozen(np.concatenate([a.universe for a in antecedents]), np.float64),
        _frozen(start, np.int64),
        _frozen(in_slope, np.float64),
        _frozen(in_value, np.float64),
        _frozen(np.transpose(rule_sets), np.int64),  # (R, J)
        _frozen(outputs, np.int64),
    )


class _BatchedMamdani:
    """Exact Mamdani inference with skfuzzy's discretised centroid, batched over robots.

    Antecedent j has sets ``inputs[j]``; rule r fires with
    ``min_j mu_j[rule_sets[j][r]]`` (AND = min) and clips output set
    ``rule_output[r]``; an output set's cut is the max over its rules
    (aggregation = max). The crisp output is skfuzzy's centroid of
    ``max_k min(cut_k, mu_k)``: the closed-form integral of the piecewise-linear
    interpolant through the output universe plus the points where each clipped
    set crosses its cut (``CrispValueCalculator.find_memberships`` and
    ``defuzzify.centroid``), with the area floored at machine epsilon.

    Nothing per robot touches the whole output universe (see ``docs/fuzzy.md``):

    * Fuzzification. Each input is clipped to its universe and fuzzified as
      ``np.interp`` of the sets' samples, bit for bit, by one binary search and
      a table row (``slope * (x - u_i) + value``).
    * Grid part. By the max-min identity, ``max_k a_k = sum over subsets S of
      (-1)^(|S|+1) min_{k in S} a_k``, so the grid integral of the aggregated set is
      ``sum_S +-F_S(c_S)`` with ``c_S = min_{k in S} cut_k`` and
      ``F_S(c) = sum_i w_i min(c, u_S[i])``, ``u_S = min_{k in S} mf_k`` (only the
      subsets whose sets overlap on the grid). ``F_S`` is linear in c between
      consecutive sample values, so it is a table indexed by the rank q of c
      among all output sample values (one binary search per positive cut).
    * Crossings. With the same rank q, the grid segment where set k crosses its
      cut on its rising / falling side is a table lookup, and the crossing point
      is skfuzzy's formula. Inserting a point p between neighbours (l, g_l) and
      (r, g_r) adds ``(r - l) g_p - (r - p) g_l - (p - l) g_r`` (times 1/2) to
      the area and that times ``(l + p + r) / 3`` to the moment; points sharing
      a grid segment are inserted left to right.

    ``evaluate`` runs the numba kernel :func:`mamdani_batch` (a loop of
    :func:`mamdani_one` over the robots) on :attr:`tables`; other ``@njit``
    code can call :func:`mamdani_one` on the same tables.
    ``evaluate_one`` is an independent scalar implementation in plain Python
    floats, over the few sets that can fire (at most two neighbouring sets per
    antecedent: 2 rules for the OAC, 2 x 2 for the VAC); the tests hold the
    two against each other (they agree to about 5e-16) and both against
    skfuzzy.
    """

    def __init__(
        self,
        design: FuzzyDesign,
        inputs: Sequence[tuple[NDArray[np.float64], Sequence[Trapezoid]]],
        rule_sets: Sequence[Sequence[int]],
        rule_output: Sequence[int],
    ) -> None:
        self.design = design
        outputs = np.asarray(rule_output, dtype=np.intp)
        n_out = len(OUTPUT_LABELS)
        if set(outputs.tolist()) != set(range(n_out)):
            raise ValueError("every output set must conclude at least one rule")
        if not 1 <= len(inputs) <= 3:  # mamdani_one(tables, x0, x1, x2)
            raise ValueError(f"the kernel takes 1 to 3 antecedents, got {len(inputs)}")
        antecedents = [_Antecedent(u, sets) for u, sets in inputs]
        self._init_rules(antecedents, rule_sets, outputs)
        self._tables: MamdaniTables = (
            *_input_tables(antecedents, rule_sets, outputs),
            *self._init_output(design),
        )

    @property
    def tables(self) -> MamdaniTables:
        """The precomputed tables for :func:`mamdani_one` (see :data:`MamdaniTables`)."""
        return self._tables

    # -- precomputation -------------------------------------------------------------------

    def _init_rules(
        self,
        antecedents: Sequence[_Antecedent],
        rule_sets: Sequence[Sequence[int]],
        outputs: NDArray[np.intp],
    ) -> None:
        """The scalar path's input and rule tables."""
        order = np.argsort(outputs, kind="stable")
        sets = [np.asarray(idx, dtype=np.intp)[order] for idx in rule_sets]
        n_rules = order.size
        # Per antecedent its sorted universe, bounds and per row r
        # (code, base, ((slope, fp) of each set nonzero there)); the codes of the
        # active-set tuples are mixed-radix digits, so their sum indexes the rules
        # that can fire, as (position in each antecedent's active tuple..., output).
        signatures = [sorted({tuple(t[0] for t in act) for act in a.active}) for a in antecedents]
        strides = np.cumprod([1] + [len(sig) for sig in signatures[:-1]]).tolist()
        self._scalar_inputs = tuple(
            (
                tuple(a.universe.tolist()),
                a.bounds[0],
                a.bounds[1],
                tuple(
                    (
                        sig.index(tuple(t[0] for t in act)) * stride,
                        float(a.base[r]),
                        tuple((sl, f) for _, sl, _, f in act),
                    )
                    for r, act in enumerate(a.active)
                ),
            )
            for a, sig, stride in zip(antecedents, signatures, strides, strict=True)
        )
        rule_of = {tuple(int(s[r]) for s in sets): int(outputs[order][r]) for r in range(n_rules)}
        combos: list[tuple[tuple[int, ...], ...]] = [()] * math.prod(map(len, signatures))
        for digits in itertools.product(*(range(len(sig)) for sig in signatures)):
            key = [sig[i] for sig, i in zip(signatures, digits, strict=True)]
            found = []
            for positions in itertools.product(*(range(len(active)) for active in key)):
                chosen = tuple(act[p] for act, p in zip(key, positions, strict=True))
                if chosen in rule_of:
                    found.append((*positions, rule_of[chosen]))
            combos[sum(i * st for i, st in zip(digits, strides, strict=True))] = tuple(found)
        self._rule_combos = tuple(combos)

    def _init_output(self, design: FuzzyDesign) -> tuple[NDArray[Any], ...]:
        """The scalar path's output tables; returns the kernel's (entries 6-14)."""
        grid = design.output_universe_array()  # shared with the skfuzzy reference
        mf = np.stack([_sample_like_skfuzzy(grid, s) for s in design.output_sets()])
        n_sets, n_pts = mf.shape
        peaks = np.argmax(mf, axis=1)
        for k, p in enumerate(peaks):
            if np.any(np.diff(mf[k, : p + 1]) < 0.0) or np.any(np.diff(mf[k, p:]) > 0.0):
                raise ValueError("output sets must be unimodal")
        # Rank of a cut c: q = searchsorted(levels, c) over every sample value, so
        # c in (levels[q-1], levels[q]]; q = 0 for c <= 0 (no contribution).
        levels = np.unique(mf)
        n_lev = levels.size
        above = np.append(levels, np.inf)  # (L + 1,): c <= above[q]
        # Grid weights of the closed-form trapezoids: area = g @ w_a, moment = g @ w_m.
        h, x0, x1 = np.diff(grid), grid[:-1], grid[1:]
        w_a = np.zeros(n_pts)
        w_m = np.zeros(n_pts)
        w_a[:-1] += 0.5 * h
        w_a[1:] += 0.5 * h
        w_m[:-1] += h * (2.0 * x0 + x1) / 6.0
        w_m[1:] += h * (x0 + 2.0 * x1) / 6.0
        # Subsets of overlapping sets and their F_S tables (area a + b c, moment a' + b' c).
        subsets, tables = [], []
        for mask in range(1, 1 << n_sets):
            members = [k for k in range(n_sets) if mask >> k & 1]
            u = mf[members].min(axis=0)
            if not np.any(u > 0.0):
                continue
            below = u[None, :] < above[:, None]  # (L + 1, N)
            tab = np.zeros((n_lev + 1, 4))
            tab[1:, 0] = np.where(below, w_a * u, 0.0)[1:].sum(axis=1)
            tab[1:, 1] = np.where(below, 0.0, w_a)[1:].sum(axis=1)
            tab[1:, 2] = np.where(below, w_m * u, 0.0)[1:].sum(axis=1)
            tab[1:, 3] = np.where(below, 0.0, w_m)[1:].sum(axis=1)
            sign = 1.0 if len(members) % 2 else -1.0
            subsets.append((mask, members, sign))
            tables.append(sign * tab)  # the max-min identity's sign, folded in
        # Singletons first, in set order (all sets have a positive sample).
        subsets_sorted = sorted(range(len(subsets)), key=lambda i: len(subsets[i][1]))
        subsets = [subsets[i] for i in subsets_sorted]
        tables = [tables[i] for i in subsets_sorted]
        width = max(len(m) for _, m, _ in subsets)
        subset_members = np.array([m + m[-1:] * (width - len(m)) for _, m, _ in subsets])
        # Kernel: subset s at rank q, scaled to twice the area and six times the moment.
        subset_table = np.stack(tables) * np.array([2.0, 2.0, 6.0, 6.0])

        # Crossing segments per (rank, set, side): first sample >= c on the rising
        # side, last one on the falling side (skfuzzy's transitions of mf >= c).
        def count_below(halves: list[NDArray[np.float64]]) -> NDArray[np.intp]:
            return np.stack([(v[None, :] < above[:, None]).sum(axis=1) for v in halves], axis=1)

        first = count_below([mf[k, : p + 1] for k, p in enumerate(peaks)])  # (L + 1, K)
        last = n_pts - 1 - count_below([mf[k, p:] for k, p in enumerate(peaks)])
        rise_ok = (first >= 1) & (first <= peaks[None, :])
        fall_ok = (last >= peaks[None, :]) & (last <= n_pts - 2)
        seg = np.stack((np.where(rise_ok, first - 1, -1), np.where(fall_ok, last, -1)), axis=2)
        # Per grid segment j the sets nonzero on it (at most 2 in the default design;
        # the others are exactly 0 there), padded with set 0.
        dmf = mf[:, 1:] - mf[:, :-1]
        slope = dmf / h
        nonzero = (mf[:, :-1] > 0.0) | (mf[:, 1:] > 0.0)  # (K, N - 1)
        segment_count = nonzero.sum(axis=0)
        segment_sets = np.zeros((n_pts - 1, max(1, int(segment_count.max()))), dtype=np.int64)
        for j in range(n_pts - 1):
            on = np.flatnonzero(nonzero[:, j])
            segment_sets[j, : on.size] = on
        kernel_tables = (
            _frozen(levels, np.float64),
            _frozen(grid, np.float64),
            _frozen(mf, np.float64),
            _frozen(slope, np.float64),
            _frozen(subset_members, np.int64),
            _frozen(subset_table, np.float64),
            _frozen(seg.transpose(1, 0, 2), np.int64),  # (K, L + 1, 2)
            _frozen(segment_sets, np.int64),
            _frozen(segment_count, np.int64),
        )
        # Scalar path: the same tables as Python objects.
        self._n_pts = n_pts
        self._seg_sets = tuple(tuple(np.flatnonzero(col).tolist()) for col in nonzero.T)
        self._levels_list = tuple(levels.tolist())
        self._grid_list = tuple(grid.tolist())
        self._mf_list = tuple(tuple(row.tolist()) for row in mf)
        self._slope_list = tuple(tuple(row.tolist()) for row in slope)
        tab_lists = [tuple(map(tuple, t.tolist())) for t in tables]
        self._subsets_of_mask = tuple(
            tuple(
                (members[0], tuple(members[1:]), tab_lists[i])
                for i, (sub, members, _) in enumerate(subsets)
                if sub & mask == sub
            )
            for mask in range(1 << n_sets)
        )
        seg_mask = (nonzero * (1 << np.arange(n_sets))[:, None]).sum(axis=0).tolist()
        infos: list[list[Any]] = []
        for k in range(n_sets):
            per_side = []
            for side in range(2):
                cache: dict[int, tuple[Any, ...]] = {}
                per_q: list[Any] = []
                for q in range(n_lev + 1):
                    j = int(seg[q, k, side])
                    if j < 0:
                        per_q.append(None)
                        continue
                    if j not in cache:
                        cache[j] = (
                            j,
                            float(grid[j]),
                            float(grid[j + 1]),
                            float(mf[k, j]),
                            float(mf[k, j + 1]),
                            float(h[j]),
                            float(dmf[k, j]),
                            float(slope[k, j]),
                            int(seg_mask[j]),
                        )
                    per_q.append(cache[j])
                per_side.append(per_q)
            infos.append(per_side)
        self._crossing_info = tuple((tuple(r), tuple(f)) for r, f in infos)
        return kernel_tables

    # -- inference ------------------------------------------------------------------------

    def _infer(self, *values: ArrayLike) -> NDArray[np.float64]:
        arrays = [np.asarray(v, dtype=float) for v in values]
        shape = arrays[0].shape
        for arr in arrays:
            if arr.shape != shape:
                arrays = np.broadcast_arrays(*arrays)
                shape = arrays[0].shape
                break
        n = arrays[0].size
        x = np.array(arrays).reshape(len(arrays), n)
        return mamdani_batch(self._tables, x).reshape(shape)

    def evaluate_one(self, *x: float) -> float:
        """One robot's dw' by the scalar reference path (inputs as for ``evaluate``)."""
        return self._infer_one(*(float(v) for v in x))

    def _infer_one(self, *x: float) -> float:
        """Scalar inference for one robot (Python floats, the same tables)."""
        mus = []
        key = 0
        for xj, (universe, lo, hi, rows) in zip(x, self._scalar_inputs, strict=True):
            if not lo <= xj <= hi:
                if xj != xj:  # NaN in, NaN out
                    return math.nan
                xj = lo if xj < lo else hi
            code, base, coefs = rows[bisect.bisect_right(universe, xj)]
            key += code
            t = xj - base  # np.interp: slope * (x - base) + fp
            if len(coefs) == 2:
                (s0, f0), (s1, f1) = coefs
                mus.append((s0 * t + f0, s1 * t + f1))
            else:
                mus.append(tuple(sl * t + f for sl, f in coefs))
        cuts: dict[int, float] = {}
        if len(mus) == 2:
            m0, m1 = mus
            for p0, p1, o in self._rule_combos[key]:
                f = m0[p0]
                v = m1[p1]
                if v < f:
                    f = v
                if f > cuts.get(o, 0.0):
                    cuts[o] = f
        elif len(mus) == 3:
            m0, m1, m2 = mus
            for p0, p1, p2, o in self._rule_combos[key]:
                f = m0[p0]
                v = m1[p1]
                if v < f:
                    f = v
                v = m2[p2]
                if v < f:
                    f = v
                if f > cuts.get(o, 0.0):
                    cuts[o] = f
        else:  # pragma: no cover - both controllers have 2 or 3 antecedents
            for combo in self._rule_combos[key]:
                f = min(m[p] for m, p in zip(mus, combo[:-1], strict=True))
                if f > cuts.get(combo[-1], 0.0):
                    cuts[combo[-1]] = f
        if not cuts:
            return 0.0  # no rule fires
        return self._centroid_one(cuts)

    def _centroid_one(self, cuts: dict[int, float]) -> float:
        """skfuzzy's centroid for one robot's positive cuts {set: cut}."""
        levels = self._levels_list
        ranks = {}
        mask = 0
        for k, c in cuts.items():
            ranks[k] = bisect.bisect_left(levels, c)
            mask |= 1 << k
        area = moment = 0.0
        for k0, rest, table in self._subsets_of_mask[mask]:
            c = cuts[k0]
            q = ranks[k0]
            for k in rest:
                if cuts[k] < c:
                    c, q = cuts[k], ranks[k]
            a0, a1, m0, m1 = table[q]
            area += a0 + a1 * c
            moment += m0 + m1 * c
        shared = []
        for k, c in cuts.items():
            bit = 1 << k
            q = ranks[k]
            for side in self._crossing_info[k]:
                info = side[q]
                if info is None:
                    continue
                j, x0, x1, f0, f1, h, df, sl, seg_mask = info
                p = x0 + (c - f0) * h / df  # skfuzzy's _interp_universe_fast
                if seg_mask & mask == bit and x0 <= p < x1:
                    # Only this set is nonzero on the segment: insert p directly.
                    # (The rounded p, not the exact crossing: in the last ulps below
                    # d_k it collapses onto a grid point, as it does in skfuzzy.)
                    g0 = c if c < f0 else f0
                    g1 = c if c < f1 else f1
                    gp = sl * (p - x0) + f0  # np.interp at p
                    gp = c if c < gp else gp if gp > 0.0 else 0.0
                    d = h * gp - (x1 - p) * g0 - (p - x0) * g1
                    area += 0.5 * d
                    moment += d * (x0 + p + x1) / 6.0
                else:
                    shared.append((p, j))
        if shared:
            shared.sort()
            area, moment = self._insert_shared(shared, cuts, area, moment)
        return moment / (area if area > _EPS else _EPS)

    def _insert_shared(
        self,
        points: list[tuple[float, int]],
        cuts: dict[int, float],
        area: float,
        moment: float,
    ) -> tuple[float, float]:
        """Insert sorted crossing points (p, segment) where several sets are nonzero."""
        grid, mf, slope = self._grid_list, self._mf_list, self._slope_list
        on_segment = self._seg_sets
        prev_seg = -1
        x_l = g_l = 0.0
        for p, s in points:
            xs, x_r = grid[s], grid[s + 1]
            if not xs <= p < x_r:  # rounded out of its segment: where np.interp puts it
                s = min(bisect.bisect_right(grid, p) - 1, self._n_pts - 2)
                xs, x_r = grid[s], grid[s + 1]
            g_p = g_r = 0.0
            g_s = -1.0 if s != prev_seg else g_l
            for k in on_segment[s]:  # the other sets are 0 on the segment
                c = cuts.get(k)
                if c is None:
                    continue
                mk = mf[k]
                v = slope[k][s] * (p - xs) + mk[s]  # np.interp at p
                v = c if c < v else v
                if v > g_p:
                    g_p = v
                v = mk[s + 1]
                v = c if c < v else v
                if v > g_r:
                    g_r = v
                if s != prev_seg:
                    v = mk[s]
                    v = c if c < v else v
                    if v > g_s:
                        g_s = v
            if s != prev_seg:  # first point of its segment: left neighbour x_s
                x_l, g_l = xs, (g_s if g_s > 0.0 else 0.0)
            d = (x_r - x_l) * g_p - (x_r - p) * g_l - (p - x_l) * g_r
            area += 0.5 * d
            moment += d * (x_l + p + x_r) / 6.0
            prev_seg, x_l, g_l = s, p, g_p
        return area, moment


class ObstacleFuzzy(_BatchedMamdani):
    """Obstacle avoiding controller's FLC, eq. 6 and Table 1, batched over robots.

    Parameters
    ----------
    activation_distance : float
        d_kO [m], where ``close`` reaches 0 (paper: 0.6 leader, 0.4 followers).
    design : FuzzyDesign, optional
        Membership-function design; default ``FuzzyDesign()``.

    Attributes
    ----------
    activation_distance : float
        d_kO [m].
    design : FuzzyDesign
        The design in use.
    tables : MamdaniTables
        Read-only kernel tables, for :func:`mamdani_one` in other ``@njit`` code.

    Examples
    --------
    >>> oac = ObstacleFuzzy(0.4)
    >>> round(float(oac.evaluate(0.0, -np.pi / 2)), 6)  # obstacle dead right, touching
    0.666667
    """

    def __init__(self, activation_distance: float, design: FuzzyDesign | None = None) -> None:
        design = FuzzyDesign() if design is None else design
        self.activation_distance = d_k = float(activation_distance)
        bearing_index = [BEARING_LABELS.index(b) for b, _ in OAC_RULES]
        super().__init__(
            design,
            inputs=(
                (design.distance_universe_array(d_k), (design.distance_set(d_k),)),
                (design.bearing_universe_array(), design.bearing_sets()),
            ),
            rule_sets=([0] * len(OAC_RULES), bearing_index),
            rule_output=[OUTPUT_LABELS.index(o) for _, o in OAC_RULES],
        )

    def evaluate(self, distance: ArrayLike, bearing: ArrayLike) -> NDArray[np.float64]:
        """Normalised correction dw'_OAC of eq. 6 for every robot.

        Parameters
        ----------
        distance : array_like, shape (n,)
            Gap d_TO to the nearest obstacle [m] (< 0 when penetrating).
        bearing : array_like, shape (n,)
            Bearing a_TO in (-pi, pi] [rad], > 0 when the obstacle is on the left.

        Returns
        -------
        ndarray, shape (n,)
            dw'_OAC in [-1, 1] (default design: |dw'| <= 8/9, the centroid of
            large alone), dimensionless; > 0 turns left; 0.0 where
            d_TO >= d_kO (no rule fires). Broadcast shape of the inputs.
        """
        return self._infer(distance, bearing)


class VehicleFuzzy(_BatchedMamdani):
    """Vehicle avoiding controller's FLC, eq. 7 and Table 2 (as printed), batched.

    Parameters
    ----------
    activation_distance : float
        d_kV [m], where ``close`` reaches 0 (paper: 0.6).
    design : FuzzyDesign, optional
        Membership-function design; default ``FuzzyDesign()``.

    Attributes
    ----------
    activation_distance : float
        d_kV [m].
    design : FuzzyDesign
        The design in use.
    tables : MamdaniTables
        Read-only kernel tables, for :func:`mamdani_one` in other ``@njit`` code.
    """

    def __init__(self, activation_distance: float, design: FuzzyDesign | None = None) -> None:
        design = FuzzyDesign() if design is None else design
        self.activation_distance = d_k = float(activation_distance)
        super().__init__(
            design,
            inputs=(
                (design.distance_universe_array(d_k), (design.distance_set(d_k),)),
                (design.bearing_universe_array(), design.bearing_sets()),
                (design.velocity_universe_array(), design.velocity_sets()),
            ),
            rule_sets=(
                [0] * len(VAC_RULES),
                [BEARING_LABELS.index(b) for _, b, _ in VAC_RULES],
                [VELOCITY_LABELS.index(v) for v, _, _ in VAC_RULES],
            ),
            rule_output=[OUTPUT_LABELS.index(o) for _, _, o in VAC_RULES],
        )

    def evaluate(
        self, distance: ArrayLike, bearing: ArrayLike, closing_velocity: ArrayLike
    ) -> NDArray[np.float64]:
        """Normalised correction dw'_VAC of eq. 7 for every robot.

        Parameters
        ----------
        distance : array_like, shape (n,)
            Footprint gap d_TV to the nearest other robot [m] (< 0 overlapping).
        bearing : array_like, shape (n,)
            Bearing a_TV in (-pi, pi] [rad], > 0 when the robot is on the left.
        closing_velocity : array_like, shape (n,)
            v_TV = -d/dt d_TV [m/s], > 0 when approaching.

        Returns
        -------
        ndarray, shape (n,)
            dw'_VAC in [-1, 1] (default design: |dw'| <= 8/9), dimensionless;
            > 0 turns left; 0.0 where
            d_TV >= d_kV (no rule fires). Broadcast shape of the inputs.
        """
        return self._infer(distance, bearing, closing_velocity)


# -- independent scikit-fuzzy reference -----------------------------------------------------


def _skfuzzy_variables(design: FuzzyDesign, activation_distance: float) -> dict[str, Any]:
    import skfuzzy as fuzz
    from skfuzzy import control as ctrl

    def terms(var: Any, labels: Sequence[str], sets: Sequence[Trapezoid]) -> None:
        for label, (a, b, c, d) in zip(labels, sets, strict=True):
            if b == c:
                var[label] = fuzz.trimf(var.universe, [a, b, d])
            else:
                var[label] = fuzz.trapmf(var.universe, [a, b, c, d])

    distance = ctrl.Antecedent(design.distance_universe_array(activation_distance), "distance")
    terms(distance, (DISTANCE_LABEL,), (design.distance_set(activation_distance),))
    bearing = ctrl.Antecedent(design.bearing_universe_array(), "bearing")
    terms(bearing, BEARING_LABELS, design.bearing_sets())
    output = ctrl.Consequent(design.output_universe_array(), "dw", defuzzify_method="centroid")
    terms(output, OUTPUT_LABELS, design.output_sets())
    return {"distance": distance, "bearing": bearing, "output": output, "ctrl": ctrl}


def build_skfuzzy_oac(
    design: FuzzyDesign | None = None, activation_distance: float = 0.4
) -> ControlSystem:
    """The OAC FLC (eq. 6, Table 1) built independently with ``skfuzzy.control``.

    Parameters
    ----------
    design : FuzzyDesign, optional
        Membership-function design; default ``FuzzyDesign()``.
    activation_distance : float
        d_kO [m].

    Returns
    -------
    skfuzzy.control.ControlSystem
        Antecedents ``distance`` [m] and ``bearing`` [rad], consequent ``dw``.
        Evaluate with :func:`evaluate_skfuzzy`.
    """
    design = FuzzyDesign() if design is None else design
    v = _skfuzzy_variables(design, activation_distance)
    ctrl, dist, bear, out = v["ctrl"], v["distance"], v["bearing"], v["output"]
    rules = [
        ctrl.Rule(dist[DISTANCE_LABEL] & bear[b], out[o], label=f"oac_{b}") for b, o in OAC_RULES
    ]
    return ctrl.ControlSystem(rules)


def build_skfuzzy_vac(
    design: FuzzyDesign | None = None, activation_distance: float = 0.6
) -> ControlSystem:
    """The VAC FLC (eq. 7, Table 2 as printed) built independently with ``skfuzzy.control``.

    Parameters
    ----------
    design : FuzzyDesign, optional
        Membership-function design; default ``FuzzyDesign()``.
    activation_distance : float
        d_kV [m].

    Returns
    -------
    skfuzzy.control.ControlSystem
        Antecedents ``distance`` [m], ``bearing`` [rad] and ``closing_velocity``
        [m/s], consequent ``dw``. Evaluate with :func:`evaluate_skfuzzy`.
    """
    design = FuzzyDesign() if design is None else design
    v = _skfuzzy_variables(design, activation_distance)
    ctrl, dist, bear, out = v["ctrl"], v["distance"], v["bearing"], v["output"]
    import skfuzzy as fuzz

    vel = ctrl.Antecedent(design.velocity_universe_array(), "closing_velocity")
    for label, (a, b, c, d) in zip(VELOCITY_LABELS, design.velocity_sets(), strict=True):
        vel[label] = fuzz.trapmf(vel.universe, [a, b, c, d])
    rules = [
        ctrl.Rule(dist[DISTANCE_LABEL] & bear[b] & vel[s], out[o], label=f"vac_{s}_{b}")
        for s, b, o in VAC_RULES
    ]
    return ctrl.ControlSystem(rules)


def evaluate_skfuzzy(
    system: ControlSystem,
    distance: ArrayLike,
    bearing: ArrayLike,
    closing_velocity: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Reference dw' from ``ControlSystemSimulation.compute()``, one input at a time.

    Parameters
    ----------
    system : skfuzzy.control.ControlSystem
        From :func:`build_skfuzzy_oac` or :func:`build_skfuzzy_vac`.
    distance, bearing : array_like, shape (n,)
        Gap [m] and bearing [rad].
    closing_velocity : array_like, shape (n,), optional
        v_TV [m/s]; required for the VAC.

    Returns
    -------
    ndarray, shape (n,)
        dw'; 0.0 where no rule fires (skfuzzy then yields no output).
        Out-of-universe inputs are clipped (``clip_to_bounds=True``), so two
        inputs that clip to the same values hit skfuzzy's result cache.
    """
    from skfuzzy import control as ctrl

    sim = ctrl.ControlSystemSimulation(system, clip_to_bounds=True)
    d = np.asarray(distance, dtype=float).ravel()
    a = np.asarray(bearing, dtype=float).ravel()
    v = None if closing_velocity is None else np.asarray(closing_velocity, dtype=float).ravel()
    out = np.zeros(d.size)
    for i in range(d.size):
        # With its cache on (the default), skfuzzy returns early for an input it has
        # seen and leaves ``sim.output`` untouched, so an input with no output would
        # report the previous input's value: start every run from an empty output.
        sim.output = {}
        sim.input["distance"] = float(d[i])
        sim.input["bearing"] = float(a[i])
        if v is not None:
            sim.input["closing_velocity"] = float(v[i])
        sim.compute()
        out[i] = sim.output.get("dw", 0.0)
    return out


# -- benchmark: python -m formation_mj.control.cosic2013.fuzzy ------------------------


def random_inputs(
    rng: np.random.Generator, n: int, activation_distance: float, design: FuzzyDesign
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Random (gap [m], bearing [rad], closing velocity [m/s]) covering the universes.

    A little beyond every universe end (to exercise clipping), with most gaps
    inside (lower, d_k) so that rules fire.
    """
    lo, hi = design.distance_universe
    v_lo, v_hi = design.velocity_universe
    firing = rng.uniform(lo - 0.1, activation_distance, n)
    anywhere = rng.uniform(lo - 0.2, hi + 0.2, n)
    distance = np.where(rng.random(n) < 0.8, firing, anywhere)
    bearing = rng.uniform(-math.pi - 0.2, math.pi + 0.2, n)
    velocity = rng.uniform(v_lo - 0.5, v_hi + 0.5, n)
    return distance, bearing, velocity


@numba.njit(cache=True)
def _mamdani_one_loop(tables: MamdaniTables, x: NDArray[np.float64], reps: int) -> float:
    """:func:`mamdani_one` per column of x (3, n), ``reps`` times over, inside numba (as
    a fused kernel calls it, with no Python in between); returns the sum of the outputs."""
    total = 0.0
    for _ in range(reps):
        for i in range(x.shape[1]):
            total += mamdani_one(tables, x[0, i], x[1, i], x[2, i])
    return total


def _median_time(fn: Any, *args: Any, reps: int) -> float:
    """Median over 7 runs of the mean wall time [s] of ``fn(*args)`` over ``reps`` calls."""
    fn(*args)
    times = []
    for _ in range(7):
        t0 = time.perf_counter()
        for _ in range(reps):
            fn(*args)
        times.append((time.perf_counter() - t0) / reps)
    return statistics.median(times)


def _benchmark(n_check: int, batches: Sequence[int], seed: int) -> None:
    design = FuzzyDesign()
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    ObstacleFuzzy(0.4, design).evaluate(0.0, 0.0)
    _mamdani_one_loop(ObstacleFuzzy(0.4, design).tables, np.zeros((3, 1)), 1)
    print(
        f"first calls (numba compilation, or loading it from __pycache__): "
        f"{time.perf_counter() - t0:.2f} s"
    )
    print(f"agreement with skfuzzy ControlSystemSimulation.compute(), {n_check} inputs each")
    cases: list[tuple[str, Any, Any, bool]] = [
        ("OAC d_kO=0.4", ObstacleFuzzy(0.4, design), build_skfuzzy_oac(design, 0.4), False),
        ("OAC d_kO=0.6", ObstacleFuzzy(0.6, design), build_skfuzzy_oac(design, 0.6), False),
        ("VAC d_kV=0.6", VehicleFuzzy(0.6, design), build_skfuzzy_vac(design, 0.6), True),
    ]
    for name, fast, system, vac in cases:
        d, a, v = random_inputs(rng, n_check, fast.activation_distance, design)
        t0 = time.perf_counter()
        ref = evaluate_skfuzzy(system, d, a, v if vac else None)
        t_ref = (time.perf_counter() - t0) / n_check
        inputs = (d, a, v) if vac else (d, a)
        got = fast.evaluate(*inputs)  # the numba kernel, all at once
        one = np.array([fast.evaluate_one(*x) for x in zip(*inputs, strict=True)])  # scalar
        diff = float(np.max(np.abs(got - ref)))
        diff_one = float(np.max(np.abs(one - ref)))
        print(
            f"  {name}: max |ours - skfuzzy| = {diff:.2e} batched (numba), {diff_one:.2e} "
            f"one at a time (Python); skfuzzy {t_ref * 1e3:.3f} ms per evaluation"
        )
        for batch in batches:
            d, a, v = random_inputs(rng, batch, fast.activation_distance, design)
            args = (d, a, v) if vac else (d, a)
            reps = max(200, 100_000 // batch)
            per_call = _median_time(fast.evaluate, *args, reps=reps)
            x = np.array((d, a, v))
            inner = max(1, 10_000 // batch)  # >= 10 000 robot evaluations per Python call
            kernel = _median_time(_mamdani_one_loop, fast.tables, x, inner, reps=20)
            kernel /= inner * batch
            per_robot = per_call / batch
            print(
                f"    batch of {batch:5d}: evaluate {per_call * 1e6:7.2f} us per call, "
                f"{per_robot * 1e6:6.3f} us per robot (speed-up x{t_ref / per_robot:.0f}); "
                f"mamdani_one in an njit loop {kernel * 1e6:6.3f} us per robot"
            )


def main(argv: Sequence[str] | None = None) -> None:
    """Command-line benchmark: exactness and speed against scikit-fuzzy."""
    parser = argparse.ArgumentParser(description=main.__doc__)
    parser.add_argument("--n-check", type=int, default=10000, help="inputs compared")
    parser.add_argument(
        "--batch", type=int, nargs="+", default=[1, 3, 10, 100, 1000], help="robots per call"
    )
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    _benchmark(args.n_check, args.batch, args.seed)


if __name__ == "__main__":
    main()
