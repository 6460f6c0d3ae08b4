"""Eq. (2)'s realised leader path sampled against progress, not against distance."""

from __future__ import annotations

import numpy as np
import pytest

from formation_mj.control.references import LeaderPath


def _arc_poses(steps: int, v: float, w: float, h: float = 0.01) -> np.ndarray:
    """Poses (steps, 3) on an arc at v [m/s], w [rad/s] from heading 0.3 rad."""
    t = np.arange(steps) * h
    phi = 0.3 + w * t
    if w == 0:
        return np.column_stack([v * t * np.cos(0.3), v * t * np.sin(0.3), phi])
    rad = v / w
    return np.column_stack([rad * (np.sin(phi) - np.sin(0.3)),
                            -rad * (np.cos(phi) - np.cos(0.3)), phi])


def _grow(poses: np.ndarray, sampling: str) -> LeaderPath:
    path = LeaderPath(poses[0], capacity=len(poses) + 1, sampling=sampling)
    for p in poses[1:]:
        path.append(p)
    return path


@pytest.mark.parametrize("w", [0.0, 0.7, -2.0])
def test_noiseless_arcs_give_the_same_samples(w):
    """On a clean arc the progress (the chord projected on the mid heading) is the
    chord length to O(h²·w²): the same samples, arc lengths within 1e-6 relative."""
    poses = _arc_poses(800, 0.35, w)
    old, new = _grow(poses, "distance"), _grow(poses, "progress")
    assert old.count[0] == new.count[0] == 800
    np.testing.assert_array_equal(new.xy[:800], old.xy[:800])
    # chord 2R sin(wh/2) against its projection on the mid heading: the same
    np.testing.assert_allclose(new.s[:800], old.s[:800], rtol=1e-12, atol=1e-12)
    assert new.length == pytest.approx(0.35 * 7.99, rel=1e-4)


def test_jitter_on_the_spot_does_not_grow_the_path():
    """A leader turning on the spot with 0.5 mm of estimate jitter: the distance rule
    stores every jitter as path (0.6 m of phantom arc length over 10 s), the
    progress rule stores what the jitter advances along the heading, which
    cancels out (a few mm at most)."""
    rng = np.random.default_rng(0)
    steps = 1000
    poses = np.column_stack([0.5e-3 * rng.standard_normal((steps, 2)),
                             0.01 * np.arange(steps)])
    old, new = _grow(poses, "distance"), _grow(poses, "progress")
    assert old.length > 0.5
    assert new.length < 5e-3
    assert new.phi[new.count[0] - 1] == pytest.approx(poses[-1, 2])


def test_backing_up_does_not_shrink_the_path():
    poses = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.05, 0.0, 0.0], [0.2, 0.0, 0.0]])
    path = _grow(poses, "progress")
    assert np.all(np.diff(path.s[: path.count[0]]) > 0)
    assert path.length == pytest.approx(0.2, abs=1e-12)  # π = 0.1 − 0.05 + 0.15


def test_unknown_sampling_is_refused():
    with pytest.raises(ValueError, match="unknown sampling"):
        LeaderPath(np.zeros(3), 4, sampling="time")
