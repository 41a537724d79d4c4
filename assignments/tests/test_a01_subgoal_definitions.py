"""Assignment 1: time-I (Eq. 8), time-II (Eq. 9) and language-I, checked on hand-made demos.
Every expected array below was worked out by hand from the definitions (assignments/01_subgoal_definitions.md)."""
import importlib

import numpy as np

subgoals = importlib.import_module("02_subgoals")


def test_time_1_steps_n_ahead_and_stops_at_the_goal():
    np.testing.assert_array_equal(subgoals.time_1(15, 10), [10, 11, 12, 13, 14] + [14] * 10)
    np.testing.assert_array_equal(subgoals.time_1(5, 10), [4, 4, 4, 4, 4])        # shorter than n
    np.testing.assert_array_equal(subgoals.time_1(6, 2), [2, 3, 4, 5, 5, 5])


def test_time_2_equal_segments():
    # T = 10, K = 4: boundaries ceil(k 10 / 4) - 1 = 2, 4, 7, 9
    np.testing.assert_array_equal(subgoals.time_2(10, 4), [2, 2, 4, 4, 7, 7, 7, 9, 9, 9])
    np.testing.assert_array_equal(subgoals.time_2(7, 1), [6] * 7)                   # one segment: the goal
    # T = 9, K = 3: boundaries 2, 5, 8
    np.testing.assert_array_equal(subgoals.time_2(9, 3), [2, 2, 5, 5, 5, 8, 8, 8, 8])


def test_language_1_follows_the_plan_in_order():
    sig = {"pick": [0, 1, 1, 0, 0, 0, 0], "place": [0, 0, 0, 1, 0, 1, 1]}
    # pick first holds at 1; place's first frame after 1 is 3; the last frame (6) closes the list
    np.testing.assert_array_equal(subgoals.language_1(7, sig), [1, 3, 3, 6, 6, 6, 6])
    # a step that never holds is skipped: only y's boundary (1) and the end
    np.testing.assert_array_equal(subgoals.language_1(5, {"x": [0] * 5, "y": [0, 1, 1, 1, 1]}), [1, 4, 4, 4, 4])
    # without the plan's order (a real MimicGen file): b_first fires at 0, then a_second at 2
    unordered = {"a_second": [0, 0, 1, 1, 1], "b_first": [1, 1, 1, 1, 1]}
    np.testing.assert_array_equal(subgoals.language_1(5, unordered, ordered=False), [2, 2, 4, 4, 4])


def test_every_definition_points_forward():
    rng = np.random.default_rng(0)
    for T in (1, 2, 13, 50):
        sig = {"a": (np.arange(T) >= T // 3).astype(int), "b": (rng.random(T) > 0.7).astype(int)}
        for idx in (subgoals.time_1(T, 10), subgoals.time_2(T, 4), subgoals.language_1(T, sig)):
            assert len(idx) == T and idx[-1] == T - 1
            assert all(idx[t] > t for t in range(T - 1))
            assert all(np.diff(idx) >= 0)                       # subgoals never move backwards in time
