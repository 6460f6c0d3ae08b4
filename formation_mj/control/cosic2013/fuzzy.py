"""Mamdani inference of the OAC (eq. 6, Table 1) and the VAC (eq. 7, Table 2), compiled.

:class:`ObstacleFuzzy` and :class:`VehicleFuzzy` precompute, from a
:class:`~formation_mj.control.cosic2013.fuzzy_design.FuzzyDesign`, the tables
of an exact evaluator (:class:`MamdaniTables`), and :func:`mamdani_one`
evaluates them for one robot in numba-compiled code (the closed loop's
step calls it per robot, inside the activation distances). ``evaluate`` runs
it for all robots at once (:func:`mamdani_batch`, about 0.3-0.4 us per robot
plus a few us per call).

Inference is Mamdani: ``min`` for AND, clipping (``min``) implication, ``max``
aggregation, centroid defuzzification; it reproduces scikit-fuzzy's
``ControlSystemSimulation`` on its discretised universe to rounding error
(target <= 1e-9; measured <= 4.5e-15 over 10 000 random inputs each). The
one independent reference the tests hold it against is scikit-fuzzy itself,
built from the same design in
:mod:`formation_mj.control.cosic2013.fuzzy_reference`.

Conventions
-----------
* When no rule fires (the gap is at or beyond the activation distance d_k, so
  ``close`` has membership 0) the output is 0.0. scikit-fuzzy has no output
  there (its defuzzifier raises an empty-membership error, which its lenient
  mode turns into a missing output); the reference maps that to 0.0.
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

This module never imports mujoco. The kernels are compiled on first use and
cached in ``__pycache__`` (``cache=True``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from formation_mj.control.cosic2013.fuzzy_design import (
    BEARING_LABELS,
    OAC_RULES,
    OUTPUT_LABELS,
    VAC_RULES,
    VELOCITY_LABELS,
    FuzzyDesign,
    Trapezoid,
    _sample_like_skfuzzy,
)

_EPS = float(np.finfo(float).eps)
"""Floor on the aggregated area in the centroid, as skfuzzy's ``centroid``."""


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
        self.universe = universe.copy()
        self.bounds = (float(universe[0]), float(universe[-1]))
        self.base, self.slope, self.fp = base, slope, fp
        for arr in (self.universe, base, slope, fp):
            arr.flags.writeable = False


# -- the numba kernel -----------------------------------------------------------------------

class MamdaniTables(NamedTuple):
    """The precomputed tables of one controller, as :func:`mamdani_one` reads them.

    Read-only C-contiguous arrays (float64 or int64), so that numba types
    them once and other ``@njit`` code can pass them on. J antecedents with
    M samples in all and at most W sets each; R rules; K output sets on N
    output samples with L distinct sample values; S overlapping subsets of
    output sets.

    ======================  ===============  ====================================================
    field                   shape            content
    ======================  ===============  ====================================================
    ``in_grid``             (M,)             the J input universes' samples, concatenated
    ``in_start``            (J + 1,)         universe j is ``in_grid[in_start[j]:in_start[j+1]]``
    ``in_slope``            (M, W)           per sample i: slope of each set of its antecedent on
                                             [u_i, u_i+1] (0 at the last sample; 0-padded to W)
    ``in_value``            (M, W)           per sample i: each set's value u_i; ``np.interp`` is
                                             ``in_slope * (x - u_i) + in_value``
    ``rule_sets``           (R, J)           set of each antecedent in each rule (Tables 1-2)
    ``rule_output``         (R,)             output set of each rule (:data:`OUTPUT_LABELS` order)
    ``levels``              (L,)             sorted distinct output sample values: the rank q of a
                                             cut c is ``searchsorted(levels, c)``
    ``out_grid``            (N,)             output universe [-1, 1]
    ``out_mf``              (K, N)           output sets sampled as skfuzzy samples them
    ``out_slope``           (K, N - 1)       their slopes per grid segment
    ``subset_members``      (S, width)       output sets of each subset (padded by repeating the
                                             last); the K singletons first
    ``subset_table``        (S, L + 1, 4)    +-F_S at rank q: 2 x area = [0] + [1] c, 6 x moment
                                             = [2] + [3] c (the max-min identity's sign folded in)
    ``crossing_segment``    (K, L + 1, 2)    grid segment where set k crosses a cut of rank q on
                                             its rising [0] / falling [1] side; -1 if none
    ``segment_sets``        (N - 1, width)   the output sets nonzero on each grid segment
    ``segment_count``       (N - 1,)         how many of them (the other sets are 0 there)
    ======================  ===============  ====================================================
    """

    in_grid: NDArray[np.float64]
    in_start: NDArray[np.int64]
    in_slope: NDArray[np.float64]
    in_value: NDArray[np.float64]
    rule_sets: NDArray[np.int64]
    rule_output: NDArray[np.int64]
    levels: NDArray[np.float64]
    out_grid: NDArray[np.float64]
    out_mf: NDArray[np.float64]
    out_slope: NDArray[np.float64]
    subset_members: NDArray[np.int64]
    subset_table: NDArray[np.float64]
    crossing_segment: NDArray[np.int64]
    segment_sets: NDArray[np.int64]
    segment_count: NDArray[np.int64]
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
    return (tables.in_start.size - 1) * tables.in_slope.shape[1] + 6 * tables.out_mf.shape[0]


@numba.njit(cache=True, inline="always")
def _mamdani(
    tables: MamdaniTables, x0: float, x1: float, x2: float, scratch: NDArray[np.float64]
) -> float:
    """:func:`mamdani_one` with caller-provided scratch (``_scratch_size`` floats).

    Inlined (numba IR) into its two callers, so that a caller of
    :func:`mamdani_one` pays one call, not two with the 15 tables each.
    """
    in_grid, in_start, in_slope, in_value = (tables.in_grid, tables.in_start, tables.in_slope,
                                             tables.in_value)
    rule_sets, rule_output, levels = tables.rule_sets, tables.rule_output, tables.levels
    grid, mf, slope = tables.out_grid, tables.out_mf, tables.out_slope
    subset_members, subset_table = tables.subset_members, tables.subset_table
    crossing_segment = tables.crossing_segment
    segment_sets, segment_count = tables.segment_sets, tables.segment_count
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
    n_in = tables.in_start.size - 1
    if x.shape[0] < n_in:
        raise ValueError("x needs one row per antecedent")
    n = x.shape[1]
    out = np.empty(n)
    scratch = np.empty(_scratch_size(tables))
    for i in range(n):
        x2 = x[2, i] if n_in > 2 else 0.0
        out[i] = _mamdani(tables, x[0, i], x[1, i], x2, scratch)
    return out


@numba.njit(cache=True)
def _mamdani_batch_plain(plain_tables: tuple, x: NDArray[np.float64]) -> NDArray[np.float64]:
    """:func:`mamdani_batch` called with the tables as a plain tuple (fast from Python)."""
    return mamdani_batch(MamdaniTables(*plain_tables), x)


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


def _output_tables(design: FuzzyDesign) -> tuple[NDArray[Any], ...]:
    """Fields ``levels`` to ``segment_count`` of :class:`MamdaniTables`: the output sets."""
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
    return kernel_tables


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
        self._tables = MamdaniTables(
            *_input_tables(antecedents, rule_sets, outputs),
            *_output_tables(design),
        )
        self._plain = tuple(self._tables)

    @property
    def tables(self) -> MamdaniTables:
        """The precomputed tables for :func:`mamdani_one` (see :class:`MamdaniTables`)."""
        return self._tables


    # -- inference ------------------------------------------------------------------------

    def _infer(self, *values: ArrayLike) -> NDArray[np.float64]:
        """:func:`mamdani_batch` over inputs broadcast together (one row per antecedent)."""
        arrays = [np.asarray(v, dtype=float) for v in values]
        shape = arrays[0].shape
        for arr in arrays:
            if arr.shape != shape:
                arrays = np.broadcast_arrays(*arrays)
                shape = arrays[0].shape
                break
        n = arrays[0].size
        x = np.array(arrays).reshape(len(arrays), n)
        return _mamdani_batch_plain(self._plain, x).reshape(shape)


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


