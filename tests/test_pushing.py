"""07_pushing_sim.py: a tiny study end to end (collect, label, train, trials, Table II), the
table's counts against the trial records, the cache, the Fig. 5 figure, and clear errors."""
import dataclasses
import importlib
import os

import h5py
import matplotlib.image
import pytest

from common import artifacts
from datagen import mimicgen

pushing = importlib.import_module("07_pushing_sim")
evaluation = importlib.import_module("06_eval")
training = importlib.import_module("05_train")
subgoals = importlib.import_module("02_subgoals")


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("pushing")
    args = pushing.Args(tasks="push1", policies="goal,pds-l1", demos=2, trials=2, steps=6, workers=2,
                        demos_from="scripted",   # generation itself: tests/test_mimicgen.py; the dispatch: below
                        data=str(root / "data"), runs=str(root / "runs"), results=str(root / "results"))
    text = pushing.main(args)
    return args, text


@pytest.mark.slow
def test_tiny_study_writes_table_ii_from_its_trials(tiny):
    args, text = tiny
    recs = {r["policy"]: r for r in evaluation.load_cells(args.results)}
    assert set(recs) == {"goal", "pds-l1"}
    for p, r in recs.items():
        assert r["train_steps"] == 6 and len(r["rollouts"]) == 2
        k = sum(o["success"] for o in r["rollouts"])                           # counted here, by hand
        row = next(l for l in text.splitlines() if l.startswith(f"| {pushing.NAMES[p]} |"))
        ours, paper = [c.strip() for c in row.strip("|").split("|")[1:]]
        assert ours == f"{k}/2"
        assert paper == f"{pushing.PAPER[p][0]}/20"
    runs = 2 + sum(o["draw"] for o in recs["goal"]["rollouts"])
    assert f"| *scripted expert (gives the goals; its runs)* | 2/{runs} | - |" in text
    with open(os.path.join(args.results, "table2_state.md")) as f:
        assert f.read() == text
    assert os.path.getsize(os.path.join(args.results, "table2_state.png")) > 0
    ck = training.load_checkpoint(os.path.join(args.runs, "push1", "state", "pds-l1", "checkpoint.pt"))
    assert ck["step"] == 6 and ck["args"]["dataset"].endswith("push1.hdf5")
    with h5py.File(ck["args"]["dataset"]) as f:                                # all demos train (no valid split)
        assert len(f["mask/train"]) == 2 and len(f["mask/valid"]) == 0


@pytest.mark.slow
def test_rerun_does_nothing_and_the_table_command_reads_the_cache(tiny, monkeypatch):
    args, text = tiny
    boom = lambda *a, **k: pytest.fail("a cached study trained or ran trials again")
    monkeypatch.setattr(training, "train", boom)
    monkeypatch.setattr(evaluation, "run_rollouts", boom)
    assert pushing.main(args) == text
    assert pushing.main(pushing.Table(**vars(args))) == text


@pytest.mark.slow
def test_trials_rerun_when_the_training_budget_changes(tiny, monkeypatch):
    args, _ = tiny
    calls = []
    monkeypatch.setattr(training, "train", lambda targs: calls.append(targs.steps) or "ckpt")
    monkeypatch.setattr(training, "load_checkpoint", lambda path: {"step": 7})
    monkeypatch.setattr(evaluation, "run_rollouts", lambda ckpt, task, jobs, *a, **k: [
        {"i": i, "success": 1, "steps": 3, "draw": 0, "reached": 3, "fluctuations": 0, "progress": [], "plan": ["a", "b", "c"]}
        for _, i in jobs])
    other = dataclasses.replace(pushing.resolve(args), steps=7, results=args.results + "_other", policies="goal")
    rec = pushing.trials(other, "push1", "state", "goal")
    assert calls == [7] and rec["successes"] == 2 and rec["train_steps"] == 7


@pytest.mark.slow
def test_figure_shows_decoded_subgoals_beside_real_frames(tiny):
    args, _ = tiny
    data = pushing.dataset(pushing.resolve(args), "push1", "image")                     # 2 demos with frames
    short = subgoals.Args(vip_steps=20)                                               # a short VIP embedder: fast
    subgoals.label(data, short)
    path = pushing.main(pushing.Figure(**{**vars(args), "figure_policy": "pds-l1", "steps": 2, "subgoals": short}))
    im = matplotlib.image.imread(path)
    assert im.shape[0] > 500 and im.shape[1] > 500                             # 4 rows (dual) x 4 columns
    ck = training.load_checkpoint(os.path.join(args.runs, "push1", "image", "pds-l1", "checkpoint.pt"))
    assert ck["args"]["obs"] == "image" and ck["args"]["policy"] == "pds-l1"


@pytest.mark.slow
def test_errors_say_what_to_do(tiny):
    args, _ = tiny
    with pytest.raises(pushing.UserError, match="not a pushing task"):
        pushing.resolve(dataclasses.replace(args, tasks="coffee"))
    with pytest.raises(pushing.UserError, match="unknown subgoal definition"):
        pushing.resolve(dataclasses.replace(args, policies="goal,visual-9"))
    with pytest.raises(pushing.UserError, match="figure-policy"):
        pushing.figure(pushing.resolve(dataclasses.replace(args, figure_policy="goal")))
    with pytest.raises(Exception, match="holds 2 training demos"):
        pushing.dataset(pushing.resolve(dataclasses.replace(args, demos=3)), "push1", "state")
    empty = dataclasses.replace(args, results=args.results + "_none")
    with pytest.raises(Exception, match="run `python 07_pushing_sim.py"):
        pushing.table(pushing.resolve(empty))


@pytest.mark.slow
def test_a_run_longer_than_asked_is_an_error_not_a_silent_mismatch(tiny):
    args, _ = tiny
    shorter = dataclasses.replace(pushing.resolve(args), steps=3, results=args.results + "_short")
    with pytest.raises(training.TrainingError, match=r"is a 6-step run \(at step 6\), not --steps 3"):
        pushing.trials(shorter, "push1", "state", "goal")


def test_table_columns_from_hand_written_records(tmp_path):
    """Both tasks: each cell is k/n of its record, the paper columns are Table II's (Task 2
    included), a policy missing on one task shows '-', and the expert row counts its runs
    (a trial whose first expert run failed was redrawn: 3 goals from 4 runs)."""
    args = pushing.Table(results=str(tmp_path))
    outcomes = {("push1", "goal"): [1, 0, 1], ("push2", "goal"): [0, 0, 1], ("push2", "pds-l1"): [1, 1, 0]}
    for (task, policy), succ in outcomes.items():
        rolls = [{"i": i, "success": s, "draw": int(task == "push2" and i == 0)} for i, s in enumerate(succ)]
        artifacts.write_json(evaluation.cell_path(args.results, task, "state", policy, "pushing", "hand", 0),
                     {"task": task, "obs": "state", "policy": policy, "scale": "pushing", "demos": 20,
                      "train_steps": pushing.STEPS["state"], "success_rate": sum(succ) / 3, "successes": sum(succ),
                      "rollouts": rolls})
    text = pushing.table(args)
    assert "| Goal-Cond. | 2/3 | 1/3 | 1/20 | 0/20 |" in text
    assert "| PDS-l1 | - | 2/3 | 13/20 | 8/20 |" in text
    assert "| *scripted expert (gives the goals; its runs)* | 3/3 | 3/4 | - | - |" in text
    assert "Time-I" not in text
    # a second record of one policy and task (another key: other data, seed or settings) is refused, not merged
    artifacts.write_json(evaluation.cell_path(args.results, "push1", "state", "goal", "pushing", "other", 0),
                         {"task": "push1", "obs": "state", "policy": "goal", "scale": "pushing", "demos": 20, "key": "other",
                          "train_steps": pushing.STEPS["state"], "successes": 0, "rollouts": [{"i": 0, "success": 0, "draw": 0}]})
    with pytest.raises(pushing.UserError, match="more than one record of a policy and task.*goal push1"):
        pushing.table(args)


def test_missing_demos_are_generated_by_default_and_collected_on_request(tmp_path, monkeypatch):
    made = []
    fake = lambda kind: lambda a, exist_ok=False: made.append((kind, a.task, a.n, a.valid_frac, a.out)) or a.out
    monkeypatch.setattr(mimicgen, "generate", fake("generated"))
    monkeypatch.setattr(pushing.data, "collect", fake("scripted"))
    class Made(Exception):
        pass

    monkeypatch.setattr(pushing.data, "open_dataset", lambda p: (_ for _ in ()).throw(Made()))
    args = pushing.resolve(pushing.Args(tasks="push1", demos=20, data=str(tmp_path)))
    for how in ("generated", "scripted"):
        with pytest.raises(Made):                                   # stops once the file would be read
            pushing.dataset(dataclasses.replace(args, demos_from=how), "push1", "state")
    assert made == [(how, "push1", 20, 0.0, str(tmp_path / "push1.hdf5")) for how in ("generated", "scripted")]
    with pytest.raises(pushing.UserError, match="unknown --demos-from"):
        pushing.resolve(dataclasses.replace(args, demos_from="human"))
