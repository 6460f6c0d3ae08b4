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

Two implementations of the same controllers are provided:

* :class:`ObstacleFuzzy` and :class:`VehicleFuzzy`: an exact, batched numpy
  evaluator for all robots at once (the control loop's hot path). It
  reproduces scikit-fuzzy's discretised centroid to rounding error
  (target <= 1e-9; measured <= 3.4e-15 over 10 000 random inputs each).
* :func:`build_skfuzzy_oac` and :func:`build_skfuzzy_vac`: the same
  controllers built independently with ``skfuzzy.control``, used as the
  reference by the tests and by the benchmark
  ``python -m formation_mj.control.fuzzy``.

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
reference builders only.
"""

from __future__ import annotations

import argparse
import itertools
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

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
    "ObstacleFuzzy",
    "VehicleFuzzy",
    "build_skfuzzy_oac",
    "build_skfuzzy_vac",
    "evaluate_skfuzzy",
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
_TINY = float(np.nextafter(0.0, 1.0))
"""Smallest positive float: ``mf >= _TINY`` is skfuzzy's ``mf > 0`` test for a zero cut."""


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

        Shared by the numpy evaluator and the skfuzzy reference: the centroid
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


def _trapezoid_integrals(
    x1: NDArray[np.float64],
    y1: NDArray[np.float64],
    x2: NDArray[np.float64],
    y2: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Area and first moment about 0 of the linear segment (x1, y1)-(x2, y2).

    The closed form of skfuzzy's per-segment ``centroid`` terms:
    area = h (y1 + y2) / 2, moment = area x1 + h^2 (y1 + 2 y2) / 6, h = x2 - x1.
    """
    h = x2 - x1
    area = 0.5 * h * (y1 + y2)
    return area, area * x1 + h * h * (y1 + 2.0 * y2) / 6.0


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


@dataclass(frozen=True)
class _SampledSets:
    """k sets sampled on one universe, evaluated by linear interpolation.

    This is how skfuzzy fuzzifies (``interp_membership``); with every
    breakpoint sampled it equals the analytic trapezoids up to rounding, and
    it rounds exactly as skfuzzy does.
    """

    universe: NDArray[np.float64]  # (M,)
    mf: NDArray[np.float64]  # (k, M)
    bounds: tuple[float, float]  # input clipping range = universe ends

    @classmethod
    def of(cls, universe: NDArray[np.float64], sets: Sequence[Trapezoid]) -> _SampledSets:
        mf = np.stack([_sample_like_skfuzzy(universe, s) for s in sets])
        universe = universe.copy()
        universe.flags.writeable = False
        mf.flags.writeable = False
        return cls(universe, mf, (float(universe[0]), float(universe[-1])))

    def membership(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """mu of every set at x (1-D, clipped to the universe first), shape (k, n)."""
        lo, hi = self.bounds
        x = np.minimum(np.maximum(x, lo), hi)
        out = np.empty((self.mf.shape[0], x.size))
        for k, mf_k in enumerate(self.mf):
            out[k] = np.interp(x, self.universe, mf_k, left=0.0, right=0.0)
        return out


class _BatchedMamdani:
    """Exact batched Mamdani inference with skfuzzy's discretised centroid.

    Antecedent j has sets ``_inputs[j]``; rule r fires with
    ``min_j mu_j[_rule_sets[j][r]]`` (AND = min) and clips its output set;
    an output set's cut is the max over its rules (aggregation = max).
    """

    def __init__(
        self,
        design: FuzzyDesign,
        inputs: Sequence[tuple[NDArray[np.float64], Sequence[Trapezoid]]],
        rule_sets: Sequence[Sequence[int]],
        rule_output: Sequence[int],
    ) -> None:
        self.design = design
        self._inputs = tuple(_SampledSets.of(universe, sets) for universe, sets in inputs)
        outputs = np.asarray(rule_output, dtype=np.intp)
        n_out = len(OUTPUT_LABELS)
        if set(outputs.tolist()) != set(range(n_out)):
            raise ValueError("every output set must conclude at least one rule")
        # Rules sorted by output set, and where each set's group starts, so the
        # max-aggregation is one ``np.maximum.reduceat``.
        order = np.argsort(outputs, kind="stable")
        self._output_starts = np.searchsorted(outputs[order], np.arange(n_out))
        # Set index of every antecedent in every rule, rules in that order.
        self._rule_sets = tuple(np.asarray(idx, dtype=np.intp)[order] for idx in rule_sets)

        out = _SampledSets.of(design.output_universe_array(), design.output_sets())
        grid, mf = out.universe, out.mf  # (N,), (6, N); the grid is shared with skfuzzy
        self._grid, self._mf_out = grid, mf
        # Each set is unimodal: non-decreasing up to its peak, non-increasing after.
        # The first / last sample >= a cut level is then a binary search.
        peaks = np.argmax(mf, axis=1)
        self._rise = tuple(mf[k, : p + 1].copy() for k, p in enumerate(peaks))
        self._fall_reversed = tuple(mf[k, p:][::-1].copy() for k, p in enumerate(peaks))
        for arr in (*self._rise, *self._fall_reversed):
            if np.any(np.diff(arr) < 0.0):
                raise ValueError("output sets must be unimodal")
            arr.flags.writeable = False
        # Each set only matters on its support: grid slices [lo, hi).
        self._supports = tuple(
            (int(np.flatnonzero(m)[0]), int(np.flatnonzero(m)[-1]) + 1) for m in mf
        )
        # The grid-only interpolant's area and moment are linear in the samples g:
        # area = g @ w[:, 0], moment = g @ w[:, 1] (closed-form trapezoids).
        h, x0 = np.diff(grid), grid[:-1]
        w = np.zeros((grid.size, 2))
        w[:-1, 0] += 0.5 * h
        w[1:, 0] += 0.5 * h
        w[:-1, 1] += 0.5 * h * x0 + h * h / 6.0
        w[1:, 1] += 0.5 * h * x0 + h * h / 3.0
        w.flags.writeable = False
        self._weights = w
        self._set_of_crossing = np.tile(np.arange(n_out), 2)[:, None]  # (12, 1)

    def _infer(self, *values: ArrayLike) -> NDArray[np.float64]:
        arrays = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in values))
        shape = arrays[0].shape
        # Firing strength of every rule, (R, n): min over antecedents (AND = min).
        fire: NDArray[np.float64] | None = None
        for x, sets, idx in zip(arrays, self._inputs, self._rule_sets, strict=True):
            mu = sets.membership(x.ravel())[idx]
            fire = mu if fire is None else np.minimum(fire, mu)
        assert fire is not None
        # Cut level of every output set, (6, n): max over its rules.
        cut = np.maximum.reduceat(fire, self._output_starts, axis=0)
        return self._centroid(cut).reshape(shape)

    def _crossings(self, cut: NDArray[np.float64]) -> NDArray[np.float64]:
        """Where each clipped output set crosses its cut, as skfuzzy finds them.

        skfuzzy's ``_interp_universe_fast``: on every grid segment [i, i + 1]
        where ``mf >= y`` (``mf > 0`` when y == 0) changes, the point
        ``x[i] + (y - mf[i]) (x[i+1] - x[i]) / (mf[i+1] - mf[i])``. A unimodal
        set has at most a rising and a falling one; a missing one (shoulder at
        a universe end) is replaced by the grid's first point, which changes
        nothing. Returns shape (12, n): rising crossings, then falling ones.
        """
        grid, mf = self._grid, self._mf_out
        n_pts = grid.size
        level = np.where(cut > 0.0, cut, _TINY)  # y == 0: skfuzzy looks for mf > 0
        first = np.empty(cut.shape, dtype=np.intp)  # first sample >= level
        last = np.empty(cut.shape, dtype=np.intp)  # last sample >= level
        for k in range(cut.shape[0]):
            first[k] = np.searchsorted(self._rise[k], level[k], side="left")
            last[k] = n_pts - 1 - np.searchsorted(self._fall_reversed[k], level[k], side="left")
        idx = np.concatenate((first - 1, last))  # left end of the changing segment
        exists = (idx >= 0) & (idx <= n_pts - 2)
        idx = np.where(exists, idx, 0)
        k = self._set_of_crossing
        x0, x1 = grid[idx], grid[idx + 1]
        m0, m1 = mf[k, idx], mf[k, idx + 1]
        y = np.concatenate((cut, cut))
        with np.errstate(divide="ignore", invalid="ignore"):
            xc = x0 + (y - m0) * (x1 - x0) / (m1 - m0)
        return np.where(exists, xc, grid[0])

    def _centroid(self, cut: NDArray[np.float64]) -> NDArray[np.float64]:
        """Centroid of max_k min(cut_k, mu_k), discretised exactly as skfuzzy does.

        skfuzzy (``CrispValueCalculator.find_memberships`` and
        ``defuzzify.centroid``) samples the aggregated set on the output
        universe united with the points where each clipped set crosses its
        cut level, integrates the piecewise-linear interpolant through them,
        and floors the area at machine epsilon. Here the grid part is a fixed
        linear form, and each grid segment that holds crossing points is
        re-integrated through them (no per-robot sort of the whole universe).

        Parameters
        ----------
        cut : ndarray, shape (6, n)
            Cut level of each output set (OUTPUT_LABELS order) for n robots.

        Returns
        -------
        ndarray, shape (n,)
            Centroid; 0.0 where every cut is 0.
        """
        grid, mf = self._grid, self._mf_out
        n_pts = grid.size
        n = cut.shape[1]
        # Aggregated set on the grid, (n, N).
        g = np.zeros((n, n_pts))
        for k, (lo, hi) in enumerate(self._supports):
            part = g[:, lo:hi]
            np.maximum(part, np.minimum(cut[k][:, None], mf[k, lo:hi]), out=part)
        area_moment = g @ self._weights
        xc = self._crossings(cut).T.copy()  # (n, 12)
        xc.sort(axis=1)
        # The aggregated set at the crossings (skfuzzy: interp of each set's samples).
        flat = xc.ravel()
        gc = np.zeros(xc.shape)
        for k, mf_k in enumerate(mf):
            mu = np.interp(flat, grid, mf_k, left=0.0, right=0.0).reshape(xc.shape)
            np.maximum(gc, np.minimum(mu, cut[k][:, None]), out=gc)
        # Grid segment [seg, seg + 1] holding each crossing.
        seg = np.searchsorted(grid, xc, side="right") - 1
        seg = np.minimum(np.maximum(seg, 0), n_pts - 2)
        rows = np.arange(n)[:, None]
        x_lo, x_hi = grid[seg], grid[seg + 1]
        g_lo, g_hi = g[rows, seg], g[rows, seg + 1]
        # Left neighbour of each crossing: the previous crossing in the same
        # segment, else the segment's left grid point.
        same_prev = np.zeros(seg.shape, dtype=bool)
        same_prev[:, 1:] = seg[:, 1:] == seg[:, :-1]
        px = np.where(same_prev, np.concatenate((x_lo[:, :1], xc[:, :-1]), axis=1), x_lo)
        pg = np.where(same_prev, np.concatenate((g_lo[:, :1], gc[:, :-1]), axis=1), g_lo)
        a_in, m_in = _trapezoid_integrals(px, pg, xc, gc)
        # The last crossing of a segment closes it to the right grid point,
        # and the segment's grid-only trapezoid is taken out.
        last = np.ones(seg.shape, dtype=bool)
        last[:, :-1] = seg[:, 1:] != seg[:, :-1]
        a_out, m_out = _trapezoid_integrals(xc, gc, x_hi, g_hi)
        a_old, m_old = _trapezoid_integrals(x_lo, g_lo, x_hi, g_hi)
        area = area_moment[:, 0] + (a_in + np.where(last, a_out - a_old, 0.0)).sum(axis=1)
        moment = area_moment[:, 1] + (m_in + np.where(last, m_out - m_old, 0.0)).sum(axis=1)
        return moment / np.maximum(area, _EPS)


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


# -- benchmark: python -m formation_mj.control.fuzzy ---------------------------------------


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


def _benchmark(n_check: int, batches: Sequence[int], seed: int) -> None:
    design = FuzzyDesign()
    rng = np.random.default_rng(seed)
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
        got = fast.evaluate(d, a, v) if vac else fast.evaluate(d, a)
        diff = float(np.max(np.abs(got - ref)))
        print(
            f"  {name}: max |numpy - skfuzzy| = {diff:.2e}; "
            f"skfuzzy {t_ref * 1e3:.3f} ms per evaluation"
        )
        for batch in batches:
            d, a, v = random_inputs(rng, batch, fast.activation_distance, design)
            args = (d, a, v) if vac else (d, a)
            reps = max(20, 20000 // batch)
            fast.evaluate(*args)
            best = math.inf
            for _ in range(5):
                t0 = time.perf_counter()
                for _ in range(reps):
                    fast.evaluate(*args)
                best = min(best, (time.perf_counter() - t0) / reps)
            per_robot = best / batch
            print(
                f"    numpy batch of {batch:5d}: {best * 1e6:8.1f} us per call, "
                f"{per_robot * 1e6:7.2f} us per robot-evaluation, "
                f"speed-up x{t_ref / per_robot:.0f}"
            )


def main(argv: Sequence[str] | None = None) -> None:
    """Command-line benchmark: exactness and speed against scikit-fuzzy."""
    parser = argparse.ArgumentParser(description=main.__doc__)
    parser.add_argument("--n-check", type=int, default=10000, help="inputs compared")
    parser.add_argument(
        "--batch", type=int, nargs="+", default=[1, 3, 100, 1000], help="robots per numpy call"
    )
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    _benchmark(args.n_check, args.batch, args.seed)


if __name__ == "__main__":
    main()
