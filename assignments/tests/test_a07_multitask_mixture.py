"""Assignment 7: the multi-task mixture's balanced window draw and its equally weighted normaliser,
against a hand-worked example, numpy's weighted average and binomial counts."""
import importlib

import numpy as np

multi = importlib.import_module("08_multitask")


def group(*demos):
    return {f"demo_{i}": {"obs": {"x": np.asarray(x, float).reshape(len(x), -1)}, "actions": np.zeros((len(x), 7))}
            for i, x in enumerate(demos)}


def test_the_worked_example():
    got = multi.balanced_stats([group([0, 2]), group([10])], ["x"], std_floor=0.0)["x"]
    np.testing.assert_allclose(got["mean"], [5.5])
    np.testing.assert_allclose(got["std"], [np.sqrt(20.75)])


def test_stats_equal_the_weighted_pool_and_are_floored():
    rng = np.random.default_rng(4)
    tasks = [[rng.normal(0, 1, (30, 2)), rng.normal(0, 1, (50, 2))], [rng.normal(6, 2, (400, 2))],
             [rng.normal(-3, 0.01, (9, 2))]]
    groups = [group(*demos) for demos in tasks]
    x = np.concatenate([d for demos in tasks for d in demos])
    w = np.concatenate([np.full(len(d), 1 / (3 * sum(len(e) for e in demos))) for demos in tasks for d in demos])
    mean = np.average(x, axis=0, weights=w)
    std = np.sqrt(np.average((x - mean) ** 2, axis=0, weights=w))
    got = multi.balanced_stats(groups, ["x"], std_floor=0.0)["x"]
    np.testing.assert_allclose(got["mean"], mean, rtol=1e-9)
    np.testing.assert_allclose(got["std"], std, rtol=1e-9)
    tiny = multi.balanced_stats([group(rng.normal(0, 1e-3, 20))], ["x"], std_floor=0.1)["x"]
    np.testing.assert_allclose(tiny["std"], [0.1])


def test_each_task_gets_an_equal_share_of_the_draws_inside_its_own_windows():
    rows = np.array([[0, 5], [5, 2000], [2005, 40], [2045, 300]])
    n = 60_000
    starts = np.asarray(multi.balanced_windows({"task_rows": rows}, np.random.default_rng(9), n))
    assert starts.shape == (n,) and np.issubdtype(starts.dtype, np.integer)
    task = np.searchsorted(rows[:, 0], starts, side="right") - 1
    assert ((starts >= rows[task, 0]) & (starts < rows[task, 0] + rows[task, 1])).all()
    share = np.bincount(task, minlength=4)
    assert (np.abs(share - n / 4) < 5 * np.sqrt(n * 0.25 * 0.75)).all(), share
    small = np.bincount(starts[task == 0], minlength=5)                 # every window of the small task
    assert (np.abs(small - share[0] / 5) < 5 * np.sqrt(share[0] * 0.2 * 0.8)).all(), small
