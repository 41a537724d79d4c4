"""Assignment 2: UVD's kernel smoothing and its backward walk over turning points."""
import importlib

import numpy as np

subgoals = importlib.import_module("02_subgoals")


def test_rbf_smooth_is_nadaraya_watson():
    rng = np.random.default_rng(1)
    y = rng.normal(size=12)
    want = []
    for i in range(12):                                          # the weighted mean, written out
        w = [np.exp(-0.3 * (i - j) ** 2) for j in range(12)]
        want.append(sum(wj * yj for wj, yj in zip(w, y)) / sum(w))
    np.testing.assert_allclose(subgoals.rbf_smooth(y, 0.3), want, rtol=1e-12)
    np.testing.assert_allclose(subgoals.rbf_smooth(np.full(7, 2.5), 0.08), np.full(7, 2.5))   # constants stay


def test_uvd_walks_back_over_the_turning_points():
    # a 1-D "embedding" that goes up (frames 0-39), down (40-79) and up again (80-119) to the goal 1:
    # the distance to the goal peaks where the last approach starts (79), and from e(79) = 0 where
    # the second segment starts (39)
    e = np.concatenate([np.linspace(0, 1, 40), np.linspace(1, 0, 41)[1:], np.linspace(0, 1, 41)[1:]])[:, None]
    pts = subgoals.uvd(e, 0.08, 18)
    assert len(pts) == 3 and pts[-1] == 119 and abs(pts[0] - 39) <= 2 and abs(pts[1] - 79) <= 2


def test_uvd_keeps_only_the_goal_without_a_turning_point():
    assert subgoals.uvd(np.linspace(0, 1, 60)[:, None], 0.08, 18) == [59]


def test_uvd_respects_the_minimum_interval():
    # turning points every 10 frames: with min_interval 18 no two subgoals are closer than 19 frames
    e = np.abs(((np.arange(200) % 20) - 10) / 10.0)[:, None]
    pts = subgoals.uvd(e, 0.08, 18)
    assert pts[-1] == 199 and all(b - a > 18 for a, b in zip(pts, pts[1:])) and pts[0] > 18
