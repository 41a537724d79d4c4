"""The diagnosis arms' settings (docs/diagnosis.md): checkpoints kept along a run and evaluated by step,
the BC-RNN baseline without a goal, and each setting's place in a record's key."""
import dataclasses
import glob
import importlib
import os
import shutil

import numpy as np
import pytest
import torch

from common import artifacts

data = importlib.import_module("01_data")
subgoals = importlib.import_module("02_subgoals")
training = importlib.import_module("05_train")
evaluation = importlib.import_module("06_eval")


@pytest.fixture
def coffee(coffee_file, tmp_path):
    return shutil.copy(coffee_file[0], str(tmp_path / "coffee.hdf5"))


def weights(path):
    ck = torch.load(path, weights_only=True)
    return ck["step"], {f"{m}.{k}": v for m, sd in ck["models"].items() for k, v in sd.items()}


def test_kept_checkpoints_are_the_runs_own_and_change_nothing(coffee, tmp_path):
    common = dict(task="coffee", policy="time-1", dataset=coffee, steps=6, ckpt_every=4)
    plain = training.train(training.at_scale("course", run=str(tmp_path / "plain"), **common))
    kept = training.train(training.at_scale("course", run=str(tmp_path / "kept"), keep_every=3, **common))
    assert sorted(f for f in os.listdir(tmp_path / "kept") if f.startswith("checkpoint_")) == \
        ["checkpoint_3.pt", "checkpoint_6.pt"]
    (s0, a), (s1, b), (s2, c) = (weights(p) for p in (plain, kept, training.kept_path(str(tmp_path / "kept"), 6)))
    assert s0 == s1 == s2 == 6 and all(torch.equal(a[k], b[k]) and torch.equal(a[k], c[k]) for k in a)
    s3, d = weights(training.kept_path(str(tmp_path / "kept"), 3))
    assert s3 == 3 and any(not torch.equal(a[k], d[k]) for k in a)       # step 3's weights, not the last
    # the same run folder whether it keeps or not: keeping is no part of a run's identity
    assert training.with_paths(training.at_scale("course", keep_every=3, **common)).run == \
        training.with_paths(training.at_scale("course", **common)).run


def test_at_step_joins_the_key_only_when_set_and_is_refused_where_nothing_is_kept(coffee, tmp_path):
    args = evaluation.at_scale("course", task="coffee", policy="goal", dataset=coffee, results=str(tmp_path / "r"))
    outcome, key = evaluation.record_key(args, coffee)
    assert "at_step" not in outcome                                     # the committed records keep their keys
    from common import artifacts, cli
    before = cli.outcome(args, ("seeds", *evaluation.LATER))           # the key as it was before them
    assert key == cli.digest({**before, "dataset_fingerprint": artifacts.fingerprint(coffee)})
    at, key_at = evaluation.record_key(dataclasses.replace(args, at_step=2000), coffee)
    assert at["at_step"] == 2000 and key_at != key
    # the horizon, the training seed, steps and demos' data are keyed too (the other arms' settings)
    for change in ({"horizon": 1000}, {"seed": 1}, {"steps": 20000}):
        assert evaluation.record_key(dataclasses.replace(args, **change), coffee)[1] != key, change
    for bad in (dict(at_step=3, steps=6), dict(at_step=4, steps=6, keep_every=3), dict(at_step=9, steps=6, keep_every=3)):
        with pytest.raises(data.UserError, match="is not a step this run keeps"):
            evaluation.evaluate(dataclasses.replace(args, run=str(tmp_path / "run"), **bad))


@pytest.mark.slow
def test_at_step_evaluates_the_kept_checkpoint(coffee, tmp_path, monkeypatch):
    args = evaluation.at_scale("course", task="coffee", policy="goal", dataset=coffee, run=str(tmp_path / "run"),
                               steps=6, keep_every=3, at_step=3, seeds=1, rollouts=1, horizon=3, workers=1,
                               results=str(tmp_path / "r"))
    seen = []
    real = evaluation.run_rollouts
    monkeypatch.setattr(evaluation, "run_rollouts", lambda ckpt, *a, **k: seen.append(ckpt) or real(ckpt, *a, **k))
    (rec,) = evaluation.evaluate(args)
    assert seen == [training.kept_path(str(tmp_path / "run"), 3)] and rec["checkpoint"] == seen[0]
    assert rec["outcome"]["at_step"] == 3 and rec["args"]["at_step"] == 3


def test_bc_rnn_reads_no_goal(coffee, tmp_path):
    assert subgoals.parts("bc-rnn") == [] and subgoals.canonical("BC-RNN") == "bc-rnn"
    assert "bc-rnn" not in subgoals.POLICIES                             # not a Table I column
    ckpt = training.train(training.at_scale("course", task="coffee", policy="bc-rnn", dataset=coffee,
                                            run=str(tmp_path / "bc"), steps=3))
    agent = evaluation.Agent(ckpt)
    obs_dim = agent.models["policy"].rnn.input_size
    goal_run = training.train(training.at_scale("course", task="coffee", policy="goal", dataset=coffee,
                                                run=str(tmp_path / "goal"), steps=3))
    assert obs_dim == evaluation.Agent(goal_run).models["policy"].rnn.input_size // 2   # goal's: [obs, goal]
    with data.open_dataset(coffee) as f:
        obs = [{k: f["data/demo_0/obs"][k][t] for k in f["data/demo_0/obs"]} for t in range(4)]
        goals = [{k: f[f"data/demo_{n}/obs"][k][-1] for k in f[f"data/demo_{n}/obs"]} for n in (0, 1)]

    def acts(agent, g):
        agent.reset(g)
        torch.manual_seed(0)
        return np.stack([agent.act(o) for o in obs])
    np.testing.assert_array_equal(acts(agent, goals[0]), acts(agent, goals[1]))        # two goals, one behaviour
    goal_agent = evaluation.Agent(goal_run)
    assert not np.array_equal(acts(goal_agent, goals[0]), acts(goal_agent, goals[1]))  # where the goal policy's differ


@pytest.fixture(scope="module")
def generated_run(coffee_file, tmp_path_factory):
    """Two Coffee demos generated from the two scripted ones (the sources beside them), and a goal run on them."""
    mimicgen = importlib.import_module("datagen.mimicgen")
    folder = tmp_path_factory.mktemp("gen")
    source = shutil.copy(coffee_file[0], str(folder / "coffee_source.hdf5"))
    path = str(folder / "coffee_generated.hdf5")
    mimicgen.generate(mimicgen.Args(task="coffee", source=source, n=2, out=path, valid_frac=0.5))
    run = str(folder / "run")
    return path, training.train(training.at_scale("course", task="coffee", policy="goal", dataset=path, run=run, steps=2))


@pytest.mark.slow
def test_a_generated_goal_is_the_same_with_one_or_two_workers(generated_run, coffee_file, tmp_path, monkeypatch):
    path, ckpt = generated_run
    source, opts = evaluation.generation_of(path, "coffee")
    assert os.path.basename(source) == "coffee_source.hdf5" and opts["noise"] == 0.05
    with pytest.raises(data.UserError, match="was not generated here"):
        evaluation.generation_of(coffee_file[0], "coffee")
    jobs, runs = [(0, 0), (1, 0)], {}
    for kind, w in (("generated", 1), ("generated", 2), ("expert", 1)):
        monkeypatch.setenv("PDS_GOALS", str(tmp_path / f"{kind}{w}"))         # no goal shared between the runs
        runs[kind, w] = list(evaluation.run_rollouts(ckpt, "coffee", jobs, w, 0.1, kind, horizon=3,
                                                     dataset=path, goal_source=kind))
    assert runs["generated", 1] == runs["generated", 2]
    stored = {k: sorted(glob.glob(str(tmp_path / f"{k[0]}{k[1]}" / "coffee" / "*" / "*.npz"))) for k in runs}
    assert [os.path.basename(p) for p in stored["generated", 1]] == ["seed0_trial0.npz", "seed1_trial0.npz"]
    goal = lambda p: np.load(p)["state"]
    for a, b in zip(stored["generated", 1], stored["generated", 2]):
        np.testing.assert_array_equal(goal(a), goal(b))                          # bit for bit
    assert stored["generated", 1][0].split(os.sep)[-2] != stored["expert", 1][0].split(os.sep)[-2]   # its own store
    assert not np.array_equal(goal(stored["generated", 1][0]), goal(stored["expert", 1][0]))   # another goal
    # the key: the goal source joins it when set
    args = evaluation.at_scale("course", task="coffee", policy="goal", dataset=path)
    assert "goal_source" not in evaluation.record_key(args, path)[0]
    assert evaluation.record_key(dataclasses.replace(args, goal_source="generated"), path)[0]["goal_source"] == "generated"


def test_the_diagnosis_tables_count_by_hand(tmp_path):
    """Two horizons of goal, 3 seeds x 4 rollouts each, written by hand; every number recounted here."""
    from common import artifacts
    diagnosis = importlib.import_module("paper.diagnosis")
    wins = {0: [[1, 0, 0, 0], [1, 1, 0, 0], [0, 0, 0, 0]], 1000: [[1, 1, 0, 0], [1, 1, 1, 0], [1, 0, 0, 0]]}
    for horizon, per_seed in wins.items():
        cap = horizon or 500
        for seed, succ in enumerate(per_seed):
            # failures: the first ran out of time at plan step 2, any other stopped early (steps < horizon)
            rolls = [{"success": s, "steps": 300 if s else (cap if j == 2 else 120), "draw": 0, "fluctuations": 0,
                      "reached": 4 if s else 2} for j, s in enumerate(succ)]
            outcome = {"task": "hammer_cleanup", "horizon": horizon, "steps": 5000, "seed": 0,
                       "dataset_fingerprint": "abcdef0123"}
            artifacts.write_json(evaluation.cell_path(str(tmp_path), "hammer_cleanup", "state", "goal", "course",
                                                      f"h{horizon}", seed),
                                 {"task": "hammer_cleanup", "obs": "state", "policy": "goal", "scale": "course",
                                  "seed": seed, "outcome": outcome, "rollouts": rolls,
                                  "args": {"task": "hammer_cleanup", "policy": "goal", "scale": "course",
                                           "demos": 100, "steps": 5000, "horizon": horizon}})
    (k500, s500), (k1000, s1000) = diagnosis.arm_rows(evaluation.load_cells(str(tmp_path)), ("horizon",)).items()
    assert k500 == ("goal", 500, "abcdef") and k1000 == ("goal", 1000, "abcdef")     # the data's version last
    rates = np.array([0.25, 0.5, 0.0])
    assert s500["mean"] == pytest.approx(rates.mean()) and s500["std"] == pytest.approx(rates.std())
    assert s500["binomial"] == pytest.approx(np.sqrt(0.25 * 0.75 / 12)) and s500["n"] == 12
    timeouts = sum(1 for succ in wins[0] for j, s in enumerate(succ) if not s and j == 2)        # one per seed
    assert s500["failures"] == 9 and s500["timeouts"] == timeouts == 3 and s500["timeouts_by_step"] == {2: 3}
    assert s1000["mean"] == pytest.approx(np.mean([0.5, 0.75, 0.25])) and s1000["timeouts"] == 2
    doc = tmp_path / "doc.md"
    doc.write_text("# D\n<!-- diagnosis -->\nold\n<!-- /diagnosis -->\nend\n")
    os.makedirs(tmp_path / "out")
    text = diagnosis.report(diagnosis.Args(results=str(tmp_path), out=str(tmp_path / "out"), doc=str(doc)))
    assert "| goal | 500 | abcdef | 0.25 ± 0.20 (3) | 0.12 | 3/9 | 2: 3 |" in text
    assert doc.read_text() == "# D\n<!-- diagnosis -->\n" + text + "\n<!-- /diagnosis -->\nend\n"
    assert os.path.exists(tmp_path / "out" / "diagnosis_horizon.png")


def test_goal_gap_by_hand(tmp_path):
    """A trial goal equal to a training goal is at 0; one moved by d in a normalised unit is at d."""
    from common import trial_goals
    from test_subgoals import tiny_dataset
    diagnosis = importlib.import_module("paper.diagnosis")
    path = tiny_dataset(data, str(tmp_path / "t.hdf5"), n=10)
    keys = ["robot0_eef_pos", "object"]
    train, valid = data.load_demos(path, keys, "train"), data.load_demos(path, keys, "valid")
    assert len(valid) == 1
    stats = data.normalization_stats(train, keys)
    first = next(iter(train.values()))
    goal = {k: first["obs"][k][-1] for k in keys}
    moved = {**goal, "object": goal["object"] + np.array([3.0, 0.0]) * stats["object"]["std"]}
    store = trial_goals.Store("toy", "code", root=str(tmp_path / "goals"))
    store.put(0, 0, 0, np.zeros(3), goal)
    store.put(0, 1, 0, np.zeros(3), moved)
    gap = diagnosis.goal_gap(path, store.dir, keys)
    assert gap["test"][0] == 0
    norm = lambda o: np.concatenate([(o[k] - stats[k]["mean"]) / stats[k]["std"] for k in keys])
    others = [norm({k: d["obs"][k][-1] for k in keys}) for d in train.values()]
    assert gap["test"][1] == pytest.approx(min(np.linalg.norm(o - norm(moved)) for o in others))
    assert gap["test"][1] <= 3.0 + 1e-9
    (v,) = valid.values()
    assert gap["held_out"] == [pytest.approx(min(np.linalg.norm(o - norm({k: v["obs"][k][-1] for k in keys})) for o in others))]
    rec = {"dataset_fingerprint": "0123456789", **{k: diagnosis.summary(v) for k, v in gap.items()}}
    text = diagnosis.gap_table(rec)
    assert f"| the trials' (the expert's last frames) | 2 | {np.mean(gap['test']):.2f} | {np.median(gap['test']):.2f} |" in text


def test_demo_lengths_are_the_files_own(coffee_file, tmp_path):
    diagnosis = importlib.import_module("paper.diagnosis")
    path, eps = coffee_file
    T = np.array([len(e["actions"]) for e in eps])
    known = diagnosis.write_lengths(diagnosis.Lengths(dataset=path, out=str(tmp_path)))
    version = artifacts.fingerprint(path)[:6]
    got = known[f"{path}@{version}"]                 # one entry per file and content
    assert got["demos"] == 2 and got["mean"] == pytest.approx(T.mean()) and got["std"] == pytest.approx(T.std())
    assert got["fraction_of_horizon"] == pytest.approx(T.mean() / 400) and got["kind"] == "scripted"
    assert (f"| {path} | {version} | scripted | 2 | {T.mean():.0f} ± {T.std():.0f} | {T.mean() / 400:.2f} |"
            in diagnosis.lengths_table(known))


@pytest.mark.slow
def test_a_generated_files_lengths_name_its_sources(generated_run, tmp_path):
    """A generated file's entry carries its sources' content hash and its attempt count, read back from the
    file's generation record, so the scale curve can keep one source file's nested files on one line."""
    diagnosis = importlib.import_module("paper.diagnosis")
    path, _ = generated_run
    got = diagnosis.demo_lengths(path)
    source = os.path.join(os.path.dirname(path), "coffee_source.hdf5")
    assert got["kind"] == "generated" and got["source_fingerprint"] == artifacts.fingerprint(source)
    with data.open_dataset(path) as f:
        n_all = len(f["data"].keys())                     # the successes and the kept failures: every attempt
    assert got["attempts"] == n_all and got["demos"] == 2


def test_training_seeds_arm_keeps_files_trained_more_than_once_and_the_scale_curve_its_lineage(tmp_path):
    """Arm 6's rows are the files with two or more training seeds (a file trained once shows no spread); the
    scale curve draws only the calibrated operator's files, found by content hash whatever path read them."""
    from common import artifacts
    diagnosis = importlib.import_module("paper.diagnosis")

    def record(name, seed, dataset, version, demos=100, sources=None, win=1):
        rolls = [{"success": win, "steps": 300 if win else 500, "draw": 0, "fluctuations": 0, "reached": 4 if win else 2}]
        outcome = {"task": "hammer_cleanup", "horizon": 0, "steps": 5000, "seed": seed,
                   "dataset_fingerprint": version + "0123"}
        rec = {"task": "hammer_cleanup", "obs": "state", "policy": "goal", "scale": "course", "seed": 0,
               "outcome": outcome, "rollouts": rolls, "args": {"task": "hammer_cleanup", "policy": "goal",
                                                                "scale": "course", "demos": demos, "steps": 5000,
                                                                "seed": seed, "dataset": dataset}}
        rec.update({"sources": sources} if sources else {})
        artifacts.write_json(evaluation.cell_path(str(tmp_path), "hammer_cleanup", "state", "goal", "course", name, 0),
                             rec)

    record("a0", 0, "", "aaaaaa")
    record("a1", 1, "", "aaaaaa")
    record("b0", 0, "data/other.hdf5", "bbbbbb")                 # trained once: not in arm 6
    rows = diagnosis.arm_rows(evaluation.load_cells(str(tmp_path)), ("data", "seed"), spread="seed")
    assert list(rows) == [("goal", "data/hammer_cleanup.hdf5", 0, "aaaaaa"), ("goal", "data/hammer_cleanup.hdf5", 1, "aaaaaa")]
    assert diagnosis.scale_points(evaluation.load_cells(str(tmp_path))) == {}                  # none calibrated
    record("c0", 0, "data/hammer_cleanup_d300.hdf5", "cccccc", demos=300, sources="calibrated")
    record("c1", 0, "data/diag/calibrated.hdf5", "dddddd", sources="calibrated")
    record("d0", 0, "data/diag/untagged.hdf5", "dddddd", win=0)   # the same content, by an older record: joins
    points = diagnosis.scale_points(evaluation.load_cells(str(tmp_path)))
    assert points == {("goal", 5000, "?"): [(100, 0.5, 0.5), (300, 1.0, 0.0)]}       # aaaaaa and bbbbbb left out
    # a 1000-demo file made from another machine's sources (eeeeee): its own line, not pooled with the others
    record("e0", 0, "data/hammer_cleanup_d1000.hdf5", "eeeeee", demos=1000, sources="calibrated", win=0)
    known = {"x@cccccc": {"fingerprint": "cccccc0123"}, "y@eeeeee": {"fingerprint": "eeeeee0123",
                                                                      "source_fingerprint": "5005ce0123"}}
    points = diagnosis.scale_points(evaluation.load_cells(str(tmp_path)), known)
    assert points == {("goal", 5000, "?"): [(100, 0.5, 0.5), (300, 1.0, 0.0)], ("goal", 5000, "5005ce"): [(1000, 0.0, 0.0)]}
    assert diagnosis.scale_curve(points, str(tmp_path / "s.png")) == str(tmp_path / "s.png")
