"""Assignment 6: Table I's arithmetic (success mean +- std over seeds, subgoal fluctuation) by
hand, and the experiment's report checked against the student's own result records."""
import glob
import importlib
import json
import os
import re

import numpy as np
import pytest

from conftest import ROOT

evaluation = importlib.import_module("06_eval")
REPORT = os.path.join(ROOT, "assignments", "reports", "06_experiment.md")


def test_success_mean_and_std_over_seeds():
    rec = lambda outcomes: {"rollouts": [{"success": s} for s in outcomes]}
    mean, std, rates = evaluation.summarise([rec([1, 1, 0, 0]), rec([1, 1, 1, 0]), rec([1, 0, 0, 0])])
    np.testing.assert_allclose(rates, [0.5, 0.75, 0.25])
    assert mean == pytest.approx(0.5) and std == pytest.approx(np.sqrt((0 + 0.25 ** 2 + 0.25 ** 2) / 3))


def test_fluctuations_by_hand():
    # progress 0.1 0.3 0.15 0.2 0.05: drops of 0.15 (t = 2) and 0.15 (t = 4) exceed eta = 0.1
    assert evaluation.fluctuations([0.1, 0.3, 0.15, 0.2, 0.05], eta=0.1) == 2
    assert evaluation.fluctuations([0.1, 0.3, 0.15, 0.2, 0.05], eta=0.2) == 0
    assert evaluation.fluctuations([0.4], eta=0.1) == 0
    dual = [[0.1, 0.5], [0.3, 0.3], [0.1, 0.3], [0.2, 0.4]]     # a step counts once if either subgoal drops
    assert evaluation.fluctuations(dual, eta=0.1) == 2


def fields(text):
    return {m.group(1).strip().lower(): m.group(2).strip() for m in re.finditer(r"^([A-Za-z0-9 ]+):[ \t]*(.*)$", text, re.M)}


def numbers(value):
    return [float(x) for x in re.findall(r"-?\d+\.?\d*", value)]


def check_report(text, results):
    """The report's numbers against the records in `results`/cells, recomputed here."""
    f = fields(text)
    missing = [k for k in ("task", "scale", "policy a", "policy b", "success a", "success b",
                           "fluctuations per 100 steps a", "fluctuations per 100 steps b",
                           "subgoal variance a", "subgoal variance b") if not f.get(k)]
    assert not missing, f"fill in: {', '.join(missing)}"
    words = text.split("## Explanation", 1)[-1].split()
    assert len(words) >= 80, f"the explanation has {len(words)} words; write at least 80"
    assert re.search(r"varian", text.split("## Explanation", 1)[-1]) and re.search(r"fluctuat", text.split("## Explanation", 1)[-1])
    for side in ("a", "b"):
        recs = [json.load(open(p)) for p in glob.glob(os.path.join(results, "cells", "*.json"))]
        recs = [r for r in recs if r["task"] == f["task"] and r["policy"] == f[f"policy {side}"] and r["scale"] == f["scale"]]
        assert recs, f"no records of {f[f'policy {side}']} on {f['task']} ({f['scale']}) in {results}/cells"
        rates = [np.mean([o["success"] for o in r["rollouts"]]) for r in recs]
        mean, std = numbers(f[f"success {side}"])[:2]
        assert abs(mean - np.mean(rates)) < 0.006 and abs(std - np.std(rates)) < 0.006, f"success {side.upper()}"
        fl = 100 * np.mean([o["fluctuations"] / max(o["steps"] - 1, 1) for r in recs for o in r["rollouts"]])
        assert abs(numbers(f[f"fluctuations per 100 steps {side}"])[0] - fl) < 0.006, f"fluctuations {side.upper()}"


def test_the_report_checker_on_a_worked_example(tmp_path):
    for policy, runs in {"time-1": [[1, 0], [1, 1]], "pds-l1": [[1, 1], [1, 1]]}.items():
        for seed, succ in enumerate(runs):
            rolls = [{"success": s, "steps": 11, "fluctuations": 1 if policy == "time-1" else 0} for s in succ]
            os.makedirs(tmp_path / "cells", exist_ok=True)
            with open(tmp_path / "cells" / f"coffee__{policy}__{seed}.json", "w") as fh:
                json.dump({"task": "coffee", "policy": policy, "scale": "course", "rollouts": rolls}, fh)
    body = ("PDS-l1 succeeded in every rollout and time-I in three of four; the gap of 0.25 is larger than "
            "time-I's seed std of 0.25 only at its edge, so two seeds cannot settle it. The subgoal variance of "
            "time-I is the higher one, and its predicted subgoals fluctuate once in every ten steps while the "
            "dual's never do: the language-I half of the dual gives the planner a consistent target, so the "
            "time-I half stops jumping between the futures that similar states lead to. With more seeds and "
            "rollouts the ordering could still change; the fluctuation counts are the clearer evidence here. "
            "One training run per policy leaves the training seed's spread out of these numbers as well.")
    report = ("task: coffee\nscale: course\npolicy A: time-1\npolicy B: pds-l1\nsuccess A: 0.75 ± 0.25\n"
              "success B: 1.00 ± 0.00\nfluctuations per 100 steps A: 10.00\nfluctuations per 100 steps B: 0.00\n"
              "subgoal variance A: 32.6\nsubgoal variance B: 32.6, 62.7\n\n## Explanation\n\n" + body)
    rec = {"rollouts": [{"success": 1}]}
    assert evaluation.summarise([rec])[0] == 1.0                  # the checker's numbers are Table I's
    check_report(report, str(tmp_path))
    with pytest.raises(AssertionError, match="success A"):
        check_report(report.replace("0.75 ± 0.25", "0.80 ± 0.25"), str(tmp_path))
    with pytest.raises(AssertionError, match="fill in"):
        check_report(report.replace("policy B: pds-l1", "policy B:"), str(tmp_path))


@pytest.mark.skipif(not os.path.exists(REPORT), reason="no report yet: assignments/reports/06_experiment.md")
def test_the_students_report_matches_the_students_records():
    with open(REPORT) as fh:
        check_report(fh.read(), os.path.join(ROOT, "results"))
