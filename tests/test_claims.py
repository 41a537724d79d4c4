"""paper/claims.py: C1, C2 and C4 against hand-computed averages, seed stds, binomial errors and
verdicts, and their place in `python -m paper.table1`."""
import importlib

import numpy as np
import pytest

from common import artifacts
from paper import claims, table1

evaluation = importlib.import_module("06_eval")


def seeds(*rates, n=10):
    """Seed records whose rollouts succeed at the given rates (n rollouts each)."""
    return [{"seed": k, "rollouts": [{"success": int(i < round(r * n)), "steps": 101, "fluctuations": 0, "draw": 0}
                                     for i in range(n)]} for k, r in enumerate(rates)]


COLUMNS = {"goal": [seeds(0.5, 0.7), seeds(0.2, 0.2)],       # task A, task B
           "time-1": [seeds(0.6, 0.6), seeds(0.3, 0.3)],
           "pds-l1": [seeds(0.9, 0.9), seeds(0.5, 0.5)]}


def test_average_seed_std_and_binomial_error_by_hand():
    mean, seed_std, binom = claims.average(COLUMNS["goal"])
    assert mean == pytest.approx(0.4)                      # tasks 0.6 and 0.2
    assert seed_std == pytest.approx(0.05)                 # seed 0: (0.5 + 0.2) / 2, seed 1: (0.7 + 0.2) / 2
    assert binom == pytest.approx(np.sqrt(0.6 * 0.4 / 20 + 0.2 * 0.8 / 20) / 2)


def test_c1_and_c2_verdicts_and_margins():
    c1, c2 = claims.success_claims("state, course, 2 tasks", COLUMNS)
    b = lambda *ps: np.sqrt(sum(p * (1 - p) / 20 for p in ps)) / 2
    # C1: weakest subgoal policy time-1 (0.45) beats goal (0.40), but by less than twice the error
    err1 = np.hypot(b(0.6, 0.3), b(0.6, 0.2))
    assert "C1 (state, course, 2 tasks)" in c1 and "**held**" in c1 and "weakest subgoal policy time-1 0.45" in c1
    assert f"margin +0.05 ± {err1:.2f} (less than twice its error: not resolved)" in c1
    # C2: pds-l1 (0.70) over the best other, time-1 (0.45): resolved
    err2 = np.hypot(b(0.9, 0.5), b(0.6, 0.3))
    assert "**held**" in c2 and "best other time-1 0.45" in c2 and f"margin +0.25 ± {err2:.2f}." in c2
    worse = {**COLUMNS, "visual-1": [seeds(0.1, 0.1), seeds(0.1, 0.3)], "time-2": [seeds(1.0, 1.0), seeds(0.9, 0.9)]}
    c1, c2 = claims.success_claims("x", worse)
    assert "**not held (visual-1 at or below goal)**" in c1
    assert "**not held (time-2 is higher)**" in c2 and "margin -0.25" in c2


def test_c4_fluctuation_with_standard_errors():
    cell = lambda policy, *fl: {"policy": policy, "rollouts": [{"fluctuations": f, "steps": 101} for f in fl]}
    text = claims.fluctuation_summary([cell("time-1", 3, 1), cell("pds-l1", 1, 1), cell("goal", 9)])
    # single: 3 and 1 per 100 steps -> 2.00 ± 1/sqrt(2); dual 1.00 ± 0; goal has no subgoal and is left out
    assert "single 2.00 ± 0.71, dual 1.00 ± 0.00" in text and "100% more than dual" in text
    assert "**held**, margin +1.00 ± 0.71 (less than twice its error: not resolved)" in text
    assert "50% less than" in claims.fluctuation_summary([cell("time-1", 1), cell("pds-t2", 2)])
    assert "**not held**" in claims.fluctuation_summary([cell("time-1", 1), cell("pds-t2", 2)])


def test_table_states_the_claims_per_average_row(tmp_path):
    results = str(tmp_path)
    for policy, per_task in COLUMNS.items():
        for task, recs in zip(("coffee", "threading"), per_task):
            for rec in recs:
                outcome = {"task": task, "obs": "state", "policy": policy, "scale": "course", "dataset_fingerprint": task}
                artifacts.write_json(evaluation.cell_path(results, task, "state", policy, "course", "k", rec["seed"]),
                                     {"task": task, "obs": "state", "policy": policy, "scale": "course",
                                      "outcome": outcome, **rec})
    text = table1.table(table1.Table(results=results))
    # the average row: ± std over tasks (the paper's); the claims: ± over seeds and binomial
    assert "| average (course, 2 of 2 tasks) | state | 0.40 ± 0.20 | 0.45 ± 0.15 | **0.70 ± 0.20** | |" in text
    assert "- C1 (state, course, 2 tasks), every subgoal policy beats goal-conditioned: **held**" in text
    assert "- C2 (state, course, 2 tasks), PDS-l1 has the best average: **held**" in text
    assert "Fluctuation" in text
