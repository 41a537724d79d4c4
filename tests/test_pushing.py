"""07_pushing_sim.py: a tiny study end to end (collect, label, train, trials, Table II), the
table's counts against the trial records, the cache, the Fig. 5 figure, and clear errors."""
import dataclasses
import importlib
import os
import pytest

P7 = importlib.import_module("07_pushing_sim")
E = importlib.import_module("06_eval")
T = importlib.import_module("05_train")
S = importlib.import_module("02_subgoals")


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("pushing")
    args = P7.Args(tasks="push1", policies="goal,pds-l1", demos=2, trials=2, steps=6, workers=2,
                   data=str(root / "data"), runs=str(root / "runs"), results=str(root / "results"))
    text = P7.main(args)
    return args, text


def test_tiny_study_writes_table_ii_from_its_trials(tiny):
    args, text = tiny
    recs = {r["policy"]: r for r in E.load_cells(args.results)}
    assert set(recs) == {"goal", "pds-l1"}
    for p, r in recs.items():
        assert r["train_steps"] == 6 and len(r["rollouts"]) == 2
        k = sum(o["success"] for o in r["rollouts"])                           # counted here, by hand
        row = next(l for l in text.splitlines() if l.startswith(f"| {P7.NAMES[p]} |"))
        ours, paper = [c.strip() for c in row.strip("|").split("|")[1:]]
        assert ours == f"{k}/2"
        assert paper == f"{P7.PAPER[p][0]}/20"
    k_expert = sum(o["expert_success"] for o in recs["goal"]["rollouts"])
    assert f"| *scripted expert (gives the goals)* | {k_expert}/2 | - |" in text
    with open(os.path.join(args.results, "table2_state.md")) as f:
        assert f.read() == text
    assert os.path.getsize(os.path.join(args.results, "table2_state.png")) > 0
    ck = T.load_checkpoint(os.path.join(args.runs, "push1", "state", "pds-l1", "checkpoint.pt"))
    assert ck["step"] == 6 and ck["args"]["dataset"].endswith("push1.hdf5")
    import h5py
    with h5py.File(ck["args"]["dataset"]) as f:                                # all demos train (no valid split)
        assert len(f["mask/train"]) == 2 and len(f["mask/valid"]) == 0


def test_rerun_does_nothing_and_the_table_command_reads_the_cache(tiny, monkeypatch):
    args, text = tiny
    boom = lambda *a, **k: pytest.fail("a cached study trained or ran trials again")
    monkeypatch.setattr(T, "train", boom)
    monkeypatch.setattr(E, "run_rollouts", boom)
    assert P7.main(args) == text
    assert P7.main(P7.Table(**vars(args))) == text


def test_trials_rerun_when_the_training_budget_changes(tiny, monkeypatch):
    args, _ = tiny
    calls = []
    monkeypatch.setattr(T, "train", lambda targs: calls.append(targs.steps) or "ckpt")
    monkeypatch.setattr(T, "load_checkpoint", lambda path: {"step": 7})
    monkeypatch.setattr(E, "run_rollouts", lambda ckpt, task, jobs, *a, **k: [
        {"i": i, "success": 1, "steps": 3, "expert_success": 1, "fluctuations": 0, "progress": []} for _, i in jobs])
    other = dataclasses.replace(P7.resolve(args), steps=7, results=args.results + "_other", policies="goal")
    rec = P7.trials(other, "push1", "state", "goal")
    assert calls == [7] and rec["successes"] == 2 and rec["train_steps"] == 7


def test_figure_shows_decoded_subgoals_beside_real_frames(tiny):
    args, _ = tiny
    data = P7.dataset(P7.resolve(args), "push1", "image")                     # 2 demos with frames
    short = S.Args(vip_steps=20)                                               # a short VIP embedder: fast
    S.label(data, short)
    path = P7.main(P7.Figure(**{**vars(args), "figure_policy": "pds-l1", "steps": 2, "subgoals": short}))
    import matplotlib.image
    im = matplotlib.image.imread(path)
    assert im.shape[0] > 500 and im.shape[1] > 500                             # 4 rows (dual) x 4 columns
    ck = T.load_checkpoint(os.path.join(args.runs, "push1", "image", "pds-l1", "checkpoint.pt"))
    assert ck["args"]["obs"] == "image" and ck["args"]["policy"] == "pds-l1"


def test_errors_say_what_to_do(tiny):
    args, _ = tiny
    with pytest.raises(P7.UserError, match="not a pushing task"):
        P7.resolve(dataclasses.replace(args, tasks="coffee"))
    with pytest.raises(P7.UserError, match="unknown subgoal definition"):
        P7.resolve(dataclasses.replace(args, policies="goal,visual-9"))
    with pytest.raises(P7.UserError, match="figure-policy"):
        P7.figure(P7.resolve(dataclasses.replace(args, figure_policy="goal")))
    with pytest.raises(Exception, match="holds 2 training demos"):
        P7.dataset(P7.resolve(dataclasses.replace(args, demos=3)), "push1", "state")
    empty = dataclasses.replace(args, results=args.results + "_none")
    with pytest.raises(Exception, match="run `python 07_pushing_sim.py"):
        P7.table(P7.resolve(empty))


def test_a_run_longer_than_asked_is_an_error_not_a_silent_mismatch(tiny):
    args, _ = tiny
    shorter = dataclasses.replace(P7.resolve(args), steps=3, results=args.results + "_short")
    with pytest.raises(T.TrainingError, match="holds a 6-step run"):
        P7.trials(shorter, "push1", "state", "goal")


def test_table_columns_from_hand_written_records(tmp_path):
    """Both tasks: each cell is k/n of its record, the paper columns are Table II's (Task 2
    included), a policy missing on one task shows '-', and the expert row counts its goals."""
    args = P7.Table(results=str(tmp_path))
    outcomes = {("push1", "goal"): [1, 0, 1], ("push2", "goal"): [0, 0, 1], ("push2", "pds-l1"): [1, 1, 0]}
    for (task, policy), succ in outcomes.items():
        rolls = [{"i": i, "success": s, "expert_success": int(task == "push1" or i > 0)} for i, s in enumerate(succ)]
        E.write_json(E.cell_path(args.results, task, "state", policy, 0, "pushing"),
                     {"task": task, "obs": "state", "policy": policy, "scale": "pushing", "demos": 20,
                      "train_steps": P7.STEPS["state"], "success_rate": sum(succ) / 3, "successes": sum(succ),
                      "rollouts": rolls})
    text = P7.table(args)
    assert "| Goal-Cond. | 2/3 | 1/3 | 1/20 | 0/20 |" in text
    assert "| PDS-l1 | - | 2/3 | 13/20 | 8/20 |" in text
    assert "| *scripted expert (gives the goals)* | 3/3 | 2/3 | - | - |" in text
    assert "Time-I" not in text
