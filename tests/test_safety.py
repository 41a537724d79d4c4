"""Nothing lost, nothing silently wrong: two writers of one file, an existing dataset, record
keys, checkpoints that do not match the request, numbers checked at the boundary, and
corrupted files moved aside and named."""
import glob
import importlib
import os
import select
import subprocess
import sys
import time
import types

import h5py
import numpy as np
import pytest
import torch

from common import artifacts, cli
from conftest import ROOT
from test_subgoals import tiny_dataset

data = importlib.import_module("01_data")
subgoals = importlib.import_module("02_subgoals")
training = importlib.import_module("05_train")
evaluation = importlib.import_module("06_eval")


def start(*args):
    return subprocess.Popen([sys.executable, *args], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env={**os.environ, "OMP_NUM_THREADS": "1", "MUJOCO_GL": "egl"})


def race(target, *commands):
    """Start the commands while this process holds the target's lock, so that they are all
    waiting when it is released: then they really run at the same time."""
    with artifacts.locked(target):
        procs = [start(*c) for c in commands]
        seen, deadline = ["" for _ in procs], time.time() + 120
        while time.time() < deadline and not all("waiting for" in e for e in seen):   # each is at the lock,
            for k, p in enumerate(procs):                                             # however slow its imports
                if "waiting for" not in seen[k] and select.select([p.stderr], [], [], 0.1)[0]:
                    seen[k] += p.stderr.readline()
    results = []
    for k, p in enumerate(procs):
        out, err = p.communicate(timeout=300)
        results.append((p.returncode, out, seen[k] + err))
    return results


@pytest.mark.slow
def test_two_labellers_at_once_leave_one_good_sidecar(tmp_path):
    path = tiny_dataset(data, str(tmp_path / "toy.hdf5"))
    cmd = ["02_subgoals.py", "label", path, "--embedder", "state"]
    (rc1, out1, err1), (rc2, out2, err2) = race(subgoals.sidecar_path(path), cmd, cmd)
    assert rc1 == rc2 == 0, err1 + err2
    assert "waiting for" in err1 + err2 and "up to date" in out1 + out2      # the second found it done
    demos = data.load_demos(path, ["robot0_eef_pos", "object"], "all")
    want, _ = subgoals.label_all(demos, path, subgoals.Args(embedder="state"))
    got = subgoals.load_labels(path, subgoals.SINGLE)
    for n in demos:
        for j, c in enumerate(subgoals.SINGLE):
            np.testing.assert_array_equal(got[n][:, j], want[c][n])
        assert got[n][:, 1].any()                                            # not the all-zero file of old


@pytest.mark.slow
def test_two_collects_of_one_file_one_writes_the_other_refuses(tmp_path):
    out = str(tmp_path / "t.hdf5")
    cmd = ["01_data.py", "collect", "--task", "threading", "--n", "1", "--out", out]
    results = race(out, cmd, cmd)
    assert sorted(rc for rc, _, _ in results) == [0, 2]
    (_, _, err), = [r for r in results if r[0] == 2]
    assert err.strip().splitlines()[-1].startswith(f"error: {out} exists; pass --overwrite")
    with data.open_dataset(out) as f:                                        # the written file is whole
        assert len(data.masks(f)["train"]) + len(data.masks(f)["valid"]) == 1


def test_collect_refuses_an_existing_file_and_overwrite_retires_what_was_built_on_it(tmp_path, monkeypatch):
    path = tiny_dataset(data, str(tmp_path / "toy.hdf5"))
    subgoals.label(path, subgoals.Args(embedder="state"))
    old = artifacts.fingerprint(path)
    with pytest.raises(data.UserError, match="exists; pass --overwrite"):
        data.collect(data.Args(task="threading", n=1, out=path))
    assert artifacts.fingerprint(path) == old and os.path.exists(subgoals.sidecar_path(path))   # untouched
    real = types.SimpleNamespace(write_dataset=data.write_dataset)
    monkeypatch.setattr(data, "write_dataset", lambda p, eps, *a: tiny_dataset(real, p, n=3))   # a quick "collect"
    data.collect(data.Args(task="threading", n=1, out=path, overwrite=True))
    retired = sorted(os.path.basename(p).split(".retired-")[0] for p in glob.glob(str(tmp_path / "*.retired-*")))
    assert retired == ["toy.hdf5", "toy.subgoals.hdf5"]                      # moved aside, not deleted
    assert not os.path.exists(subgoals.sidecar_path(path)) and artifacts.fingerprint(path) != old


def test_labels_of_another_dataset_version_are_refused(tmp_path):
    path = tiny_dataset(data, str(tmp_path / "toy.hdf5"))
    subgoals.label(path, subgoals.Args(embedder="state"))
    with h5py.File(path, "a") as f:                                          # same size class, new content
        f["data/demo_0/actions"][0, 0] = 0.123
    with pytest.raises(data.UserError, match="labelled from another version of"):
        subgoals.load_labels(path, ["time-1"])
    subgoals.label(path, subgoals.Args(embedder="state"))                    # relabels: fresh again
    assert subgoals.load_labels(path, ["time-1"])["demo_0"].shape == (60, 1)


@pytest.mark.slow
def test_a_checkpoint_must_match_the_request(coffee_file, tmp_path, capsys):
    path, _ = coffee_file
    run = str(tmp_path / "run")
    args = training.at_scale("course", policy="pds-l1", dataset=path, run=run, steps=2, log_every=1)
    ckpt = training.train(args)
    # another policy's checkpoint in this folder is not evaluated under this name
    with pytest.raises(training.TrainingError, match=r"is another run: policy 'pds-l1' \(asked 'goal'\)"):
        training.train(training.at_scale("course", policy="goal", dataset=path, run=run, steps=2))
    with pytest.raises(training.TrainingError, match=r"scale 'course' \(asked 'paper'\)"):
        training.train(training.at_scale("paper", policy="pds-l1", dataset=path, run=run, steps=2))
    with pytest.raises(training.TrainingError, match=r"planner.modes 10 \(asked 5\)"):
        training.train(training.at_scale("course", policy="pds-l1", dataset=path, run=run, steps=2,
                                         planner={"modes": 5}))
    # each configuration has its own default folder
    a = training.with_paths(training.at_scale("course", policy="pds-l1"))
    b = training.with_paths(training.at_scale("course", policy="pds-l1", planner={"modes": 5}))
    c = training.with_paths(training.at_scale("paper", policy="pds-l1"))
    assert a.run == os.path.join("runs", "coffee", "state", "course", "pds-l1")
    assert b.run.startswith(a.run + "-") and c.run == os.path.join("runs", "coffee", "state", "paper", "pds-l1")
    assert c.dataset == os.path.join("data", "coffee_paper.hdf5") != a.dataset
    # a checkpoint trained on another version of the dataset is stale: moved aside, trained anew
    copy = str(tmp_path / "coffee.hdf5")
    with open(path, "rb") as src, open(copy, "wb") as dst:
        dst.write(src.read())
    other = training.at_scale("course", policy="pds-l1", dataset=copy, run=run, steps=2, log_every=1)
    with h5py.File(copy, "a") as f:
        f["data/demo_0/actions"][0, 0] = 0.5
    capsys.readouterr()
    training.train(other)
    assert "was trained on another version of" in capsys.readouterr().out
    assert glob.glob(os.path.join(run, "checkpoint.pt.stale-*"))
    assert torch.load(ckpt, weights_only=True)["dataset_fingerprint"] == artifacts.fingerprint(copy)


def test_numbers_are_checked_at_the_boundary(monkeypatch):
    with pytest.raises(data.UserError, match=r"--rollouts must be at least 1 \(got -1\)"):
        cli.check_numbers(evaluation.at_scale("course", rollouts=-1))
    with pytest.raises(data.UserError, match=r"--planner.hidden must be at least 1 \(got \(0, 8\)\)"):
        cli.check_numbers(training.at_scale("course", planner={"hidden": (0, 8)}))
    with pytest.raises(data.UserError, match=r"--policy-net.seq-len must be at least 1"):
        cli.check_numbers(training.at_scale("course", policy_net={"seq_len": 0}))
    with pytest.raises(data.UserError, match=r"--n must be at least 1"):             # 02's own, unprefixed flag
        cli.check_numbers(subgoals.Label(dataset="x", subgoals=subgoals.Args(n=0)))
    with pytest.raises(data.UserError, match=r"--lr must be above 0"):
        cli.check_numbers(training.at_scale("course", lr=0.0))
    cli.check_numbers(evaluation.at_scale("course"))                                  # the defaults pass
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(data.UserError, match="no CUDA device; use --device cpu"):
        cli.check_device(training.at_scale("course", device="cuda"))


@pytest.mark.slow
def test_bad_numbers_and_cuda_on_the_command_line_exit_2_with_one_line():
    cases = [(["06_eval.py", "--rollouts", "-1"], "--rollouts must be at least 1 (got -1)"),
             (["06_eval.py", "--seeds", "0"], "--seeds must be at least 1 (got 0)"),
             (["01_data.py", "collect", "--n", "0"], "--n must be at least 1 (got 0)")]
    if not torch.cuda.is_available():
        cases.append((["05_train.py", "--device", "cuda"], "no CUDA device"))
    for args, says in cases:
        p = start(*args)
        rc, (_, err) = p.wait(timeout=120), p.communicate()
        lines = err.strip().splitlines()
        assert rc == 2 and len(lines) == 1 and says in lines[0], (args, err)


def test_corrupted_files_are_named_moved_aside_and_redone(tmp_path):
    # a result record
    cells = tmp_path / "res" / "cells"
    cells.mkdir(parents=True)
    bad = cells / "coffee__state__goal__course__abc__seed0.json"
    bad.write_text('{"task": "coffee", "rollo')                                # a truncated write
    with pytest.raises(data.UserError, match=f"{bad} is not a readable result record .*moved aside"):
        evaluation.load_cells(str(tmp_path / "res"))
    assert not bad.exists() and glob.glob(str(bad) + ".corrupt-*")
    assert evaluation.load_cells(str(tmp_path / "res")) == []                  # the rerun goes on
    # a subgoal sidecar: named, moved aside, and the next label makes it again
    path = tiny_dataset(data, str(tmp_path / "toy.hdf5"))
    side = subgoals.sidecar_path(path)
    with open(side, "wb") as f:
        f.write(b"not hdf5")
    with pytest.raises(data.UserError, match=f"{side} is not a readable subgoal sidecar"):
        subgoals.label(path, subgoals.Args(embedder="state"))
    assert glob.glob(side + ".corrupt-*")
    subgoals.label(path, subgoals.Args(embedder="state"))
    assert subgoals.load_labels(path, ["goal"])["demo_0"][0, 0] == 59
    # a checkpoint
    ckpt = tmp_path / "run" / "checkpoint.pt"
    ckpt.parent.mkdir()
    ckpt.write_bytes(b"truncated")
    with pytest.raises(data.UserError, match=f"{ckpt} is not a readable checkpoint .*rerun to rebuild it"):
        training.load_checkpoint(str(ckpt))
    assert not ckpt.exists() and glob.glob(str(ckpt) + ".corrupt-*")
