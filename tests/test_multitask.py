"""08_multitask.py: the mixture's balanced sampling and statistics, checked against independent
computations; a tiny two-task run on frozen features that acts in both tasks; and the state
variant end to end (generated... scripted demos, training, records for each task)."""
import importlib
import os

import numpy as np
import pytest
import torch

from common import artifacts
from encoders import bc_encoder

multi = importlib.import_module("08_multitask")
training, evaluation, vip = multi.training, multi.evaluation, multi.vip


def test_balanced_windows_give_each_task_an_equal_share_and_stay_inside_it():
    """Three tasks of 100, 1000 and 10 windows: each gets 1/3 of the draws (binomial, 5 sigma), every
    start lies in its task's rows, and within the small task every window is equally likely."""
    rows = np.array([[0, 100], [100, 1000], [1100, 10]])
    n = 60_000
    starts = multi.balanced_windows({"task_rows": rows}, np.random.default_rng(0), n)
    task = np.searchsorted(rows[:, 0], starts, side="right") - 1
    assert ((starts >= rows[task, 0]) & (starts < rows[task, 0] + rows[task, 1])).all()
    sigma = np.sqrt(n * (1 / 3) * (2 / 3))
    assert (np.abs(np.bincount(task, minlength=3) - n / 3) < 5 * sigma).all()
    small = np.bincount(starts[task == 2] - 1100, minlength=10)
    m = (task == 2).sum()
    assert (np.abs(small - m / 10) < 5 * np.sqrt(m * 0.1 * 0.9)).all()


def test_balanced_stats_weight_each_task_equally():
    """The pooled mean and std of the mixture with row weights 1 / (K n_k), computed directly."""
    rng = np.random.default_rng(1)
    groups = [{f"d{i}": {"obs": {"x": rng.normal(mu, sd, (T, 3))}, "actions": np.zeros((T, 7))}
               for i, T in enumerate(lengths)} for mu, sd, lengths in ((0, 1, (30, 50)), (5, 3, (400,)), (-2, 0.01, (7, 9)))]
    got = multi.balanced_stats(groups, ["x"], std_floor=0.0)["x"]
    x = np.concatenate([d["obs"]["x"] for g in groups for d in g.values()])
    w = np.concatenate([np.full(len(d["actions"]), 1 / (len(groups) * sum(len(e["actions"]) for e in g.values())))
                        for g in groups for d in g.values()])
    mean = (w[:, None] * x).sum(0)
    np.testing.assert_allclose(got["mean"], mean, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(got["std"], np.sqrt((w[:, None] * (x - mean) ** 2).sum(0)), rtol=1e-10)
    assert (multi.balanced_stats(groups, ["x"])["x"]["std"] >= multi.data.STD_FLOOR).all()


def test_pad_object_and_names():
    padded = multi.pad_object({"object": np.ones((4, 3)), "robot0_eef_pos": np.zeros((4, 3))}, 5)
    assert padded["object"].shape == (4, 5) and (padded["object"][:, 3:] == 0).all() and (padded["object"][:, :3] == 1).all()
    with pytest.raises(multi.UserError, match="at least two"):
        multi.resolve(multi.at_scale("course", tasks="coffee"))
    with pytest.raises(multi.UserError, match="at least two"):
        multi.resolve(multi.at_scale("course", tasks="coffee,push1"))
    a = multi.resolve(multi.at_scale("course"))
    assert a.factor == 7 and multi.per_task(a) == 100 and multi.train_args(a).planner.latent == 7 * 64
    p = multi.resolve(multi.at_scale("paper"))      # the paper's: 10 x 1000 episodes over 7 tasks, l_t 10 x 64
    assert p.factor == 10 and multi.per_task(p) == 1429 and multi.train_args(p).planner.latent == 640
    assert multi.member_args(p, "kitchen").dataset.endswith("kitchen_image_paper_n1429.hdf5")


def two_task_images(data, folder, L=20):
    """Synthetic image datasets of two tasks whose object vectors differ in width (5 and 7)."""
    rng = np.random.default_rng(0)
    for task, env, width in (("coffee", "Coffee_D0", 5), ("threading", "Threading_D0", 7)):
        eps = []
        for _ in range(2):
            obs = {"robot0_eef_pos": rng.normal(size=(L, 3)), "robot0_eef_quat": rng.normal(size=(L, 4)),
                   "robot0_gripper_qpos": rng.normal(size=(L, 2)), "object": rng.normal(size=(L, width)),
                   **{k: rng.integers(0, 256, (L, 84, 84, 3), dtype=np.uint8) for k in data.IMAGE_KEYS}}
            eps.append({"obs": obs, "actions": rng.uniform(-1, 1, (L, 7)), "states": np.zeros((L, 3)),
                        "rewards": np.zeros(L), "dones": np.eye(1, L, L - 1)[0], "model_file": "",
                        "signals": {"a": (np.arange(L) >= 8).astype(int)}, "plan": [["a", "do a"]], "success": True})
        data.write_dataset(os.path.join(folder, f"{task}_image.hdf5"), eps, {"env_name": env}, valid_frac=0.5)


def test_the_table_averages_per_seed_marks_missing_records_and_fills_the_readme(tmp_path):
    """Synthetic records, two tasks x two seeds: each task's mean +- population std over seeds, the
    average over tasks taken per seed first, a policy short of records says so and gets no average
    where a task lacks its seed; the README's block between the markers is replaced by the table."""
    rates = {("goal", "coffee"): [0.2, 0.4], ("goal", "threading"): [0.6, 0.0],
             ("time-1", "coffee"): [0.5, 0.7], ("time-1", "threading"): [0.1],
             ("pds-v1", "coffee"): [0.5, 0.5], ("pds-v1", "threading"): [0.4, 0.6]}
    for (policy, task), rs in rates.items():
        for seed, rate in enumerate(rs):
            artifacts.write_json(str(tmp_path / "multitask" / "cells" / f"{task}_{policy}_{seed}.json"), {
                "task": task, "obs": "image", "scale": "course", "policy": policy, "seed": seed,
                "rollouts": [{"success": i < 10 * rate} for i in range(10)],
                "success_rate": rate, "wall_s": 60.0 * (seed + 1), "train_wall_s": 600.0, "args": {"seeds": 2},
                "multitask": {"tasks": ["coffee", "threading"], "per_task": 100, "factor": 2}})
    readme = tmp_path / "README.md"
    readme.write_text("intro\n<!-- multitask -->\nold table\n<!-- /multitask -->\nrest\n")
    text = multi.table(multi.Table(results=str(tmp_path), readme=str(readme)))
    goal = next(line for line in text.splitlines() if line.startswith("| goal |"))
    per_seed = [np.mean([0.2, 0.6]), np.mean([0.4, 0.0])]          # seed 0, seed 1: the tasks' mean
    assert goal == (f"| goal | {np.mean([0.2, 0.4]):.2f} ± {np.std([0.2, 0.4]):.2f} | 0.30 ± 0.30 | "
                    f"{np.mean(per_seed):.2f} ± {np.std(per_seed):.2f} | {multi.PAPER['goal']} |")
    short = next(line for line in text.splitlines() if line.startswith("| time-1 "))
    assert short.startswith("| time-1 (3 of 4 records) | 0.60 ± 0.10 | 0.10 ± 0.00 | 0.30 ± 0.00 |")   # seed 0 only: (0.5 + 0.1) / 2
    assert "| pds-v2 (0 of 4 records) | - | - | - | 0.28 |" in text      # queued: every policy has a row
    # the claims on the complete policies only (goal, PDS-v1; time-I lacks a record): binomial errors by hand
    err = np.hypot(np.sqrt(2 * 0.3 * 0.7 / 20) / 2, np.sqrt(2 * 0.5 * 0.5 / 20) / 2)
    assert f"every subgoal policy beats goal-conditioned: **held**" in text and "(1 subgoal policies)" in text
    assert f"PDS-v1 has the best multi-task average (Sec. V-E): **held**" in text
    assert f"margin +0.20 ± {err:.2f}" in text and "pds-v1 0.50 ± 0.05 (seeds)" in text
    assert "goal 16 min" in text and "time-1 14 min" in text     # 600 s + each record's 60 s (seed 0), 120 s (seed 1)
    body = readme.read_text()
    assert body.startswith("intro\n<!-- multitask -->\n") and body.endswith("<!-- /multitask -->\nrest\n")
    assert "old table" not in body and goal in body
    assert (tmp_path / "multitask" / "table.md").read_text() == text
    assert [p.name for p in (tmp_path / "multitask").glob("*.png")] == [
        f"table_image_course_{multi.cli.digest(['coffee', 'threading'], 6)}.png"]     # not the seven: its own name
    recs = {"goal": {"coffee": [{"success_rate": 0.2, "seed": 0}, {"success_rate": 0.4, "seed": 1}]}}
    _, means = multi.rows(recs, ["coffee", "threading"])     # threading has no records: no average either
    means["goal"]["average"] = 0.3                              # stands in for a complete policy's average
    grid = multi.figure(means, ["coffee", "threading"], str(tmp_path / "f.png"), "test")
    np.testing.assert_allclose(grid[0], [0.3, np.nan, 0.3, 0.23])                  # mean, missing, ours, paper's
    assert np.isnan(grid[1, :3]).all() and grid[1, 3] == 0.29 and np.isnan(grid[2]).all()


def test_the_table_never_pools_a_policys_records_under_two_keys(tmp_path):
    """One policy's records of one mixture under two keys (member files remade with other content): the
    table refuses, naming both keys, until --where picks one by its data's fingerprint (or by key)."""
    for key, fp, rate in (("k1", "aaaa11", 1.0), ("k2", "bbbb22", 0.0)):
        for task in ("coffee", "threading"):
            artifacts.write_json(str(tmp_path / "multitask" / "cells" / f"{task}_goal_{key}.json"), {
                "task": task, "obs": "image", "scale": "course", "policy": "goal", "seed": 0, "key": key,
                "outcome": {"steps": 5000, "dataset_fingerprint": fp}, "rollouts": [{"success": rate > 0}] * 10,
                "success_rate": rate, "wall_s": 60.0, "train_wall_s": 600.0, "args": {"seeds": 1},
                "multitask": {"tasks": ["coffee", "threading"], "per_task": 100, "factor": 2}})
    with pytest.raises(multi.UserError, match=r"goal: key k1 on data aaaa11 \(2 records\), key k2 on data bbbb22"):
        multi.table(multi.Table(results=str(tmp_path)))
    for where, rate in (("dataset=bbbb", "0.00"), ("key=k1", "1.00"), ("dataset!=bbbb", "1.00")):
        text = multi.table(multi.Table(results=str(tmp_path), where=where))
        assert next(line for line in text.splitlines() if line.startswith("| goal |")).startswith(
            f"| goal | {rate} ± 0.00 | {rate} ± 0.00 | {rate} ± 0.00 |")
    with pytest.raises(multi.UserError, match="matches --where"):
        multi.table(multi.Table(results=str(tmp_path), where="steps=20000"))


def test_the_sweep_runs_the_papers_four_first_then_the_rest_each_once(monkeypatch):
    """`sweep --policies all`: goal, time-I, PDS-v1, PDS-l1, then Table I's other six in its order;
    a list is taken as given (aliases made canonical, repeats dropped); each policy's cell is one evaluate."""
    order = multi.sweep_order("all")
    assert order[:4] == ["goal", "time-1", "pds-v1", "pds-l1"] and sorted(order) == sorted(multi.subgoals.POLICIES)
    assert order[4:] == [p for p in multi.subgoals.POLICIES if p not in order[:4]]
    assert multi.sweep_order("PDS-l1,time-I,pds-l1") == ["pds-l1", "time-1"]
    seen = []
    monkeypatch.setattr(multi, "evaluate", lambda a: seen.append(a) or a.policy)
    args = multi.at_scale("course", multi.Sweep, policies="pds-v2,goal", tasks="coffee,threading")
    assert multi.main(args) == {"pds-v2": "pds-v2", "goal": "goal"}
    for a, policy in zip(seen, ["pds-v2", "goal"]):    # eval's configuration, so its records' keys are eval's
        assert a == multi.at_scale("course", policy=policy, tasks="coffee,threading")


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["frozen", "bc"])
def test_a_two_task_run_trains_on_the_shared_encoder_and_acts_in_both_tasks(data, tmp_path, monkeypatch, kind):
    """Frozen features: one encoder (VIP's trained on both tasks' frames, or BC-pretrained on an equal
    share of them) makes every member's features (the encoder on a fresh frame equals its cached row),
    the checkpoint keeps it, l_t is K x 64 wide, and the one agent acts in each task; the state variant
    pads the narrower task's objects."""
    monkeypatch.chdir(tmp_path)
    two_task_images(data, str(tmp_path))
    seen, pretrain = {}, bc_encoder.pretrain
    monkeypatch.setattr(bc_encoder, "pretrain", lambda demos, *a, **k: seen.update(demos) or pretrain(demos, *a, **k))
    monkeypatch.setattr(multi, "BC_FRAMES", 30)
    args = multi.resolve(multi.at_scale("course", tasks="threading,coffee", policy="pds-l1", steps=3, log_every=1,
                                        data_dir=str(tmp_path), subgoals={"vip_steps": 3}, bc={"updates": 3}, threads=1,
                                        image_encoder=kind))
    assert multi.at_scale("course").image_encoder == "frozen"
    targs = multi.train_args(args)
    ckpt = training.train(targs, multi.mixture(args))
    ck = torch.load(ckpt, weights_only=True)
    assert ck["args"]["planner"]["latent"] == 2 * 64 and ck["dims"]["obs_dim"] == 2 * 32
    assert sorted(seen) == (["coffee", "threading"] if kind == "bc" else [])   # BC: one equal share per task
    for task, share in seen.items():
        train = data.load_demos(str(tmp_path / f"{task}_image.hdf5"), None, "train")
        assert len(share["actions"]) == min(30, sum(len(d["actions"]) for d in train.values()))
        assert share["obs"]["agentview_image"].shape[1:] == (84, 84, 3)
    where = (bc_encoder if kind == "bc" else vip).weights_path
    weights = torch.load(where(targs.dataset), weights_only=True)["encoder"]
    for k, w in weights.items():                       # the shared encoder, beside the manifest
        torch.testing.assert_close(ck["models"]["frames"][f"frame.{k}"], w)
    own = str(tmp_path / "coffee_image.hdf5")          # a member's own encoder is not it (BC: none is made)
    assert not os.path.exists(bc_encoder.weights_path(own))
    if kind == "frozen":                               # VIP: the member's own, made by its labelling, differs
        assert not torch.equal(torch.load(vip.weights_path(own), weights_only=True)["encoder"]["net.0.weight"],
                               weights["net.0.weight"])
    member = str(tmp_path / "threading_image.hdf5")
    cache = vip.features(member, weights, path=multi.features_cache(member, targs.dataset, kind))
    enc = multi.subgoals.FrameEncoder(32)
    enc.load_state_dict(weights)
    demo = data.load_demos(member, data.IMAGE_KEYS, "all")["demo_1"]
    with torch.no_grad():
        fresh = np.concatenate([enc(torch.as_tensor(demo["obs"][k][5:6]))[0].numpy() for k in data.IMAGE_KEYS])
    np.testing.assert_allclose(cache["demo_1"][5], fresh, rtol=1e-4, atol=1e-5)
    assert set(ck["stats"]) == {*multi.gmm_rnn.PROPRIO_KEYS, vip.FEATURES}      # one normaliser, no task's own
    for task in ("coffee", "threading"):
        ag = multi.MultiAgent(ckpt, task=task)
        o = {k: v[3] for k, v in data.load_demos(str(tmp_path / f"{task}_image.hdf5"), None, "all")["demo_0"]["obs"].items()}
        ag.reset(o)
        assert ag.act(o).shape == (7,) and ag.subgoal.shape == (1, 2, 64)
        assert sum(len(v) for v in ag.demo_vectors().values()) > 0
    with pytest.raises(multi.UserError, match="not kitchen"):
        multi.MultiAgent(ckpt, task="kitchen")
    # the state variant on the same two files: objects padded to 7, and the narrower task acts padded
    state = multi.resolve(multi.at_scale("course", obs="state", tasks="coffee,threading", policy="time-1", steps=3,
                                         log_every=1, threads=1, data_dir=str(tmp_path)))
    for task in ("coffee", "threading"):   # the state members are the same files (state rows read their low-dim obs)
        os.link(tmp_path / f"{task}_image.hdf5", tmp_path / f"{task}.hdf5")
    sckpt = training.train(multi.train_args(state), multi.mixture(state))
    ag = multi.MultiAgent(sckpt, task="coffee")
    assert len(ag.stats["object"]["mean"]) == 7 and ag.width == 7
    o = {k: v[2] for k, v in data.load_demos(str(tmp_path / "coffee.hdf5"), data.LOW_DIM_KEYS, "all")["demo_0"]["obs"].items()}
    x, _ = ag.inputs(o)
    assert x.shape == (3 + 4 + 2 + 7,) and torch.equal(x[-2:], torch.as_tensor(-ag.stats["object"]["mean"][-2:] /
                                                                                  ag.stats["object"]["std"][-2:], dtype=x.dtype))
    ag.reset(o)
    assert ag.act(o).shape == (7,)


@pytest.mark.slow
def test_the_state_mixture_end_to_end_writes_a_record_per_task_and_seed(tmp_path, monkeypatch):
    """Two scripted demos of Coffee and of Threading, 3 steps, one 12-step rollout per task: one record
    per task, keyed by the manifest; a rerun reuses them; the table shows both tasks and the average."""
    monkeypatch.chdir(tmp_path)
    args = multi.at_scale("course", obs="state", tasks="coffee,threading", policy="time-1", steps=3, demos=2,
                          demos_from="scripted", seeds=1, rollouts=1, horizon=12, workers=1, threads=1)
    recs = multi.evaluate(args)
    assert set(recs) == {"coffee", "threading"} and all(len(r) == 1 for r in recs.values())
    for task, (rec,) in recs.items():
        assert rec["task"] == task and rec["multitask"]["per_task"] == 2 and rec["rollouts"][0]["steps"] <= 12
        assert rec["multitask"]["members"][task]["dataset"] == f"data/{task}_scripted.hdf5"
    again = multi.evaluate(args)
    assert again == recs
    text = multi.table(multi.Table())
    assert "| time-1 |" in text and "coffee" in text and "threading" in text
