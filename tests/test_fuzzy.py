"""Tests of the OAC / VAC fuzzy controllers (Cosic et al. 2013, eqs. 6-7, Tables 1-2).

The evaluators are held against an independent scikit-fuzzy build of the
same controllers and against values computed by hand from the default
:class:`FuzzyDesign` (output triangles small (0, 1/3, 2/3), medium
(1/3, 2/3, 1), large (2/3, 1, 1); mirrored for the negative sets). Each
agreement test runs both evaluation paths: the batched ``evaluate`` (the numba
kernel ``mamdani_batch``, a loop of ``mamdani_one``, which the closed loop
uses) and ``mamdani_one`` called one robot at a time.
"""

from __future__ import annotations

import math
import subprocess
import sys

import numba
import numpy as np
import pytest

from formation_mj.control.cosic2013.fuzzy import (
    MamdaniTables,
    ObstacleFuzzy,
    VehicleFuzzy,
    mamdani_batch,
    mamdani_one,
)
from formation_mj.control.cosic2013.fuzzy_design import (
    BEARING_LABELS,
    OUTPUT_LABELS,
    VAC_RULES,
    FuzzyDesign,
    trapezoid_membership,
)
from formation_mj.control.cosic2013.fuzzy_reference import (
    build_skfuzzy_oac,
    build_skfuzzy_vac,
    evaluate_skfuzzy,
    random_inputs,
)

PI = math.pi
EXACT = 1e-9  # agreement with skfuzzy (measured ~4e-15)
ROUNDING = 1e-12  # hand-computed values and symmetries
SMALL_BATCH = 10  # a batch size for the shape/broadcast checks
D_KO_FOLLOWER, D_KO_LEADER, D_KV = 0.4, 0.6, 0.6  # paper, Section 5 [m]

# Centroids of single default output sets, by hand: a triangle (a, b, c) has
# its centroid at (a + b + c) / 3.
SMALL = (0.0 + 1 / 3 + 2 / 3) / 3  # 1/3
MEDIUM = (1 / 3 + 2 / 3 + 1.0) / 3  # 2/3
LARGE = (2 / 3 + 1.0 + 1.0) / 3  # 8/9


@pytest.fixture(scope="module")
def design() -> FuzzyDesign:
    return FuzzyDesign()


@pytest.fixture(scope="module")
def oac(design: FuzzyDesign) -> ObstacleFuzzy:
    return ObstacleFuzzy(D_KO_FOLLOWER, design)


@pytest.fixture(scope="module")
def vac(design: FuzzyDesign) -> VehicleFuzzy:
    return VehicleFuzzy(D_KV, design)


def _special_distances(d_k: float) -> list[float]:
    """Universe ends and beyond, the breakpoints 0 and d_k, and d_k minus one ulp.

    Just below d_k the aggregated area is below machine epsilon, where
    skfuzzy's centroid floors the area (the result collapses towards 0).
    """
    return [-1.0, -0.5, -0.1, 0.0, d_k / 2, np.nextafter(d_k, 0.0), d_k, 1.5, 2.0]


def _special_bearings(design: FuzzyDesign) -> list[float]:
    """Every set peak/edge, the universe ends and beyond, and dead ahead."""
    return [-4.0, -PI, *design.bearing_peaks, 0.0, PI, 4.0, -PI / 3, 2.0]


def _one_at_a_time(fz: ObstacleFuzzy | VehicleFuzzy, *inputs: np.ndarray) -> np.ndarray:
    """mamdani_one() robot by robot (flattened), as the closed loop's step calls it."""
    flat = [np.ravel(x) for x in inputs]
    if len(flat) == 2:
        flat.append(np.zeros_like(flat[0]))
    return np.array([mamdani_one(fz.tables, *(x[i] for x in flat)) for i in range(flat[0].size)])


def _assert_matches(ours: np.ndarray, ref: np.ndarray, what: str, *inputs: np.ndarray) -> None:
    worst = int(np.argmax(np.abs(ours - ref)))
    assert np.max(np.abs(ours - ref)) <= EXACT, (
        f"{what}: worst at inputs {[x[worst] for x in inputs]!r}: "
        f"ours {ours[worst]!r} vs skfuzzy {ref[worst]!r}"
    )


def _special_velocities(design: FuzzyDesign) -> list[float]:
    lo, hi = design.velocity_universe
    r_lo, r_hi = design.velocity_ramp
    return [lo - 1.0, lo, 0.0, r_lo, 0.5 * (r_lo + r_hi), r_hi, hi, hi + 1.0]


# -- agreement with the independent skfuzzy build ----------------------------------------


@pytest.mark.parametrize(("d_k", "n_random"), [(D_KO_FOLLOWER, 1500), (D_KO_LEADER, 500)])
def test_oac_matches_skfuzzy(design: FuzzyDesign, d_k: float, n_random: int) -> None:
    rng = np.random.default_rng(20130159)
    d, a, _ = random_inputs(rng, n_random, d_k, design)
    grid_d, grid_a = np.meshgrid(_special_distances(d_k), _special_bearings(design))
    d = np.concatenate((d, grid_d.ravel()))
    a = np.concatenate((a, grid_a.ravel()))
    oac = ObstacleFuzzy(d_k, design)
    ref = evaluate_skfuzzy(build_skfuzzy_oac(design, d_k), d, a)
    assert d.size > SMALL_BATCH
    _assert_matches(oac.evaluate(d, a), ref, f"batched, d_k={d_k}", d, a)
    _assert_matches(_one_at_a_time(oac, d, a), ref, f"one at a time, d_k={d_k}", d, a)
    assert np.count_nonzero(ref) > 0.7 * n_random, "most random inputs should fire a rule"


def test_vac_matches_skfuzzy(design: FuzzyDesign) -> None:
    rng = np.random.default_rng(20130172)
    d, a, v = random_inputs(rng, 1000, D_KV, design)
    distances = [-1.0, 0.0, 0.3, np.nextafter(D_KV, 0.0), D_KV, 2.0]
    grid = np.meshgrid(distances, _special_bearings(design), _special_velocities(design))
    d, a, v = (np.concatenate((x, g.ravel())) for x, g in zip((d, a, v), grid, strict=True))
    vac = VehicleFuzzy(D_KV, design)
    ref = evaluate_skfuzzy(build_skfuzzy_vac(design, D_KV), d, a, v)
    _assert_matches(vac.evaluate(d, a, v), ref, "batched", d, a, v)
    _assert_matches(_one_at_a_time(vac, d, a, v), ref, "one at a time", d, a, v)


def test_overridden_design_matches_skfuzzy() -> None:
    """Other breakpoints and a coarse output universe: still exact vs skfuzzy.

    Here three output sets overlap (small, medium and large pos on [0.5, 0.55]),
    and small_pos and small_neg overlap around 0."""
    design = FuzzyDesign(
        bearing_peaks=(-2.5, -1.4, -0.3, 0.2, 1.2, 2.7),
        velocity_ramp=(0.1, 0.7),
        output_small=(-0.1, 0.25, 0.55),
        output_medium=(0.3, 0.55, 0.9),
        output_large=(0.5, 0.85, 1.0),
        output_points=37,
    )
    rng = np.random.default_rng(7)
    d, a, v = random_inputs(rng, 300, 0.5, design)
    vac = VehicleFuzzy(0.5, design)
    ref = evaluate_skfuzzy(build_skfuzzy_vac(design, 0.5), d, a, v)
    _assert_matches(vac.evaluate(d, a, v), ref, "batched", d, a, v)
    _assert_matches(_one_at_a_time(vac, d, a, v), ref, "one at a time", d, a, v)
    oac = ObstacleFuzzy(0.5, design)
    ref = evaluate_skfuzzy(build_skfuzzy_oac(design, 0.5), d, a)
    _assert_matches(oac.evaluate(d, a), ref, "batched OAC", d, a)
    _assert_matches(_one_at_a_time(oac, d, a), ref, "one at a time, OAC", d, a)


@pytest.mark.parametrize(("make", "d_k"), [(ObstacleFuzzy, D_KO_FOLLOWER), (VehicleFuzzy, D_KV)])
def test_epsilon_sliver_below_activation_distance_matches_skfuzzy(
    design: FuzzyDesign, make: type, d_k: float
) -> None:
    """A few ulps below d_k the aggregated area is below machine epsilon and
    skfuzzy returns moment / eps, not the centroid (see docs/fuzzy.md); gaps
    1 to 60 ulps below d_k cover that sliver and its edge. Both paths follow."""
    rng = np.random.default_rng(11)
    d = d_k - rng.integers(1, 60, 60) * np.spacing(d_k)
    a = rng.uniform(-PI, PI, d.size)
    v = rng.uniform(-3.0, 3.0, d.size)
    fz = make(d_k, design)
    inputs = (d, a, v) if make is VehicleFuzzy else (d, a)
    if make is VehicleFuzzy:
        ref = evaluate_skfuzzy(build_skfuzzy_vac(design, d_k), d, a, v)
    else:
        ref = evaluate_skfuzzy(build_skfuzzy_oac(design, d_k), d, a)
    assert np.max(np.abs(ref)) > 0.1, "the sliver is not trivially 0"
    _assert_matches(fz.evaluate(*inputs), ref, "batched", *inputs)
    _assert_matches(_one_at_a_time(fz, *inputs), ref, "one at a time", *inputs)


@pytest.mark.parametrize(
    "design",
    [
        FuzzyDesign(),
        FuzzyDesign(
            bearing_peaks=(-2.5, -1.4, -0.3, 0.2, 1.2, 2.7),
            output_small=(-0.1, 0.25, 0.55),
            output_medium=(0.3, 0.55, 0.9),
            output_large=(0.5, 0.85, 1.0),
            output_points=37,
        ),
    ],
)
def test_the_sliver_below_d_k_matches_skfuzzy(design: FuzzyDesign) -> None:
    """In the few ulps below d_k the aggregated area is below machine epsilon and
    skfuzzy floors it: the kernel follows it there too, for every design."""
    rng = np.random.default_rng(13)
    d, a, v = random_inputs(rng, 200, D_KV, design)
    d[:100] = D_KV - rng.integers(1, 60, 100) * np.spacing(D_KV)
    for fz, system, inputs in (
        (ObstacleFuzzy(D_KV, design), build_skfuzzy_oac(design, D_KV), (d, a)),
        (VehicleFuzzy(D_KV, design), build_skfuzzy_vac(design, D_KV), (d, a, v)),
    ):
        ref = evaluate_skfuzzy(system, *inputs)
        _assert_matches(fz.evaluate(*inputs), ref, "batched", *inputs)
        _assert_matches(_one_at_a_time(fz, *inputs), ref, "one at a time", *inputs)


# -- values computed by hand ---------------------------------------------------------------


def test_dead_right_touching_gives_medium_pos_centroid(oac: ObstacleFuzzy) -> None:
    """Gap 0, bearing -pi/2: only Right fires (Table 1 -> Medium Pos) at full
    strength, so dw' is the centroid of the medium_pos triangle, 2/3."""
    assert oac.evaluate(0.0, -PI / 2) == pytest.approx(MEDIUM, abs=ROUNDING)
    assert oac.evaluate(-0.3, -PI / 2) == pytest.approx(MEDIUM, abs=ROUNDING)  # penetrating


def test_half_close_right_front_gives_clipped_large_pos(oac: ObstacleFuzzy) -> None:
    """Gap d_k/2 (close = 0.5), bearing -pi/6 (right_front = 1): large_pos
    (2/3, 1, 1) clipped at 0.5 = a triangle on [2/3, 5/6] (area 1/24, centroid
    7/9) plus a rectangle on [5/6, 1] (area 1/12, centroid 11/12):
    (7/216 + 11/144) / (1/8) = 47/54."""
    assert oac.evaluate(D_KO_FOLLOWER / 2, -PI / 6) == pytest.approx(47 / 54, abs=ROUNDING)


def test_two_rules_aggregate_by_max(oac: ObstacleFuzzy) -> None:
    """Gap 0, bearing -pi/3: right = right_front = 0.5, so medium_pos and
    large_pos are both clipped at 0.5; their max rises from 1/3 to 0.5 at 1/2
    and stays 0.5 up to 1: (1/24 * 4/9 + 1/4 * 3/4) / (7/24) = 89/126."""
    assert oac.evaluate(0.0, -PI / 3) == pytest.approx(89 / 126, abs=ROUNDING)


def test_vac_large_row_is_asymmetric_as_printed(vac: VehicleFuzzy) -> None:
    """Table 2, Large row: Right Back -> Medium Pos but Left Back -> Small Neg,
    Right -> Large Pos but Left -> Medium Neg (kept as printed)."""
    fast = 2.0  # m/s, fully "large"
    assert vac.evaluate(0.0, -5 * PI / 6, fast) == pytest.approx(MEDIUM, abs=ROUNDING)
    assert vac.evaluate(0.0, 5 * PI / 6, fast) == pytest.approx(-SMALL, abs=ROUNDING)
    assert vac.evaluate(0.0, -PI / 2, fast) == pytest.approx(LARGE, abs=ROUNDING)
    assert vac.evaluate(0.0, PI / 2, fast) == pytest.approx(-MEDIUM, abs=ROUNDING)
    # The front sets are symmetric in both rows.
    assert vac.evaluate(0.0, -PI / 6, fast) == pytest.approx(LARGE, abs=ROUNDING)
    assert vac.evaluate(0.0, PI / 6, fast) == pytest.approx(-LARGE, abs=ROUNDING)


def test_vac_medium_row_equals_oac(vac: VehicleFuzzy, design: FuzzyDesign) -> None:
    """Table 2's Medium row is Table 1, so a slow approach reproduces the OAC."""
    oac_same_dk = ObstacleFuzzy(D_KV, design)
    d, a = np.meshgrid(np.linspace(-0.2, 0.7, 19), np.linspace(-PI, PI, 73))
    slow = np.full(d.shape, design.velocity_ramp[0])  # m/s, fully "medium"
    np.testing.assert_allclose(vac.evaluate(d, a, slow), oac_same_dk.evaluate(d, a), atol=1e-14)


def test_vac_rules_are_table_2() -> None:
    large = [o for s, _, o in VAC_RULES if s == "large"]
    medium = [o for s, _, o in VAC_RULES if s == "medium"]
    assert [b for s, b, _ in VAC_RULES if s == "large"] == list(BEARING_LABELS)
    assert large == ["medium_pos", "large_pos", "large_pos", "large_neg", "medium_neg", "small_neg"]
    assert medium == [
        "small_pos",
        "medium_pos",
        "large_pos",
        "large_neg",
        "medium_neg",
        "small_neg",
    ]


# -- symmetry, sign, range, activation -----------------------------------------------------


def test_oac_is_odd_in_bearing(oac: ObstacleFuzzy) -> None:
    """Table 1 is mirror-symmetric, so dw'(d, -a) = -dw'(d, a).

    Not tested in the last few ulps below d_k, where the aggregated area is
    below machine epsilon and skfuzzy's area floor makes the result depend on
    the rounding of the output grid (see docs/fuzzy.md)."""
    d, a = np.meshgrid([*np.linspace(-0.2, 0.39, 14), 0.41, 0.5], np.linspace(-PI, PI, 181))
    np.testing.assert_allclose(oac.evaluate(d, -a), -oac.evaluate(d, a), atol=ROUNDING)


def test_vac_is_odd_in_bearing_only_where_table_2_is(vac: VehicleFuzzy) -> None:
    d, a = np.meshgrid(np.linspace(-0.2, 0.5, 15), np.linspace(-PI, PI, 181))
    slow, fast = np.zeros(d.shape), np.full(d.shape, 2.0)
    np.testing.assert_allclose(vac.evaluate(d, -a, slow), -vac.evaluate(d, a, slow), atol=ROUNDING)
    front = np.abs(a) <= PI / 6 + 1e-12  # only right_front / left_front fire
    odd = vac.evaluate(d, -a, fast) + vac.evaluate(d, a, fast)
    np.testing.assert_allclose(odd[front], 0.0, atol=ROUNDING)
    assert np.min(odd[(np.abs(a) >= PI / 2) & (d < D_KV)]) > 0.1, "Large row must be asymmetric"


def test_object_on_right_turns_left(oac: ObstacleFuzzy, vac: VehicleFuzzy) -> None:
    """Bearing < 0 (right) -> dw' > 0 (turn left, eq. 8); bearing > 0 -> dw' < 0.

    Never towards the object; strictly away once only one front set fires
    (|a| > pi/6) or the object is close enough (close > 1/2, see the
    dead-zone test).
    """
    a = np.concatenate((np.linspace(-PI, -1e-6, 200), np.linspace(1e-6, PI, 200)))
    for d in (-0.1, 0.0, 0.1, 0.19, 0.3, 0.39):
        for name, out, d_k in (
            ("OAC", oac.evaluate(d, a), D_KO_FOLLOWER),
            ("VAC slow", vac.evaluate(d, a, 0.0), D_KV),
            ("VAC fast", vac.evaluate(d, a, 2.0), D_KV),
        ):
            assert np.all(out * np.sign(a) <= ROUNDING), f"{name} turns towards at gap {d} m"
            strict = (np.abs(a) > PI / 6) | (d < d_k / 2)
            assert np.all(np.sign(out[strict]) == -np.sign(a[strict])), (
                f"{name} sign wrong at gap {d} m"
            )


def test_dead_ahead_gives_no_correction(oac: ObstacleFuzzy, vac: VehicleFuzzy) -> None:
    """Bearing 0: right_front = left_front = 0.5, Large Pos and Large Neg
    cancel in the centroid (a property of the symmetric table)."""
    assert abs(float(oac.evaluate(0.1, 0.0))) <= ROUNDING
    assert abs(float(vac.evaluate(0.1, 0.0, 2.0))) <= ROUNDING


def test_front_dead_zone_of_min_and(oac: ObstacleFuzzy) -> None:
    """With AND = min, when close < min(right_front, left_front) both Large
    sets are clipped at the same level `close` and cancel: dw' = 0 for
    |a| <= (pi/6)(1 - 2 close). Gap 0.3 m, d_kO 0.4 m: close = 1/4, so the
    zone is |a| <= pi/12."""
    inside = np.linspace(-PI / 12 + 1e-9, PI / 12 - 1e-9, 51)
    np.testing.assert_allclose(oac.evaluate(0.3, inside), 0.0, atol=ROUNDING)
    assert oac.evaluate(0.3, -PI / 12 - 0.02) > 0.01
    assert oac.evaluate(0.1, -0.05) > 0.05  # close = 3/4 > 1/2: no dead zone


@pytest.mark.parametrize("d_k", [D_KO_FOLLOWER, D_KO_LEADER])
def test_zero_at_and_beyond_activation_distance(design: FuzzyDesign, d_k: float) -> None:
    d, a = np.meshgrid([d_k, d_k + 1e-9, 1.0, 1.5, 10.0], np.linspace(-4.0, 4.0, 41))
    assert np.all(ObstacleFuzzy(d_k, design).evaluate(d, a) == 0.0)
    assert np.all(VehicleFuzzy(d_k, design).evaluate(d, a, 1.0) == 0.0)
    # ... but not small just inside: medium_pos clipped at close = 0.01 is a
    # symmetric trapezoid, centroid still 2/3 (the jump the CC's K2 masks).
    near = ObstacleFuzzy(d_k, design).evaluate(0.99 * d_k, -PI / 2)
    assert near == pytest.approx(MEDIUM, abs=ROUNDING)


def test_output_in_unit_interval(
    oac: ObstacleFuzzy, vac: VehicleFuzzy, design: FuzzyDesign
) -> None:
    d, a, v = random_inputs(np.random.default_rng(3), 20000, D_KV, design)
    for out in (oac.evaluate(d, a), vac.evaluate(d, a, v)):
        assert np.all(np.abs(out) <= LARGE + ROUNDING)  # the largest centroid


def test_out_of_universe_inputs_are_clipped(vac: VehicleFuzzy, design: FuzzyDesign) -> None:
    lo_v, hi_v = design.velocity_universe
    inside = vac.evaluate([-0.5, 0.2, 0.2, 0.2], [0.4, PI, -PI, 0.4], [1.0, lo_v, 2.0, hi_v])
    outside = vac.evaluate([-3.0, 0.2, 0.2, 0.2], [0.4, 7.0, -7.0, 0.4], [1.0, -50.0, 2.0, 50.0])
    np.testing.assert_array_equal(outside, inside)


def test_batch_equals_one_at_a_time(vac: VehicleFuzzy, design: FuzzyDesign) -> None:
    """No coupling between robots in a batch."""
    d, a, v = random_inputs(np.random.default_rng(5), 25, D_KV, design)
    batch = vac.evaluate(d, a, v)
    single = np.array([float(vac.evaluate(d[i], a[i], v[i])) for i in range(d.size)])
    np.testing.assert_allclose(batch, single, rtol=0, atol=1e-15)


def test_broadcasting_and_shapes(oac: ObstacleFuzzy, vac: VehicleFuzzy) -> None:
    assert oac.evaluate(0.0, 0.3).shape == ()
    assert oac.evaluate(np.zeros((2, 3)), 0.3).shape == (2, 3)
    assert oac.evaluate(np.zeros(0), np.zeros(0)).shape == (0,)
    assert np.isnan(oac.evaluate(np.nan, 0.3))
    # A batch of 2-d inputs: shape, broadcasting, NaN.
    d = np.linspace(-0.2, 0.3, 4 * SMALL_BATCH).reshape(4, SMALL_BATCH)
    a = np.linspace(-PI, PI, SMALL_BATCH)
    out = oac.evaluate(d, a)
    assert out.shape == (4, SMALL_BATCH)
    np.testing.assert_allclose(
        out,
        _one_at_a_time(oac, *np.broadcast_arrays(d, a)).reshape(4, SMALL_BATCH),
        rtol=0,
        atol=0.0,
    )
    d_nan = d.copy()
    d_nan[1, 2] = np.nan
    for got in (oac.evaluate(d_nan, a), vac.evaluate(d_nan, a, 1.0), vac.evaluate(d, a, d_nan)):
        assert np.isnan(got[1, 2])
        assert np.count_nonzero(np.isnan(got)) == 1


# -- the numba kernel ----------------------------------------------------------------------


@numba.njit
def _kernel_loop(tables: MamdaniTables, d: np.ndarray, a: np.ndarray, v: np.ndarray) -> np.ndarray:
    """What a fused control-step kernel does: mamdani_one per robot, inside numba."""
    out = np.empty(d.size)
    for i in range(d.size):
        out[i] = mamdani_one(tables, d[i], a[i], v[i])
    return out


def test_mamdani_one_composes_inside_njit(design: FuzzyDesign) -> None:
    """mamdani_one called from another @njit function gives evaluate's dw' exactly,
    for both controllers (the OAC ignores the third input), and from Python too."""
    rng = np.random.default_rng(17)
    d, a, v = random_inputs(rng, 3000, D_KV, design)
    d[:100] = D_KV - rng.integers(1, 60, 100) * np.spacing(D_KV)  # the epsilon sliver
    oac, vac = ObstacleFuzzy(D_KV, design), VehicleFuzzy(D_KV, design)
    np.testing.assert_array_equal(_kernel_loop(oac.tables, d, a, v), oac.evaluate(d, a))
    np.testing.assert_array_equal(_kernel_loop(vac.tables, d, a, v), vac.evaluate(d, a, v))
    got = [mamdani_one(vac.tables, float(d[i]), float(a[i]), float(v[i])) for i in range(20)]
    np.testing.assert_array_equal(got, vac.evaluate(d[:20], a[:20], v[:20]))
    # Both controllers' tables have one numba type: one compiled kernel serves both.
    assert numba.typeof(oac.tables) == numba.typeof(vac.tables)


def test_mamdani_one_nan_and_inactive(oac: ObstacleFuzzy, vac: VehicleFuzzy) -> None:
    """NaN in an input the controller uses gives NaN; gap >= d_k gives exactly 0.0."""
    nan = math.nan
    assert math.isnan(mamdani_one(oac.tables, nan, -PI / 2, 0.0))
    assert math.isnan(mamdani_one(oac.tables, 0.0, nan, 0.0))
    assert mamdani_one(oac.tables, 0.0, -PI / 2, nan) == pytest.approx(MEDIUM, abs=ROUNDING)
    for i in range(3):
        x = [0.0, -PI / 2, 2.0]
        x[i] = nan
        assert math.isnan(mamdani_one(vac.tables, *x))
    for gap in (D_KO_FOLLOWER, D_KO_FOLLOWER + 1e-9, 1.0, 10.0, math.inf):
        for bearing in (-4.0, -PI / 2, 0.0, 1.0, PI):
            assert mamdani_one(oac.tables, gap, bearing, 0.0) == 0.0
    for gap in (D_KV, 2.0):
        assert mamdani_one(vac.tables, gap, -PI / 2, 2.0) == 0.0
    assert mamdani_one(oac.tables, 0.0, -PI / 2, 0.0) == pytest.approx(MEDIUM, abs=ROUNDING)


def test_tables_are_frozen_plain_arrays(oac: ObstacleFuzzy, vac: VehicleFuzzy) -> None:
    for fz in (oac, vac):
        tables = fz.tables
        assert tables is fz.tables  # built once
        assert isinstance(tables, MamdaniTables) and len(tables) == 15
        for arr in tables:
            assert isinstance(arr, np.ndarray)
            assert arr.dtype in (np.float64, np.int64)
            assert arr.flags.c_contiguous and not arr.flags.writeable
    with pytest.raises(ValueError):
        mamdani_batch(vac.tables, np.zeros((2, 3)))  # the VAC needs three rows
    np.testing.assert_array_equal(
        mamdani_batch(oac.tables, np.array([[0.0, 0.1], [-PI / 2, 0.5], [7.0, 7.0]])),
        oac.evaluate([0.0, 0.1], [-PI / 2, 0.5]),
    )  # rows beyond the controller's inputs are ignored


# -- the membership functions themselves ---------------------------------------------------


def test_close_set(design: FuzzyDesign) -> None:
    """1 at gap <= 0, linear to 0 at d_k (the activation distance)."""
    mu = trapezoid_membership([-0.5, 0.0, 0.1, 0.2, 0.4, 0.6], [design.distance_set(0.4)])[0]
    np.testing.assert_allclose(mu, [1.0, 1.0, 0.75, 0.5, 0.0, 0.0], atol=ROUNDING)


def test_bearing_and_velocity_sets_partition_unity(design: FuzzyDesign) -> None:
    a = np.linspace(-PI, PI, 3601)
    mu_a = trapezoid_membership(a, design.bearing_sets())
    np.testing.assert_allclose(mu_a.sum(axis=0), 1.0, atol=ROUNDING)
    peaks = trapezoid_membership(np.asarray(design.bearing_peaks), design.bearing_sets())
    np.testing.assert_allclose(peaks, np.eye(len(BEARING_LABELS)), atol=ROUNDING)
    assert trapezoid_membership([-PI, PI], design.bearing_sets())[[0, -1]].tolist() == [
        [1.0, 0.0],
        [0.0, 1.0],
    ]  # right_back saturates at -pi, left_back at +pi
    v = np.linspace(*design.velocity_universe, 661)
    np.testing.assert_allclose(
        trapezoid_membership(v, design.velocity_sets()).sum(axis=0), 1.0, atol=ROUNDING
    )
    r_lo, r_hi = design.velocity_ramp
    mid = trapezoid_membership([0.5 * (r_lo + r_hi)], design.velocity_sets())[:, 0]
    np.testing.assert_allclose(mid, [0.5, 0.5], atol=ROUNDING)


def test_output_sets_mirror(design: FuzzyDesign) -> None:
    sets = dict(zip(OUTPUT_LABELS, design.output_sets(), strict=True))
    for size in ("small", "medium", "large"):
        a, b, c, d = sets[f"{size}_pos"]
        assert sets[f"{size}_neg"] == (-d, -c, -b, -a)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"bearing_peaks": (-2.0, -1.0, 0.0, 0.0, 1.0, 2.0)},
        {"bearing_peaks": (-3.5, -1.0, -0.5, 0.5, 1.0, 2.0)},
        {"bearing_peaks": (-2.0, -1.0, 1.0, 2.0)},
        {"velocity_ramp": (1.5, 0.3)},
        {"distance_universe": (0.0, 1.5)},
        {"output_large": (0.6, 0.9, 1.2)},
        {"output_small": (0.3, 0.2, 0.5)},
        {"output_points": 1},
    ],
)
def test_invalid_design_rejected(kwargs: dict[str, object]) -> None:
    with pytest.raises(ValueError):
        FuzzyDesign(**kwargs)  # type: ignore[arg-type]


@pytest.mark.parametrize("d_k", [0.0, -0.1, 1.5, 3.0])
def test_invalid_activation_distance_rejected(d_k: float) -> None:
    with pytest.raises(ValueError):
        ObstacleFuzzy(d_k)
    with pytest.raises(ValueError):
        VehicleFuzzy(d_k)


def test_import_pulls_in_neither_mujoco_nor_skfuzzy() -> None:
    code = (
        "import sys, formation_mj.control.cosic2013.fuzzy as f; "
        "f.ObstacleFuzzy(0.4).evaluate([0.1], [0.2]); "
        "assert 'mujoco' not in sys.modules and 'skfuzzy' not in sys.modules, sorted(sys.modules)"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
