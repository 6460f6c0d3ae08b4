"""The planar scanner: exact against MuJoCo's own ray casting, its noise, its attribution."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import MINIMAL

from formation_mj.scenario import load_scenario
from formation_mj.sensing.lidar import (
    MultiRayScanner,
    Scanner,
    nearest_obstacle_return,
    ray_angles,
)
from formation_mj.simulation import prepare
from formation_mj.tools.scaling import scaling_scenario

#: Three robots among two obstacles; the third robot looks at the first.
SCENE = """\
name = "lidar"
duration = 1.0

[path]
start = [0.0, 0.0]
goal = [4.0, 0.0]

[leader]
start = [0.0, 0.0, 0.0]

[[followers]]
start = [0.0, 1.0, 0.4]
p = 0.0
q = 1.0

[[followers]]
start = [-1.5, -1.5, 1.0]
p = 1.5
q = 1.5

[[obstacles]]
center = [2.0, 0.0]
radius = 0.5

[[obstacles]]
center = [-3.0, 2.0]
radius = 0.4
"""


def _exact(origin, heading, angles, centres, radii):
    """Analytic nearest ray-circle distance (R,) [m], inf without a hit."""
    out = np.full(angles.size, np.inf)
    d = np.column_stack([np.cos(heading + angles), np.sin(heading + angles)])
    for c, rad in zip(centres, radii, strict=True):
        oc = c - origin
        b = d @ oc
        disc = b * b - (oc @ oc - rad * rad)
        t = np.where(disc >= 0, b - np.sqrt(np.maximum(disc, 0)), np.inf)
        out = np.minimum(out, np.where(t > 0, t, np.inf))
    return out


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    path = tmp_path_factory.mktemp("lidar") / "lidar.toml"
    path.write_text(SCENE)
    return prepare(load_scenario(path))


def test_ray_angles_start_behind_and_look_ahead_at_half():
    a = ray_angles(180)
    assert a[0] == -np.pi and a[90] == 0.0
    np.testing.assert_allclose(np.diff(a), 2 * np.pi / 180, rtol=1e-12)


def test_ranges_are_the_circles_of_obstacles_and_other_bumpers(scene):
    g = scene.geometry
    truth = scene.plant.poses()
    scanner = Scanner(g, 180, 5.0)
    ranges = scanner.scan(truth)
    angles = ray_angles(180)
    for i in range(3):
        others = [j for j in range(3) if j != i]
        circles = np.vstack([g.obstacle_centers, truth[others, :2]])
        radii = np.concatenate([g.obstacle_radii, g.footprint_radius[others]])
        exact = _exact(truth[i, :2], truth[i, 2], angles, circles, radii)
        exact[exact > 5.0] = np.inf
        np.testing.assert_array_equal(np.isfinite(ranges[i]), np.isfinite(exact))
        hit = np.isfinite(exact)
        assert hit.sum() > 10
        np.testing.assert_allclose(ranges[i, hit], exact[hit], rtol=0, atol=1e-12)
    # The labels name what each ray hit: robot i, or n + obstacle index.
    j = int(np.argmin(ranges[0]))
    assert scanner.labels[0, j] in (1, 2, 3, 4)


@pytest.mark.parametrize("n", [3, 10, 30])
def test_scanner_equals_mujoco_multiray(n):
    """The analytic scan is MuJoCo's ``mj_multiRay`` on the compiled scene."""
    prep = prepare(scaling_scenario(n, 2.0))
    plant, g = prep.plant, prep.geometry
    reference = MultiRayScanner(plant.model, g.robot_names, 180, 6.0)
    ours = Scanner(g, 180, 6.0)
    expected = reference.scan(plant.data)
    got = ours.scan(plant.poses())
    np.testing.assert_array_equal(np.isfinite(got), np.isfinite(expected))
    hit = np.isfinite(expected)
    assert hit.mean() > 0.05
    # MuJoCo casts from the lidar site, the analytic scan from the pose: the same
    # point in the plane (measured: 1e-13 m at most)
    np.testing.assert_allclose(got[hit], expected[hit], rtol=0, atol=1e-9)


def test_noise_and_dropout_are_seeded(scene):
    g, truth = scene.geometry, scene.plant.poses()
    clean = Scanner(g, 360, 5.0).scan(truth).copy()
    noisy = Scanner(g, 360, 5.0, std=0.01, dropout=0.2)
    a = noisy.scan(truth, np.random.default_rng(3)).copy()
    b = noisy.scan(truth, np.random.default_rng(3)).copy()
    np.testing.assert_array_equal(a, b)
    hit = np.isfinite(clean)
    lost = np.isnan(a)
    assert not np.isnan(a[~hit]).any()  # no return stays no return (inf)
    assert np.isinf(a[~hit]).all()
    assert lost[hit].mean() == pytest.approx(0.2, abs=0.06)
    kept = hit & ~lost
    err = a[kept] - clean[kept]
    assert err.std() == pytest.approx(0.01, rel=0.2)
    assert (a[kept] >= 0).all() and (a[kept] <= 5.0).all()
    with pytest.raises(ValueError, match="Generator"):
        noisy.scan(truth)


def test_nearest_return_ignores_robots_and_matches_the_map(scene):
    """Attribution: returns within a neighbour's footprint + margin are the neighbour's;
    the nearest other return is eq. (6)'s obstacle gap and bearing."""
    g, truth = scene.geometry, scene.plant.poses()
    n_rays = 720
    scanner = Scanner(g, n_rays, 5.0)
    ranges = scanner.scan(truth)
    fp = np.ascontiguousarray(g.footprint_radius)
    gap, bearing = np.empty(3), np.empty(3)
    nearest_obstacle_return(ranges, scanner.angles, truth, truth, fp, 0.05, 5.0, gap, bearing)
    for i in range(3):
        centre_d = np.hypot(*(g.obstacle_centers - truth[i, :2]).T)
        d_map = centre_d - g.obstacle_radii - fp[i]  # eq. (6) on the map
        k = int(np.argmin(d_map))
        if d_map[k] + fp[i] > 5.0:
            assert gap[i] == np.inf
            continue
        # The nearest surface point lies on a ray within half a ray spacing.
        assert gap[i] == pytest.approx(d_map[k], abs=2e-3)
        dx, dy = g.obstacle_centers[k] - truth[i, :2]
        expected = np.arctan2(dy, dx) - truth[i, 2]
        expected = (expected + np.pi) % (2 * np.pi) - np.pi
        assert abs(bearing[i] - expected) <= np.pi / n_rays + 1e-12
    # Robot 1 sees robot 0 at 1 m, nearer than any obstacle: not attributed to it.
    assert ranges[1].min() == pytest.approx(1.0 - fp[0], abs=1e-4)
    assert gap[1] > 1.0
    # Without the neighbours' states every return is an obstacle's.
    far = truth.copy()
    far[:, :2] += 100.0
    far[1] = truth[1]
    nearest_obstacle_return(ranges, scanner.angles, truth, far, fp, 0.05, 5.0, gap, bearing)
    assert gap[1] == pytest.approx(ranges[1].min() - fp[1], abs=1e-12)


def test_nothing_in_range_and_dropped_rays_give_no_obstacle(scene):
    g = scene.geometry
    ranges = np.full((3, 8), np.inf)
    ranges[0, 3] = np.nan
    gap, bearing = np.empty(3), np.empty(3)
    far = np.array([[0.0, 0.0, 0.0], [50.0, 0.0, 0.0], [-50.0, 0.0, 0.0]])
    nearest_obstacle_return(ranges, ray_angles(8), far, far,
                            np.ascontiguousarray(g.footprint_radius), 0.05, 5.0, gap, bearing)
    assert (gap == np.inf).all() and (bearing == 0.0).all()


def test_scanner_rejects_bad_settings(scene):
    for kwargs in ({"rays": 0}, {"max_range": 0.0}, {"std": -1.0}, {"dropout": 1.5}):
        args = {"rays": 10, "max_range": 5.0, **kwargs}
        with pytest.raises(ValueError):
            Scanner(scene.geometry, args.pop("rays"), args.pop("max_range"), **args)


def test_minimal_scenario_unchanged_without_lidar(write_scenario):
    """The layer is absent unless asked for: no scan signal, no scans."""
    prep = prepare(load_scenario(write_scenario(MINIMAL)))
    names = [s.name for s in prep.declared()[0]]
    assert "scan_gap" not in names
