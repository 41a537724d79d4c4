"""06_eval.py: rollouts independent of the worker count, the success arithmetic, Table I's
marking rule, the fluctuation count, a resumed sweep, and clear errors."""
import dataclasses
import glob
import importlib
import os
import re
import subprocess
import sys

import imageio
import mujoco
import numpy as np
import pytest
import robosuite
import torch

import tasks
from common import artifacts, trial_goals
from datagen import goals
from paper import claims, table1

from conftest import ROOT

evaluation = importlib.import_module("06_eval")
training = importlib.import_module("05_train")


@pytest.fixture(scope="module")
def tiny_run(coffee_file, tmp_path_factory):
    """A 20-step pds-l1 checkpoint on the two-demo Coffee file (it acts badly, but it acts)."""
    path, _ = coffee_file
    run = str(tmp_path_factory.mktemp("run"))
    training.train(training.at_scale("course", task="coffee", policy="pds-l1", dataset=path, run=run, steps=20, log_every=10))
    return os.path.join(run, "checkpoint.pt")


@pytest.mark.slow
def test_rollouts_do_not_depend_on_worker_count(tiny_run):
    jobs = [(0, 0), (0, 1), (1, 0)]
    one = list(evaluation.run_rollouts(tiny_run, "coffee", jobs, 1, 0.1, "1 worker", horizon=40))
    two = list(evaluation.run_rollouts(tiny_run, "coffee", jobs, 2, 0.1, "2 workers", horizon=40))
    assert one == two
    assert all(len(r["progress"]) == r["steps"] == 40 for r in one)       # a planner subgoal every step
    assert one[0]["progress"] != one[1]["progress"]                      # different initial states


def test_success_arithmetic_on_hand_made_records():
    rec = lambda outcomes: {"rollouts": [{"success": s} for s in outcomes]}
    mean, std, rates = evaluation.summarise([rec([1, 1, 0, 0]), rec([1, 1, 1, 0]), rec([1, 0, 0, 0])])
    np.testing.assert_allclose(rates, [0.5, 0.75, 0.25])
    assert mean == pytest.approx(0.5)
    assert std == pytest.approx(np.sqrt(((0.0) ** 2 + 0.25 ** 2 + 0.25 ** 2) / 3))


def test_table_marking_rule():
    # best 0.9 is more than its std (0.05) above the next (0.7): bold; worst 0.1 vs next 0.12: within std
    assert claims.mark_extremes([0.1, 0.7, 0.9, 0.12], [0.05, 0.1, 0.05, 0.05]) == (2, None)
    # a big std on the best cell keeps it unmarked; the worst stands out
    assert claims.mark_extremes([0.1, 0.7, 0.75, 0.5], [0.02, 0.1, 0.2, 0.05]) == (None, 0)
    assert claims.mark_extremes([0.5], [0.1]) == (None, None)


def test_average_rows_per_modality_and_scale_on_hand_written_records(tmp_path):
    """Table I's average rows: one per modality and scale, mean ± std over per-task means
    (population std, as over seeds), only over the tasks every column has; n/a when no task
    has them all. The expert column is each row's expert success over all its draws."""
    results = str(tmp_path)
    cells = {("coffee", "state", "course", "goal"): [0.5, 0.7], ("coffee", "state", "course", "pds-l1"): [0.9, 0.9],
             ("threading", "state", "course", "goal"): [0.2, 0.2], ("threading", "state", "course", "pds-l1"): [0.6, 0.4],
             ("kitchen", "state", "course", "goal"): [0.0, 0.1],                       # no pds-l1: left out
             ("coffee", "image", "course", "goal"): [0.3, 0.3],
             ("coffee", "state", "paper", "goal"): [0.5, 0.5], ("threading", "state", "paper", "pds-l1"): [0.5, 0.5]}
    for (task, obs, scale, policy), rates in cells.items():
        for seed, rate in enumerate(rates):
            rolls = [{"i": i, "success": int(i < 10 * rate), "steps": 5, "draw": int(i == 0), "fluctuations": 0}
                     for i in range(10)]
            outcome = {"task": task, "obs": obs, "policy": policy, "scale": scale, "dataset_fingerprint": task + obs}
            artifacts.write_json(evaluation.cell_path(results, task, obs, policy, scale, "k", seed),
                                  {"task": task, "obs": obs, "policy": policy, "scale": scale, "seed": seed,
                                   "outcome": outcome, "rollouts": rolls})
    text = table1.table(table1.Table(results=results))
    lines = text.splitlines()
    # per task: mean ± std over seeds; the expert succeeded in 10 of its 11 runs per record
    assert "| coffee | state | 0.60 ± 0.10 (worst) | **0.90 ± 0.00** | 0.91 |" in lines
    # goal: coffee 0.6, threading 0.2 -> 0.40 ± 0.20; pds-l1: 0.9, 0.5 -> 0.70 ± 0.20; each beyond the other's std
    assert "| average (course, 2 of 3 tasks) | state | 0.40 ± 0.20 (worst) | **0.70 ± 0.20** | |" in lines
    assert "| average (course, 1 of 1 tasks) | image | 0.30 ± 0.00 | - | |" in lines
    assert "| average (paper, 0 of 2 tasks) | state | n/a | n/a | |" in lines
    # the paper's Table I under each task's rows, its marks over the same columns (goal, pds-l1)
    assert "| *coffee, the paper's* | state | 0.92 ± 0.02 | 0.93 ± 0.04 | |" in lines
    assert "| *coffee, the paper's* | image | 0.84 ± 0.02 (worst) | **0.97 ± 0.01** | |" in lines
    assert "| *average, the paper's* | state | 0.64 ± 0.08 (worst) | **0.78 ± 0.05** | |" in lines
    # --where keeps one protocol's rows (README's Table I): here the course state rows only
    only = table1.table(table1.Table(results=results, where="obs=state,scale=course")).splitlines()
    assert "| average (course, 2 of 3 tasks) | state | 0.40 ± 0.20 (worst) | **0.70 ± 0.20** | |" in only
    assert not any("image" in line or "paper" in line for line in only if line.startswith("| average"))
    assert os.path.exists(os.path.join(results, "table.md")) and len(glob.glob(os.path.join(results, "table_*.md"))) == 1
    with pytest.raises(evaluation.UserError, match="match --where"):
        table1.table(table1.Table(results=results, where="data=human"))
    # --readme: the same table put between the README's two marker lines, the rest of the file kept
    readme = tmp_path / "README.md"
    readme.write_text("# R\n\n<!-- table1 where=obs=state,scale=course -->\nold\n<!-- /table1 -->\n\ntail\n")
    table1.table(table1.Table(results=results, where="obs=state,scale=course", readme=str(readme)))
    got = readme.read_text().split("\n")
    assert got[:3] == ["# R", "", "<!-- table1 where=obs=state,scale=course -->"] and got[-4:] == ["<!-- /table1 -->", "", "tail", ""]
    assert "\n".join(got[3:-4]) + "\n" == "\n".join(only) + "\n" and "old" not in got
    with pytest.raises(evaluation.UserError, match="no '<!-- table1 where=obs=image"):
        table1.table(table1.Table(results=results, where="obs=image", readme=str(readme)))


def test_rows_say_whose_sources_generated_their_data(tmp_path):
    """A record made since sources were named carries them ("sources": the operator) and its row is told
    apart from an older row of the same task by them; an older generated Kitchen row, which names none,
    is marked "(scripted sources)" (its data came from the scripted expert's demos), Coffee's is not."""
    results = str(tmp_path)
    for task, fp, sources in (("kitchen", "old", None), ("kitchen", "new", "calibrated"), ("coffee", "old", None)):
        for seed in range(2):
            rolls = [{"i": i, "success": int(i < 5), "steps": 5, "draw": 0, "fluctuations": 0} for i in range(10)]
            outcome = {"task": task, "obs": "state", "policy": "goal", "scale": "course", "dataset_fingerprint": fp}
            artifacts.write_json(evaluation.cell_path(results, task, "state", "goal", "course", fp, seed),
                                 {"task": task, "obs": "state", "policy": "goal", "scale": "course", "seed": seed,
                                  "outcome": outcome, "rollouts": rolls, "data": "generated",
                                  **({"sources": sources} if sources else {})})
    names = [line.split(" | ")[0] for line in table1.table(table1.Table(results=results)).splitlines()
             if line.startswith(("| kitchen", "| coffee"))]
    assert sorted(names) == ["| coffee", "| kitchen [sources=calibrated]", "| kitchen [sources=not recorded] (scripted sources)"]
    only = table1.table(table1.Table(results=results, where="sources=calibrated")).splitlines()
    assert [line.split(" | ")[0] for line in only if line.startswith("| kitchen")] == ["| kitchen"]


def test_a_table_never_pools_one_protocols_cells_on_two_datasets(tmp_path, capsys):
    """Coffee's goal cell recorded on two datasets under one protocol (a file remade elsewhere): the table
    refuses, naming both, until --where dataset= picks one; it then says what it left out. The average
    is over the picked rows only: Coffee 1.0 and Threading 0.5 -> 0.75 (pooled, Coffee would count as 0.5)."""
    results = str(tmp_path)
    for task, fp, rate in (("coffee", "aaaa110000", 1.0), ("coffee", "bbbb220000", 0.0), ("threading", "cccc330000", 0.5)):
        for seed in range(2):
            rolls = [{"i": i, "success": int(i < 10 * rate), "steps": 5, "draw": 0, "fluctuations": 0} for i in range(10)]
            outcome = {"task": task, "obs": "state", "policy": "goal", "scale": "course", "dataset_fingerprint": fp}
            artifacts.write_json(evaluation.cell_path(results, task, "state", "goal", "course", fp, seed),
                                 {"task": task, "obs": "state", "policy": "goal", "scale": "course", "seed": seed,
                                  "outcome": outcome, "rollouts": rolls, "data": "generated", "sources": "calibrated"})
    with pytest.raises(evaluation.UserError, match=r"coffee state course .*aaaa11 \(2 records\), bbbb22 \(2 records\).*--where dataset="):
        table1.table(table1.Table(results=results))
    with pytest.raises(evaluation.UserError, match="more than one dataset"):
        table1.table(table1.Table(results=results, where="sources=calibrated"))
    lines = table1.table(table1.Table(results=results, where="dataset=aaaa11|cccc")).splitlines()
    assert "note: coffee state course" in capsys.readouterr().out      # it says which records it left out
    assert [line.split(" | ")[:3] for line in lines if line.startswith(("| coffee |", "| threading |"))] == [
        ["| coffee", "state", "1.00 ± 0.00"], ["| threading", "state", "0.50 ± 0.00"]]
    assert any(line.startswith("| average (course, 2 of 2 tasks) | state | 0.75 ± 0.25") for line in lines)
    only = table1.table(table1.Table(results=results, where="dataset=bbbb")).splitlines()
    assert [line.split(" | ")[:3] for line in only if line.startswith("| coffee |")] == [["| coffee", "state", "0.00 ± 0.00"]]
    but = table1.table(table1.Table(results=results, where="dataset!=aaaa")).splitlines()   # "not this one" keeps the rest
    assert [line.split(" | ")[:3] for line in but if line.startswith(("| coffee |", "| threading |"))] == [
        ["| coffee", "state", "0.00 ± 0.00"], ["| threading", "state", "0.50 ± 0.00"]]
    with pytest.raises(evaluation.UserError, match="is not key=value"):
        table1.table(table1.Table(results=results, where="calibrated"))


def test_reach_table_counts_rollouts_by_their_furthest_plan_step(tmp_path):
    """The plan-reach table: per cell, the % of rollouts whose furthest plan step is >= k, k = 1..K,
    counted here by hand; records without the count (older ones) leave their cell out."""
    results = str(tmp_path)
    reached = {"goal": [0, 1, 1, 3, 4], "pds-l1": [4, 4, 2, 0, 1]}
    for policy, r in reached.items():
        rolls = [{"i": i, "success": int(k == 4), "steps": 5, "draw": 0, "fluctuations": 0, "reached": k}
                 for i, k in enumerate(r)]
        artifacts.write_json(evaluation.cell_path(results, "coffee", "state", policy, "course", "k", 0),
                             {"task": "coffee", "obs": "state", "policy": policy, "scale": "course", "seed": 0,
                              "outcome": {"task": "coffee"}, "plan": ["a", "b", "c", "d"], "rollouts": rolls})
    old = [{"i": 0, "success": 1, "steps": 5, "draw": 0, "fluctuations": 0}]          # no "reached"
    artifacts.write_json(evaluation.cell_path(results, "coffee", "state", "time-1", "course", "k", 0),
                         {"task": "coffee", "obs": "state", "policy": "time-1", "scale": "course", "seed": 0,
                          "outcome": {"task": "coffee"}, "rollouts": old})
    lines = table1.table(table1.Table(results=results)).splitlines()
    # goal: >=1: 4 of 5, >=2: 2, >=3: 2, >=4: 1; pds-l1: 4, 3, 2, 2 (of 5)
    assert "| coffee (4 steps) | state | 80/40/40/20 | - | 80/60/40/40 |" in lines
    assert evaluation.furthest_step({"a": 1, "b": 0, "c": 1, "d": 0}) == 3 and evaluation.furthest_step({"a": 0}) == 0


def test_a_cell_with_fewer_seeds_than_its_row_says_so(tmp_path):
    results = str(tmp_path)
    for policy, rates in (("goal", [0.5, 0.7]), ("pds-l1", [0.9])):
        for seed, rate in enumerate(rates):
            rolls = [{"i": i, "success": int(i < 10 * rate), "steps": 5, "draw": 0, "fluctuations": 0} for i in range(10)]
            artifacts.write_json(evaluation.cell_path(results, "coffee", "state", policy, "course", "k", seed),
                                 {"task": "coffee", "obs": "state", "policy": policy, "scale": "course", "seed": seed,
                                  "outcome": {"task": "coffee", "obs": "state", "policy": policy}, "rollouts": rolls})
    lines = table1.table(table1.Table(results=results)).splitlines()
    assert "| coffee | state | 0.60 ± 0.10 (worst) | **0.90 ± 0.00** (1 seed) | 1.00 |" in lines
    # records that say how many seeds they were asked for (--seeds 3): both cells are incomplete
    for path in glob.glob(os.path.join(results, "cells", "*.json")):
        artifacts.write_json(path, {**artifacts.read_json(path), "args": {"seeds": 3}})
    lines = table1.table(table1.Table(results=results)).splitlines()
    assert "| coffee | state | 0.60 ± 0.10 (worst) (2 seeds) | **0.90 ± 0.00** (1 seed) | 1.00 |" in lines


def test_rows_of_other_settings_are_named_by_what_differs():
    base = {"task": "coffee", "steps": 5000, "train_latent": "posterior", "dataset_fingerprint": "a"}
    settings = {("coffee", "state", "course", "h1"): base,
                ("coffee", "state", "course", "h2"): {**base, "train_latent": "prior"},
                ("threading", "state", "course", "h3"): {**base, "task": "threading"}}
    tags = claims.variant_tags(settings)
    assert tags == {("coffee", "state", "course", "h1"): " [train_latent=posterior]",
                    ("coffee", "state", "course", "h2"): " [train_latent=prior]"}          # threading has one row


@pytest.mark.parametrize("dim", [45, 1323])       # a state vector; a 4x4-pooled 84x84 frame
def test_nearest_frame_distances_are_torch_cdist_bitwise(dim):
    """ProgressMap's distances (cdist_mm, the frames' half built once) equal torch.cdist's, bit for bit."""
    g = torch.Generator().manual_seed(dim)
    frames = torch.rand(3000, dim, generator=g) * 4 - 2
    aug = evaluation.augmented(frames)
    for scale in (0.01, 1.0, 10.0):
        for n in (1, 2):
            q = torch.randn(n, dim, generator=g) * scale
            assert torch.equal(evaluation.cdist_mm(q, aug), torch.cdist(q, frames))
    q = frames[[5, 2999]].clone()               # queries that are frames: distance 0, the same index
    assert torch.equal(evaluation.cdist_mm(q, aug), torch.cdist(q, frames))
    assert evaluation.cdist_mm(q, aug).argmin(1).tolist() == [5, 2999]


def test_fluctuation_count_by_hand():
    # progress 0.1 0.3 0.15 0.2 0.05: drops of 0.15 (t=2) and 0.15 (t=4) exceed eta = 0.1
    assert evaluation.fluctuations([0.1, 0.3, 0.15, 0.2, 0.05], eta=0.1) == 2
    assert evaluation.fluctuations([0.1, 0.3, 0.15, 0.2, 0.05], eta=0.2) == 0
    # dual: a step counts once if either subgoal drops
    dual = [[0.1, 0.5], [0.3, 0.3], [0.1, 0.3], [0.2, 0.4]]
    assert evaluation.fluctuations(dual, eta=0.1) == 2                             # t=1 (second), t=2 (first)


@pytest.mark.slow
def test_resumed_sweep_skips_finished_cells(tiny_run, coffee_file, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    args = evaluation.at_scale("course", policy="pds-l1", seeds=2, rollouts=1, workers=1, steps=20, horizon=30,
                               log_every=10, dataset=coffee_file[0], results=str(tmp_path / "res"))
    run = training.with_paths(evaluation.train_args(args)).run
    # --steps 20 is not the course scale's: a run of its own (the beta schedule spans the run's length)
    assert run.startswith(os.path.join("runs", "coffee", "state", "course", "pds-l1-"))
    assert training.with_paths(evaluation.train_args(dataclasses.replace(args, steps=evaluation.at_scale("course").steps))
                               ).run == os.path.join("runs", "coffee", "state", "course", "pds-l1")   # the scale's own
    os.makedirs(run)
    os.symlink(tiny_run, os.path.join(run, "checkpoint.pt"))
    args = dataclasses.replace(args, threads=evaluation.train_args(args).threads)    # as evaluate resolves it
    outcome, key = evaluation.record_key(args, coffee_file[0])
    done = {"task": "coffee", "obs": "state", "policy": "pds-l1", "seed": 0, "scale": "course", "outcome": outcome,
            "rollouts": [{"i": 0, "success": 1, "steps": 5, "draw": 0, "fluctuations": 0, "progress": []}]}
    artifacts.write_json(evaluation.cell_path(args.results, "coffee", "state", "pds-l1", "course", key, 0), done)
    calls = []
    real = evaluation.run_rollouts
    monkeypatch.setattr(evaluation, "run_rollouts", lambda ckpt, task, jobs, *a, **k: calls.append(jobs) or real(ckpt, task, jobs, *a, **k))
    recs = evaluation.evaluate(args)
    assert calls == [[(1, 0)]]                                           # seed 0 was not redone
    assert recs[0]["rollouts"][0]["success"] == 1 and recs[1]["seed"] == 1
    again = evaluation.evaluate(args)
    assert calls == [[(1, 0)]] and again == recs                         # nothing redone at all
    rec = recs[1]
    assert rec["commit"] and rec["args"]["rollouts"] == 1 and rec["args"]["planner"]["modes"] == 10
    assert rec["machine"] == artifacts.machine(args.threads)          # the record names its machine
    assert rec["key"] == key and rec["outcome"]["planner.modes"] == 10 and rec["outcome"]["rollouts"] == 1
    # a quick check with other settings gets records of its own and leaves these alone
    quick = evaluation.evaluate(dataclasses.replace(args, seeds=1, rollouts=2))
    assert calls[-1] == [(0, 0), (0, 1)] and len(quick[0]["rollouts"]) == 2
    assert evaluation.evaluate(args) == recs and len(calls) == 2
    text = table1.table(table1.Table(results=args.results))
    assert "pds-l1" in text and os.path.exists(os.path.join(args.results, "table.png"))
    rows = [line for line in text.split("\nHow far")[0].splitlines() if line.startswith("| coffee")]  # Table I's own
    assert len(rows) == 2 and all("[" in r for r in rows)               # one row per setting, never mixed


@pytest.mark.slow
def test_clear_errors(tmp_path):
    r = subprocess.run([sys.executable, "06_eval.py", "--policy", "visual-3"], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 2 and "unknown subgoal definition 'visual-3'" in r.stderr
    with pytest.raises(Exception, match="no checkpoint at"):
        evaluation.Agent(str(tmp_path / "missing.pt"))
    with pytest.raises(Exception, match="no results"):
        table1.table(table1.Table(results=str(tmp_path / "empty")))


@pytest.mark.slow
def test_video_shows_observation_and_both_subgoals(tiny_run, tmp_path):
    evaluation.write_videos(evaluation.at_scale("course", policy="pds-l1", video=1, horizon=6, results=str(tmp_path)), tiny_run)
    (path,) = [os.path.join(tmp_path, "videos", f) for f in os.listdir(tmp_path / "videos")]
    frames = [f for f in imageio.get_reader(path)]   # (list() trips on the reader's length hint)
    assert path.endswith(".mp4") and len(frames) == 6
    assert frames[0].shape[1] == 3 * 168                                 # observation | time-I | language-I


@pytest.mark.slow
def test_a_rollout_counts_the_plan_steps_its_episode_records(data):
    """rollout's `reached` against the signals that 01's Recorder stores (signals[t] is about s_t):
    an agent that is the scripted expert of the trial's own draw for its first `stop` actions, then
    holds still, reaches the furthest step those signals show over s_1..s_stop; the whole expert
    reaches the plan's last step (success: the state after the last action, which no demo stores)."""
    Env, Expert = tasks.get("push1")
    env = Env()
    _, draw = evaluation.trial_goal(env, "push1", 0, 2)
    ep, _ = data.run_episode("push1", evaluation.trial_seed(0, 2, draw))
    T = len(ep["actions"])

    class ExpertAgent:                  # the trial's expert, seeded as run_episode seeds it
        subgoal = None

        def __init__(self, stop):
            self.stop = stop

        def reset(self, goal):
            self.expert, self.t = None, 0

        def act(self, obs):
            self.expert = self.expert or Expert(env, np.random.default_rng([*evaluation.trial_seed(0, 2, draw), 1]))
            self.t += 1
            a = self.expert.act() if self.t <= self.stop else None
            return np.zeros(env.action_dim) if a is None else np.float32(a)   # as the Recorder stores it

    by_hand = lambda stop: max([0] + [k + 1 for k, name in enumerate(ep["signals"]) if ep["signals"][name][1:stop + 1].any()])
    for stop in (T // 3, 2 * T // 3):
        env.horizon = stop + 5
        r = evaluation.rollout(env, "push1", ExpertAgent(stop), 0, 2)
        assert r["plan"] == list(ep["signals"]) and r["reached"] == by_hand(stop) and r["success"] == 0
    env.horizon = Env().horizon
    whole = evaluation.rollout(env, "push1", ExpertAgent(T), 0, 2)
    assert whole["success"] == 1 and whole["reached"] == len(whole["plan"]) and whole["steps"] == T
    assert {by_hand(T // 3), by_hand(2 * T // 3)} != {0}           # the partial runs got somewhere


@pytest.mark.slow
def test_trial_goal_is_a_demo_goal_and_failed_draws_are_redrawn(data, monkeypatch):
    """The goal of trial (seed, i) is the last stored frame of the episode that 01's collection
    records from the same draw: the state before the final, succeeding action, as a training
    demo's goal, whatever the rollout horizon. A failed expert run is replaced by the next draw,
    the same whatever order the trials run in and whichever env runs them."""
    Env, _ = tasks.get("push1")
    env = Env(horizon=30)                                         # rollouts shorter than the expert needs
    goal, draw = evaluation.trial_goal(env, "push1", 0, 3)
    assert env.horizon == 30                                      # given back after the expert's run
    ep, _ = data.run_episode("push1", evaluation.trial_seed(0, 3, draw))     # a fresh env, collection's code
    assert ep["success"] and ep["rewards"][-1] == 1 and not ep["rewards"][:-1].any()   # one action short of success
    for k in data.LOW_DIM_KEYS:
        np.testing.assert_array_equal(goal[k], ep["obs"][k][-1])
    real = data.run_episode

    def flaky(task, seed, **kw):                                  # draw 0 of every odd trial fails
        ep, e = real(task, seed, **kw)
        return ({**ep, "success": False} if seed[2] == 0 and seed[1] % 2 else ep), e
    monkeypatch.setattr(evaluation.data, "run_episode", flaky)
    forward = [evaluation.trial_goal(env, "push1", 0, i) for i in range(4)]
    backward = [evaluation.trial_goal(Env(), "push1", 0, i) for i in reversed(range(4))][::-1]
    assert [d for _, d in forward] == [0, 1, 0, 1] == [d for _, d in backward]
    for (g1, _), (g2, _) in zip(forward, backward):
        np.testing.assert_array_equal(g1["object"], g2["object"])
    redrawn, _ = real("push1", evaluation.trial_seed(0, 1, 1))    # trial 1's goal is draw 1's demo goal
    np.testing.assert_array_equal(forward[1][0]["object"], redrawn["obs"]["object"][-1])
    monkeypatch.setattr(goals, "MAX_DRAWS", 2)     # where the trial goals are drawn (datagen/goals.py)
    monkeypatch.setattr(evaluation.data, "run_episode", lambda task, seed, **kw: ({"success": False}, None))
    with pytest.raises(RuntimeError, match="failed 2 draws in a row for trial"):
        evaluation.trial_goal(env, "push1", 0, 0)


@pytest.mark.slow
def test_stored_goals_are_the_computed_ones(tiny_run, data, tmp_path, monkeypatch):
    """trial_goals.Store: a trial's goal comes back from the store bitwise, with no expert run, and a
    rollout from a stored goal is the same rollout; a damaged file is recomputed; other code, another folder."""
    Env, _ = tasks.get("coffee")
    store = trial_goals.Store("coffee", evaluation.goal_code(), root=str(tmp_path))
    direct, d0 = evaluation.trial_goal(Env(), "coffee", 0, 1)
    first, d1 = evaluation.trial_goal(Env(), "coffee", 0, 1, goals=store)       # computed, then stored
    agent = evaluation.Agent(tiny_run)
    r_plain = evaluation.rollout(Env(horizon=30), "coffee", agent, 0, 1)
    monkeypatch.setattr(evaluation.data, "run_episode", lambda *a, **k: pytest.fail("the expert ran"))
    again, d2 = evaluation.trial_goal(Env(), "coffee", 0, 1, goals=store)       # from the store
    assert d0 == d1 == d2 and set(direct) == set(first) == set(again)
    for k in direct:
        assert np.array_equal(direct[k], first[k]) and np.array_equal(direct[k], again[k]), k
    assert evaluation.rollout(Env(horizon=30), "coffee", agent, 0, 1, goals=store) == r_plain
    with open(store._path(0, 1), "wb") as f:                                     # damaged: not trusted
        f.write(b"not an npz")
    assert store.get(0, 1) is None
    other = trial_goals.Store("coffee", trial_goals.code_digest([evaluation.trial_seed], (0,)), root=str(tmp_path))
    assert other.dir != store.dir and other.get(0, 1) is None


@pytest.mark.slow
def test_an_image_trials_goal_from_the_unrendered_expert_is_the_rendered_runs(data, tmp_path):
    """An image trial's expert may run without cameras, its last stored state then rendered: every
    key of the goal observation, both cameras' frames included, is the one the rendered run stores;
    the env is left at the trial's initial scene for the rollout's own restart."""
    Env, _ = tasks.get("coffee")
    env, plain = Env(use_camera_obs=True), Env(use_camera_obs=False)
    slow, d_slow = evaluation.trial_goal(env, "coffee", 0, 1)
    fast, d_fast = evaluation.trial_goal(env, "coffee", 0, 1, expert_env=plain)
    assert d_slow == d_fast and set(slow) == set(fast) and set(data.IMAGE_KEYS) <= set(fast)
    for k in slow:
        np.testing.assert_allclose(fast[k], slow[k], atol=1e-9, err_msg=k)
    assert plain.horizon == Env.horizon_default
    # a goal stored by a state cell's trial, rendered for an image cell: the unrendered path's goal, bit for bit
    store = trial_goals.Store("coffee", evaluation.goal_code(), root=str(tmp_path))
    evaluation.trial_goal(plain, "coffee", 0, 1, goals=store)
    stored, d_stored = evaluation.trial_goal(env, "coffee", 0, 1, goals=store)
    assert d_stored == d_fast and set(stored) == set(fast)
    for k in fast:
        assert np.array_equal(stored[k], fast[k]), k


def test_a_record_names_its_machine():
    """artifacts.machine against the sources it reads, taken here another way: the CPU's model line of
    /proc/cpuinfo and its family / model / stepping, the core count, and the imported packages' own version strings."""
    m = artifacts.machine(3)
    assert m["threads"] == 3 and m["cores"] == os.cpu_count()
    assert (m["torch"], m["mujoco"], m["robosuite"]) == (torch.__version__, mujoco.__version__, robosuite.__version__)
    if os.path.exists("/proc/cpuinfo"):
        models = [line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo") if line.startswith("model name")]
        assert m["cpu"] == (models[0] if models else "unknown")
        text = open("/proc/cpuinfo").read().split("\n\n")[0]       # the first processor's block
        ids = [re.search(rf"^{k}\s*: (\S+)$", text, re.M) for k in ("cpu family", "model", "stepping")]
        if all(ids):                                                   # e.g. "cpu family 26 model 2 stepping 1"
            assert m["cpu_id"] == "cpu family {} model {} stepping {}".format(*(i.group(1) for i in ids))
    torch_threads = torch.get_num_threads()
    assert artifacts.machine()["threads"] == torch_threads               # torch's own setting where none is given

