"""A run is what its record says, whatever the path, signal or disk: nine ways a new user's command went
wrong (a respawning rollout pool, a checkpoint of another length, a retired stranger's file, silent goal
labels under language-I's name, damaged files, a full disk, a student copy inside the repository, SIGTERM,
and small path mistakes), each reproduced and held to its one-line outcome."""
import errno
import glob
import importlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import h5py
import pytest
import torch

from common import artifacts, cli
from conftest import ROOT
from test_subgoals import tiny_dataset

data = importlib.import_module("01_data")
subgoals = importlib.import_module("02_subgoals")
cvae = importlib.import_module("03_cvae")
training = importlib.import_module("05_train")
evaluation = importlib.import_module("06_eval")
sys.path.insert(0, os.path.join(ROOT, "assignments"))
make_student = importlib.import_module("make_student")
sys.path.remove(os.path.join(ROOT, "assignments"))


def command(*args, cwd=ROOT, timeout=300):
    p = subprocess.run([sys.executable, *args], cwd=cwd, capture_output=True, text=True, timeout=timeout,
                       env={**os.environ, "OMP_NUM_THREADS": "1", "MUJOCO_GL": "egl"})
    return p.returncode, p.stdout, p.stderr.strip().splitlines()


def own_copy(coffee_file, tmp_path):
    """The session's Coffee file, copied (its labels and runs are this test's own)."""
    os.makedirs(tmp_path / "data", exist_ok=True)
    return shutil.copy(coffee_file[0], tmp_path / "data" / "coffee.hdf5")


# ---------------------------------------------------------------------------- 1. a respawning pool
@pytest.mark.slow
def test_rollout_workers_use_the_commands_dataset_and_a_failed_start_fails_the_command(coffee_file, tmp_path):
    path = own_copy(coffee_file, tmp_path)
    run = str(tmp_path / "run")
    ckpt = training.train(training.at_scale("course", task="coffee", policy="time-1", dataset=path, run=run, steps=2))
    moved = shutil.move(path, tmp_path / "moved.hdf5")           # the path the checkpoint stores is gone
    t0 = time.time()
    with pytest.raises(evaluation.WorkerStartError, match=f"could not start: no dataset at {path}"):
        list(evaluation.run_rollouts(ckpt, "coffee", [(0, 0), (0, 1)], 2, 0.1, "probe", horizon=3))
    assert time.time() - t0 < 240                                   # failed, not respawned for ever
    agent = evaluation.Agent(ckpt, dataset=str(moved))              # the command's --dataset is the one read
    assert agent.args.dataset == str(moved)
    assert evaluation.ProgressMap(agent) is not None


# ---------------------------------------------------------------------------- 2. a checkpoint's length
def test_steps_are_part_of_a_runs_identity(coffee_file, tmp_path):
    a, b = (training.with_paths(training.at_scale("course", task="coffee", policy="goal", steps=s)) for s in (30, 10))
    assert a.run != b.run                                           # each length has its own folder
    default = training.with_paths(training.at_scale("course", task="coffee", policy="goal"))
    assert default.run == os.path.join("runs", "coffee", "state", "course", "goal")
    path = own_copy(coffee_file, tmp_path)
    run = str(tmp_path / "run")
    training.train(training.at_scale("course", task="coffee", policy="goal", dataset=path, run=run, steps=3))
    ckpt = os.path.join(run, "checkpoint.pt")
    before = open(ckpt, "rb").read()
    for steps, resume in ((2, False), (6, True), (6, False)):     # shorter, a longer resume, a longer fresh run
        with pytest.raises(training.TrainingError, match=r"is a 3-step run \(at step 3\), not --steps %d" % steps):
            training.train(training.at_scale("course", task="coffee", policy="goal", dataset=path, run=run,
                                             steps=steps, resume=resume))
    assert open(ckpt, "rb").read() == before                        # and the run is untouched


def test_a_longer_run_is_not_a_resumed_shorter_one():
    # why the resume is refused: beta's cyclical schedule (Eq. 11) is laid over the run's length T, so the
    # first 60 steps of a 120-step run are not a 60-step run's (were it defined per step, a resume could pass)
    cfg = training.Args().planner
    short, long = ([cvae.cyclical_beta(s, T, cfg.cycles, cfg.ratio, cfg.beta) for s in range(60)] for T in (60, 120))
    assert short != long and short[59] == long[29] == cfg.beta


# ---------------------------------------------------------------------------- 3. strangers' files stay
def test_overwrite_retires_only_what_the_project_built_beside_the_dataset(data, tmp_path):
    path = tiny_dataset(data, str(tmp_path / "t.hdf5"))
    ours = ["t.subgoals.hdf5", "t.vip.pt", "t.frames.hdf5", "t.features.hdf5", "t.timeline_demo_0.png"]
    theirs = ["t.v2.hdf5", "t.backup.hdf5", "t.notes.txt", "t.subgoals.hdf5.mine", "t.lock.txt"]
    for name in ours + theirs:
        (tmp_path / name).write_text(name)
    artifacts.write_once(path, lambda: tiny_dataset(data, path), overwrite=True)
    assert os.path.exists(path)
    for name in ours:
        assert not (tmp_path / name).exists() and glob.glob(str(tmp_path / name) + ".retired-*"), name
    for name in theirs:
        assert (tmp_path / name).read_text() == name, name
    assert len(glob.glob(str(tmp_path / "t.hdf5.retired-*"))) == 1


# ---------------------------------------------------------------------------- 4. what a definition needs
def test_a_definition_needing_what_the_dataset_lacks_is_refused(data, tmp_path):
    path = tiny_dataset(data, str(tmp_path / "t.hdf5"))
    with h5py.File(path, "a") as f:
        for g in f["data"].values():
            del g["datagen_info/subtask_term_signals"]
    for defs, cfg in ((["language-1"], subgoals.Args(embedder="state")),
                      (["time-2"], subgoals.Args(embedder="state", segments=0))):
        with pytest.raises(data.UserError, match="demo_0 .* has no datagen_info/subtask_term_signals"):
            subgoals.label(path, cfg, defs=defs)
    subgoals.label(path, subgoals.Args(embedder="state"), defs=["goal", "time-1"])     # these need none
    with h5py.File(subgoals.sidecar_path(path)) as f:
        assert "idx/language-1" not in f and "idx/goal" in f           # never goal's labels under language-I's name
    with pytest.raises(data.UserError, match="has no datagen_info/subtask_term_signals"):
        subgoals.label(path, subgoals.Args(embedder="state"), defs=["language-1"])
    # visual definitions render frames from states: one state per action, or a refusal
    short = tiny_dataset(data, str(tmp_path / "s.hdf5"))
    with h5py.File(short, "a") as f:
        states = f["data/demo_1/states"][:-5]
        del f["data/demo_1/states"]
        f["data/demo_1/states"] = states
    with pytest.raises(data.UserError, match=r"demo_1 \(55 states, 60 actions\) has not one state per action"):
        subgoals.label(short, subgoals.Args(embedder="vip"), defs=["visual-1"])


# ---------------------------------------------------------------------------- 5. damaged files
@pytest.mark.parametrize("at", [0.1, 0.4, 0.6])
def test_a_damaged_dataset_is_one_line_naming_it(data, tmp_path, at):
    path = tiny_dataset(data, str(tmp_path / "t.hdf5"))
    size = os.path.getsize(path)
    with open(path, "r+b") as f:                                      # a fifth of the file zeroed
        f.seek(int(size * at))
        f.write(b"\0" * (size // 5))
    with pytest.raises(data.UserError, match=f"{path} is damaged: HDF5 could not read it .* or pass another --dataset"):
        data.load_demos(path, ["robot0_eef_pos", "object"], "all")


RECORD = {"task": "coffee", "obs": "state", "policy": "goal", "scale": "course", "seed": 0, "key": "k", "outcome": {},
          "success_rate": 1.0, "rollouts": [{"success": 1, "steps": 9, "draw": 0, "fluctuations": 0}]}


@pytest.mark.parametrize("text", [json.dumps({**RECORD, "rollouts": {}}), json.dumps({**RECORD, "rollouts": []}),
                                  json.dumps({k: v for k, v in RECORD.items() if k != "rollouts"}),
                                  json.dumps({k: v for k, v in RECORD.items() if k != "policy"}),
                                  json.dumps({**RECORD, "rollouts": [{"steps": 3}]}), json.dumps({**RECORD, "outcome": 3}),
                                  "[1, 2]"])
def test_a_hollow_record_is_named_and_moved_aside(tmp_path, text):
    cells = tmp_path / "res" / "cells"
    cells.mkdir(parents=True)
    bad = cells / "coffee__state__goal__course__abc__seed0.json"
    bad.write_text(text)
    with pytest.raises(data.UserError, match=f"{bad} is not a readable result record"):
        evaluation.load_cells(str(tmp_path / "res"))
    assert not bad.exists() and glob.glob(str(bad) + ".corrupt-*")
    assert evaluation.load_cells(str(tmp_path / "res")) == []
    bad.write_text(text)                                              # and the table command says it in one line
    rc, _, err = command("-m", "paper.table1", "--results", str(tmp_path / "res"))
    assert rc == 2 and len(err) == 1 and "is not a readable result record" in err[0], err


# ---------------------------------------------------------------------------- 6. a full disk
@pytest.mark.slow
@pytest.mark.parametrize("how", ["checked", "hdf5"])
def test_a_full_disk_keeps_the_finished_attempts_and_the_rerun_resumes(tmp_path, monkeypatch, how):
    """checked: the writer sees too little room before an episode (HDF5 meeting a full disk mid-file
    segfaults on closing: a 400 KiB tmpfs did that, rc 139); hdf5: h5py's own error, should one come."""
    out = str(tmp_path / "t.hdf5")
    usage = shutil.disk_usage
    if how == "checked":
        monkeypatch.setattr(artifacts.shutil, "disk_usage", lambda p: usage(p)._replace(free=300 << 10))
    else:
        def full(path, episodes, *a, **k):
            list(episodes)                                            # every attempt finished, then the disk fills
            raise RuntimeError("Can't write data (file write failed: time = Sun Dec 20, filename = 'x', "
                               "file descriptor = 5, errno = 28, error message = 'No space left on device')")
        monkeypatch.setattr(data, "write_dataset", full)
    args = data.Args(task="threading", n=1, out=out)
    with pytest.raises(data.UserError, match=rf"no space left writing {out}; (\d+) finished attempts are kept in "
                                             rf"the journal {out}.attempts; free space and rerun") as e:
        data.collect(args)
    kept = sorted(glob.glob(out + ".attempts/*.pkl"))
    assert kept and f"; {len(kept)} finished attempts" in str(e.value)
    assert not os.path.exists(out) and not glob.glob(str(tmp_path / "*.partial")) and not glob.glob(out + ".attempts/*.partial")
    monkeypatch.undo()
    seen = []
    monkeypatch.setattr(data, "run_episode", lambda *a: seen.append(a))   # would run an episode
    data.collect(args)                                                # all from the journal
    assert seen == [] and os.path.exists(out) and not os.path.exists(out + ".attempts")


def test_each_hdf5_writer_checks_its_room_first(data, tmp_path, monkeypatch):
    path = tiny_dataset(data, str(tmp_path / "t.hdf5"))
    usage = shutil.disk_usage
    monkeypatch.setattr(artifacts.shutil, "disk_usage", lambda p: usage(p)._replace(free=artifacts.HEADROOM))
    with pytest.raises(OSError, match="No space left on device") as e:
        subgoals.label(path, subgoals.Args(embedder="state"))
    assert e.value.errno == errno.ENOSPC and not os.path.exists(subgoals.sidecar_path(path))
    assert cli.os_error(e.value).endswith("free space and rerun (finished work is kept and resumed).")


def test_an_os_error_a_user_can_fix_is_one_line():
    long = "x" * 300
    line = cli.os_error(OSError(errno.ENAMETOOLONG, "File name too long", f"runs/{long}"))
    assert line.startswith("File name too long (runs/xxx") and "pass a shorter --run" in line
    assert "free space" in cli.os_error(RuntimeError("file write failed: errno = 28, error message = 'No space'"))
    assert cli.os_error(OSError(errno.EIO, "Input/output error")) is None            # a real fault: traceback
    assert not any("delete" in a or "remove" in a for a in cli.OS_ADVICE.values())


# ---------------------------------------------------------------------------- 7. the student copy
def test_the_student_copy_is_refused_inside_the_repository(tmp_path):
    for out in (os.path.join(ROOT, "probe_student_copy"), os.path.join(ROOT, "assignments", "copy")):
        with pytest.raises(make_student.UserError, match="is inside the repository"):
            make_student.build(out)
        assert not os.path.exists(out)
    link = tmp_path / "link"
    link.symlink_to(ROOT)
    with pytest.raises(make_student.UserError, match="is inside the repository"):
        make_student.build(str(link / "copy"))


# ---------------------------------------------------------------------------- 8. SIGTERM
@pytest.mark.slow
def test_sigterm_finishes_the_step_writes_the_checkpoint_and_exits_2(coffee_file, tmp_path):
    path = own_copy(coffee_file, tmp_path)
    run = tmp_path / "run"
    p = subprocess.Popen([sys.executable, "05_train.py", "--task", "coffee", "--policy", "goal", "--dataset", path,
                          "--run", str(run), "--steps", "100000", "--ckpt-every", "100000", "--log-every", "2",
                          "--threads", "1"], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         env={**os.environ, "OMP_NUM_THREADS": "1"})
    deadline = time.time() + 240
    while not (run / "losses.csv").exists() and p.poll() is None and time.time() < deadline:
        time.sleep(0.5)                                               # inside the training loop
    p.send_signal(signal.SIGTERM)
    out, err = p.communicate(timeout=120)
    assert p.returncode == 2, err[-2000:]
    last = err.strip().splitlines()[-1]
    assert last.startswith("error: interrupted (SIGTERM): checkpoint") and "continue with --resume" in last
    step = torch.load(run / "checkpoint.pt", weights_only=True)["step"]
    assert 0 < step < 100000 and f"at step {step};" in last


# ---------------------------------------------------------------------------- 9. small path mistakes
@pytest.mark.slow
def test_path_mistakes_are_one_line_without_advice_to_delete(coffee_file, tmp_path):
    path = own_copy(coffee_file, tmp_path)
    (tmp_path / "folder.hdf5").mkdir()
    (tmp_path / "afile").write_text("not a folder")
    common = ["--task", "coffee", "--policy", "goal", "--steps", "2", "--threads", "1"]
    cases = [(["05_train.py", *common, "--dataset", path, "--run", str(tmp_path / ("r" * 300))], "File name too long"),
             (["05_train.py", *common, "--dataset", str(tmp_path / "folder.hdf5")], "is a folder, not a dataset file"),
             (["05_train.py", *common, "--dataset", path, "--run", str(tmp_path / "afile" / "run")], "Not a directory"),
             (["-m", "paper.table1", "--results", str(tmp_path / "afile")], "is a file; pass the results folder"),
             (["-m", "paper.table1", "--results", str(tmp_path / "res"), "--readme", str(tmp_path)], "is not a file"),
             (["06_eval.py", *common, "--dataset", path, "--run", str(tmp_path / "run"), "--seeds", "1",
               "--rollouts", "1", "--results", str(tmp_path / "afile")], "is a file; pass the results folder"),
             (["06_eval.py", "sweep", "--tasks", "coffee", "--results", str(tmp_path / "afile")], "is a file")]
    os.makedirs(tmp_path / "res" / "cells")
    artifacts.write_json(str(tmp_path / "res" / "cells" / "coffee__state__goal__course__k__seed0.json"), RECORD)
    for args, says in cases:
        rc, _, err = command(*args)
        assert rc == 2 and len(err) == 1 and says in err[0], (args, err[-5:])
        assert "delete" not in err[0], err[0]
    assert (tmp_path / "folder.hdf5").is_dir() and (tmp_path / "afile").read_text() == "not a folder"
