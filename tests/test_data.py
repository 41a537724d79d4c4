"""01_data.py: layout round trip, real-MimicGen layout, batches, stats, replay, errors."""
import json
import os
import subprocess
import sys

import h5py
import numpy as np
import pytest

from conftest import ROOT


def fake_episode(rng, T, success=True):
    return {
        "obs": {"object": rng.normal(size=(T, 5)), "robot0_eef_pos": rng.normal(size=(T, 3)),
                "agentview_image": rng.integers(0, 255, (T, 8, 8, 3), dtype=np.uint8)},
        "actions": rng.uniform(-1, 1, (T, 7)).astype(np.float32),
        "states": rng.normal(size=(T, 11)),
        "rewards": np.eye(1, T, T - 1)[0] * success,
        "dones": np.eye(1, T, T - 1, dtype=np.int64)[0],
        "signals": {"grasp": (np.arange(T) > T // 2).astype(np.int64)},
        "model_file": "<mujoco/>", "success": success, "seed": [0, 0],
    }


def test_layout_round_trip(data, tmp_path):
    rng = np.random.default_rng(0)
    eps = [fake_episode(rng, T, s) for T, s in ((12, True), (7, True), (9, False), (15, True))]
    path = str(tmp_path / "x.hdf5")
    data.write_dataset(path, iter(eps), {"env_name": "Coffee_D0", "type": 1, "env_kwargs": {}}, valid_frac=0.34)
    with h5py.File(path, "r") as f:
        assert f["data"].attrs["total"] == 12 + 7 + 9 + 15
        assert json.loads(f["data"].attrs["env_args"])["env_name"] == "Coffee_D0"
        assert f["data/demo_1"].attrs["num_samples"] == 7
        assert f["data/demo_1"].attrs["model_file"] == "<mujoco/>"
        assert f["data/demo_0/datagen_info/subtask_term_signals/grasp"].shape == (12,)
        m = data.masks(f)
    assert sorted(m["train"] + m["valid"]) == ["demo_0", "demo_1", "demo_3"]  # failure not trained on
    assert len(m["valid"]) == 1 and m["failed"] == ["demo_2"]
    for i, ep in enumerate(eps):
        with h5py.File(path, "r") as f:
            d = data.load_demo(f, f"demo_{i}")
        for k, v in ep["obs"].items():
            np.testing.assert_array_equal(d["obs"][k], v)
        np.testing.assert_array_equal(d["actions"], ep["actions"])
        np.testing.assert_array_equal(d["states"], ep["states"])
        np.testing.assert_array_equal(d["signals"]["grasp"], ep["signals"]["grasp"])
        assert d["success"] == int(ep["success"])
    assert not os.path.exists(path + ".partial")


def test_the_same_frames_make_the_same_file(data, tmp_path):
    """Writing the same episodes again gives the same file, byte for byte (the store keys on content, but a
    byte-identical file is what bench/default_data.py compares). Frames like a camera's (smooth, with a little
    noise) are what h5py's LZF filter wrote differently."""
    from common import artifacts
    rng = np.random.default_rng(0)
    T, ramp = 20, np.add.outer(np.arange(84), np.arange(84))[None, :, :, None]           # (1, 84, 84, 1)
    frames = ((ramp + rng.integers(0, 4, (T, 84, 84, 3))) % 256).astype(np.uint8)        # (T, 84, 84, 3)
    ep = {**fake_episode(rng, T), "obs": {"object": rng.normal(size=(T, 5)), "agentview_image": frames}}
    prints = set()
    for i in range(6):
        path = str(tmp_path / f"x{i}.hdf5")
        data.write_dataset(path, [ep], {"env_name": "Coffee_D0", "type": 1, "env_kwargs": {}}, valid_frac=0.0)
        prints.add(artifacts.fingerprint(path))
        with h5py.File(path, "r") as f:
            assert f["data/demo_0/obs/agentview_image"].compression == "gzip"
            np.testing.assert_array_equal(f["data/demo_0/obs/agentview_image"][()], frames)
    assert len(prints) == 1, prints


def rewrite(src, dst, change=None):
    """Copy an HDF5 file object by object the way another writer might: reversed creation order, its own
    chunks and compression, text as variable-length strings, another MJCF path; `change(name, array)` may
    alter an array on the way."""
    with h5py.File(src, "r") as f, h5py.File(dst, "w") as g:
        names = []
        f.visit(names.append)
        for name in reversed(names):
            obj = f[name]
            if isinstance(obj, h5py.Group):
                g.require_group(name)
            else:
                a = obj[()]
                a = change(name, a) if change else a
                if a.dtype.kind == "S":
                    g.create_dataset(name, data=[x.decode() for x in a], dtype=h5py.string_dtype())
                elif a.ndim:
                    g.create_dataset(name, data=a, chunks=(1,) + a.shape[1:], compression="lzf", shuffle=True)
                else:
                    g.create_dataset(name, data=a)
        for name in [""] + names:
            for k, v in (f[name] if name else f).attrs.items():
                (g[name] if name else g).attrs[k] = "<mujoco meshdir='/elsewhere'/>" if k == "model_file" else v


def test_the_fingerprint_is_the_content_not_the_bytes(data, tmp_path):
    """A file remade with the same episodes by another writer or HDF5 layout keeps its fingerprint (so the
    records keyed on it stay found); one changed action, or the same values in another dtype, change it."""
    from common import artifacts
    rng = np.random.default_rng(1)
    path, same, other, wider = (str(tmp_path / f"{n}.hdf5") for n in ("a", "same", "other", "wider"))
    data.write_dataset(path, [fake_episode(rng, T) for T in (9, 13, 6)], {"env_name": "Coffee_D0", "type": 1,
                                                                          "env_kwargs": {}}, valid_frac=0.34)
    rewrite(path, same)
    with open(path, "rb") as a, open(same, "rb") as b:
        assert a.read() != b.read()                                         # other bytes ...
    with h5py.File(same, "r") as f:
        assert f["data/demo_0/actions"].chunks == (1, 7) and f["mask/train"].dtype.kind == "O"
    assert artifacts.fingerprint(same) == artifacts.fingerprint(path)      # ... the same content

    def nudge(name, a):                                                     # one action of one demo
        if name == "data/demo_1/actions":
            a = a.copy()
            a[4, 2] += 1e-3
        return a
    rewrite(path, other, nudge)
    assert artifacts.fingerprint(other) != artifacts.fingerprint(path)
    rewrite(path, wider, lambda n, a: a.astype(np.float64) if n.endswith("actions") else a)
    assert artifacts.fingerprint(wider) != artifacts.fingerprint(path)     # float32 -> float64: other inputs


def test_rekey_moves_byte_keyed_records_to_content_keys_once(data, tmp_path):
    """common/rekey.py: a record keyed on a present file's byte hash gets its content hash, a key recomputed
    from the outcome (cli.digest, as records.record_key makes it) and the file name that follows; one on a
    file that is gone keeps its key; lengths.json's names follow; a second run changes nothing."""
    from common import artifacts, cli, rekey
    root, results = tmp_path / "data", tmp_path / "results"
    os.makedirs(root)
    path = str(root / "x.hdf5")
    data.write_dataset(path, [fake_episode(np.random.default_rng(2), 8)], {"env_name": "Coffee_D0", "type": 1,
                                                                           "env_kwargs": {}}, valid_frac=0.0)
    old, new = artifacts.bytes_hash(path), artifacts.content_hash(path)
    assert old != new and artifacts.fingerprint(path) == new
    made = {}
    for fp, name in ((old, "here"), ("0123456789abcdef", "gone")):
        outcome = {"task": "coffee", "policy": "goal", "steps": 5, "dataset_fingerprint": fp}
        key = cli.digest(outcome)
        made[name] = str(results / "cells" / f"coffee__state__goal__course__{key}__seed0.json")
        artifacts.write_json(made[name], {"task": "coffee", "obs": "state", "policy": "goal", "scale": "course",
                                          "key": key, "outcome": outcome, "rollouts": [{"success": 1}]})
    artifacts.write_json(str(results / "diagnosis" / "lengths.json"),
                         {f"{path}@{old[:6]}": {"fingerprint": old, "source_fingerprint": "f" * 16, "demos": 1}})
    moved, left = rekey.main(rekey.Args(data=str(root), results=str(results)))
    assert moved == 1 and list(left) == ["0123456789abcdef"] and os.path.exists(made["gone"])
    assert not os.path.exists(made["here"])
    want = {"task": "coffee", "policy": "goal", "steps": 5, "dataset_fingerprint": new}
    (got,) = [p for p in os.listdir(results / "cells") if p != os.path.basename(made["gone"])]
    assert got == f"coffee__state__goal__course__{cli.digest(want)}__seed0.json"
    rec = artifacts.read_json(str(results / "cells" / got))
    assert rec["outcome"] == want and rec["key"] == cli.digest(want) and rec["dataset_bytes"] == old
    lengths = artifacts.read_json(str(results / "diagnosis" / "lengths.json"))
    assert lengths == {f"{path}@{new[:6]}": {"fingerprint": new, "bytes_fingerprint": old,
                                             "source_fingerprint": "f" * 16, "demos": 1}}
    assert rekey.main(rekey.Args(data=str(root), results=str(results)))[0] == 0     # once


def test_interrupted_write_leaves_nothing(data, tmp_path):
    path = str(tmp_path / "x.hdf5")
    with open(path, "w") as f:
        f.write("old")

    def dying():
        yield fake_episode(np.random.default_rng(0), 5)
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        data.write_dataset(path, dying(), {"env_name": "x"})
    assert open(path).read() == "old"            # the earlier file is untouched
    assert not os.path.exists(path + ".partial")  # and no half-written file is left


def make_mimicgen_core_file(path, lengths=(6, 4, 5)):
    """A file as MimicGen's core datasets are: no next_obs, rewards, dones or mask."""
    rng = np.random.default_rng(1)
    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        data.attrs["env_args"] = json.dumps({"env_name": "Coffee_D0", "type": 1, "env_kwargs": {}})
        data.attrs["total"] = sum(lengths)
        for i, T in enumerate(lengths):
            g = data.create_group(f"demo_{i}")
            g.attrs["num_samples"] = T
            g.attrs["model_file"] = "<mujoco/>"
            g["actions"] = rng.uniform(-1, 1, (T, 7))
            g["states"] = rng.normal(size=(T, 9))
            for k, dim in (("object", 57), ("robot0_eef_pos", 3), ("robot0_eef_quat", 4), ("robot0_gripper_qpos", 2)):
                g[f"obs/{k}"] = rng.normal(size=(T, dim))
            g["datagen_info/subtask_term_signals/grasp"] = (np.arange(T) >= 2).astype(np.int64)
    return lengths


def test_real_mimicgen_core_layout_loads(data, tmp_path):
    path = str(tmp_path / "core.hdf5")
    lengths = make_mimicgen_core_file(path)
    demos = data.load_demos(path, data.LOW_DIM_KEYS, split="all")
    assert list(demos) == ["demo_0", "demo_1", "demo_2"]
    for (name, d), T in zip(demos.items(), lengths):
        assert d["rewards"].tolist() == [0.0] * (T - 1) + [1.0]  # derived sparse reward
        assert d["dones"].tolist() == [0] * (T - 1) + [1]
        assert d["signals"]["grasp"][2] == 1
    with data.open_dataset(path) as f:
        m = data.masks(f)
    assert m == {"train": ["demo_0", "demo_1"], "valid": ["demo_2"]}
    seq = data.SequenceDataset(data.load_demos(path, data.LOW_DIM_KEYS, "train"), data.LOW_DIM_KEYS, 10)
    assert len(seq) == 6 + 4 and seq.batch([0, 9])["object"].shape == (2, 10, 57)


def test_sequence_windows_pad_like_robomimic(data):
    """Each step starts a window; steps past the end repeat the last frame (pad_mask 0)."""
    rng = np.random.default_rng(2)
    demos = {f"demo_{i}": {"obs": {"x": rng.normal(size=(T, 2))}, "actions": rng.normal(size=(T, 7))}
             for i, T in enumerate((3, 12))}
    seq = data.SequenceDataset(demos, ["x"], seq_len=10)
    assert len(seq) == 15
    for i in range(len(seq)):
        d, t = (("demo_0", i) if i < 3 else ("demo_1", i - 3))
        x = demos[d]["obs"]["x"]
        want = np.stack([x[min(t + j, len(x) - 1)] for j in range(10)])   # independent loop
        mask = np.array([t + j < len(x) for j in range(10)])
        item = seq[i]
        np.testing.assert_array_equal(item["x"], want)
        np.testing.assert_array_equal(item["pad_mask"], mask)


def test_normalization_stats(data):
    x = np.array([[0.0, 5.0], [2.0, 5.0], [4.0, 5.0]])
    st = data.normalization_stats({"d": {"obs": {"k": x}, "actions": np.zeros((3, 7))}}, ["k"], std_floor=0.1)
    np.testing.assert_allclose(st["k"]["mean"], [2.0, 5.0])
    np.testing.assert_allclose(st["k"]["std"], [np.sqrt(8 / 3), 0.1])  # constant dim floored


@pytest.mark.slow
def test_replay_reproduces_stored_observations(data, coffee_file):
    path, _ = coffee_file
    with data.open_dataset(path) as f:
        env = data.env_from_file(f)
        for name in ("demo_0", "demo_1"):
            d = data.load_demo(f, name)
            data.reset_to(env, d["states"][0], d["model_file"])
            for t in range(0, len(d["actions"]), 9):
                o = data.reset_to(env, d["states"][t])
                for k in data.LOW_DIM_KEYS:
                    np.testing.assert_allclose(o[k], d["obs"][k][t], atol=1e-6, rtol=0, err_msg=f"{name} {k} t={t}")


@pytest.mark.slow
def test_signals_describe_the_stored_state(data, coffee_file):
    """MimicGen records datagen_info before env.step: subtask_term_signals[t] is the plan's
    predicates on s_t, the state stored at t. Checked by replay: reset to states[t], evaluate."""
    path, eps = coffee_file
    import tasks
    env = tasks.make("coffee")
    env.reset()
    fired = 0
    for ep in eps:
        data.reset_to(env, ep["states"][0], ep["model_file"])
        for t in list(range(0, len(ep["actions"]), 5)) + [len(ep["actions"]) - 1]:
            data.reset_to(env, ep["states"][t])
            got = env.plan_signals()
            assert got == {k: int(v[t]) for k, v in ep["signals"].items()}, t
            fired += sum(got.values())
        first = {k: int(np.argmax(v)) for k, v in ep["signals"].items() if v.any()}
        for k, t in first.items():     # the frame before a step's first firing does not satisfy it
            data.reset_to(env, ep["states"][t - 1])
            assert env.plan_signals()[k] == 0
    assert fired > 0


@pytest.mark.slow
def test_coffee_object_vector_layout(data, coffee_file):
    """57 values as MimicGen's Coffee; the relative position is the eef-frame position."""
    from robosuite.utils.transform_utils import quat2mat
    _, eps = coffee_file
    obs = eps[0]["obs"]
    assert obs["object"].shape[1] == 57
    t = 30
    pod_pos, pod_rel = obs["object"][t, 0:3], obs["object"][t, 7:10]
    R = quat2mat(obs["robot0_eef_quat"][t])
    np.testing.assert_allclose(R.T @ (pod_pos - obs["robot0_eef_pos"][t]), pod_rel, atol=1e-5)


def run_cli(*args):
    return subprocess.run([sys.executable, os.path.join(ROOT, "01_data.py"), *args], cwd=ROOT,
                          capture_output=True, text=True, env={**os.environ, "MUJOCO_GL": "egl"})


@pytest.mark.slow
def test_errors_are_one_clear_sentence(data, tmp_path):
    with pytest.raises(data.UserError, match="collect"):
        data.open_dataset(str(tmp_path / "missing.hdf5"))
    bad = str(tmp_path / "bad.hdf5")
    with h5py.File(bad, "w") as f:
        f["something"] = np.zeros(3)
    with pytest.raises(data.UserError, match="no 'data' group"):
        data.open_dataset(bad)
    with h5py.File(bad, "w") as f:
        f.create_group("data").attrs["env_args"] = "{}"
        f["data/demo_0/actions"] = np.zeros((4, 6))
        f["data/demo_0/states"] = np.zeros((4, 3))
        f["data/demo_0/obs/object"] = np.zeros((4, 3))
    with pytest.raises(data.UserError, match=r"expected \(T, 7\)"):
        data.open_dataset(bad)
    import tasks
    with pytest.raises(data.UserError, match="choose one of: coffee"):
        tasks.get("espresso")
    r = run_cli("info", str(tmp_path / "missing.hdf5"))
    assert r.returncode == 2 and "no dataset at" in r.stderr and "Traceback" not in r.stderr
    r = run_cli("collect", "--task", "espresso", "--n", "1")
    assert r.returncode == 2 and "unknown task" in r.stderr


@pytest.mark.slow
def test_collect_cli_workers_match_in_process(data, tmp_path):
    out = str(tmp_path / "t.hdf5")
    r = run_cli("collect", "--task", "threading", "--n", "2", "--workers", "2", "--out", out)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "[robosuite" not in r.stderr and "[robosuite" not in r.stdout    # a quiet console, workers too
    r = run_cli("info", out)
    assert r.returncode == 0 and "demos         2" in r.stdout
    ep, _ = data.run_episode("threading", 0)   # episode 0 of --seed 0, run in this process
    with data.open_dataset(out) as f:
        np.testing.assert_array_equal(data.load_demo(f, "demo_0")["actions"], ep["actions"])


@pytest.mark.slow
def test_image_observations(data):
    import tasks
    env = tasks.make("threading", use_camera_obs=True, camera_size=84)
    env.rng = np.random.default_rng(0)
    obs = env.reset()
    for k in data.IMAGE_KEYS:
        assert obs[k].shape == (84, 84, 3) and obs[k].dtype == np.uint8 and obs[k].std() > 5


def test_signals_keep_plan_order(data, tmp_path):
    """HDF5 lists keys alphabetically; the writer keeps the language plan's order."""
    ep = fake_episode(np.random.default_rng(0), 6)
    ep["signals"] = {"insert_2": np.zeros(6, np.int64), "grasp_1": np.ones(6, np.int64)}
    ep["plan"] = [["insert_2", "b"], ["grasp_1", "a"]]
    path = str(tmp_path / "x.hdf5")
    data.write_dataset(path, [ep], {"env_name": "x"})
    with h5py.File(path, "r") as f:
        d = data.load_demo(f, "demo_0")
    assert list(d["signals"]) == ["insert_2", "grasp_1"] and d["plan"] == ep["plan"]


@pytest.mark.slow
def test_two_camera_envs_in_one_process_render_their_own_frames():
    """A second env's GL context must not steal the first one's frames."""
    import tasks
    a = tasks.make("threading", use_camera_obs=True, camera_size=84)
    a.rng = np.random.default_rng(0)
    first = a.reset()["agentview_image"].copy()
    b = tasks.make("coffee", use_camera_obs=True, camera_size=84)
    b.rng = np.random.default_rng(0)
    b.reset()
    del b
    import gc
    gc.collect()
    obs, _, _, _ = a.step(np.zeros(7))
    assert np.abs(obs["agentview_image"].astype(int) - first).mean() < 10   # still the threading scene
    assert obs["agentview_image"].std() > 5


def test_robosuite_log_goes_to_a_file_unless_verbose(monkeypatch, tmp_path):
    import logging
    import tasks
    monkeypatch.setattr(tasks, "ROBOSUITE_LOG", str(tmp_path / "rs.log"))
    f = tasks._RobosuiteToFile()
    record = lambda level: logging.LogRecord("robosuite_logs", level, "x.py", 1, "No private macro file found!", None, None)
    monkeypatch.delenv("PDS_VERBOSE", raising=False)
    assert f.filter(record(logging.WARNING)) is False                      # kept off the console ...
    assert "No private macro file found!" in open(tmp_path / "rs.log").read()   # ... and in the log file
    assert f.filter(record(logging.ERROR)) is True                         # errors still show
    monkeypatch.setenv("PDS_VERBOSE", "1")                                 # --verbose
    assert f.filter(record(logging.WARNING)) is True
    assert any(isinstance(x, tasks._RobosuiteToFile) for x in logging.getLogger("robosuite_logs").filters)


def test_a_killed_collection_resumes_with_its_finished_attempts_and_the_same_file(data, tmp_path, monkeypatch):
    """Attempt 1 dies (as a killed run would); the rerun takes attempt 0 from the journal without running it,
    runs the rest, and writes the same bytes as an uninterrupted run; the journal is then gone."""
    import functools
    import hashlib
    clean = data.collect(data.Args(task="coffee", n=2, workers=1, out=str(tmp_path / "clean.hdf5")))
    real, calls = data._worker_episode, []

    @functools.wraps(real)
    def dies_at_1(job):
        if job[1] == 1:
            raise KeyboardInterrupt
        return real(job)

    @functools.wraps(real)
    def counted(job):
        calls.append(job[1])
        return real(job)
    out = str(tmp_path / "resumed.hdf5")
    monkeypatch.setattr(data, "_worker_episode", dies_at_1)
    with pytest.raises(KeyboardInterrupt):
        data.collect(data.Args(task="coffee", n=2, workers=1, out=out))
    assert not os.path.exists(out) and sorted(os.listdir(out + ".attempts")) == ["000000.pkl", "key.json"]
    monkeypatch.setattr(data, "_worker_episode", counted)
    data.collect(data.Args(task="coffee", n=2, workers=1, out=out))
    assert calls and 0 not in calls                        # attempt 0 came from the journal
    digest = lambda p: hashlib.sha256(open(p, "rb").read()).hexdigest()
    assert digest(out) == digest(clean) and not os.path.exists(out + ".attempts")


def test_a_journal_of_other_settings_is_discarded(tmp_path):
    from common import artifacts
    j = artifacts.Journal(str(tmp_path / "j"), {"a": 1})
    assert j.run(lambda job: job * 2, (0, 21)) == 42 and j.run(lambda job: None, (0, 21)) == 42   # stored
    assert artifacts.Journal(str(tmp_path / "j"), {"a": 1}).found == 1
    assert artifacts.Journal(str(tmp_path / "j"), {"a": 2}).found == 0                          # another job's


@pytest.mark.slow
def test_an_image_file_made_from_a_state_file_is_that_episode_collected_with_cameras(data, coffee_file, tmp_path):
    """vip.add_frames: the state file's successful demos and their states unchanged (a failed attempt left
    out), both cameras' frames those of
    the same episode collected with cameras (seed 0) but for a few pixels, its model XML the image env's,
    the env args saying so; no journal or partial file is left behind."""
    import tasks
    from encoders import vip
    _, eps = coffee_file
    path = str(tmp_path / "coffee.hdf5")                        # demo_1 as a failed attempt, as generation keeps them
    data.write_dataset(path, [eps[0], {**eps[1], "success": False}], tasks.get("coffee")[0].env_args_static(), 0.0)
    out = vip.add_frames(path, str(tmp_path / "coffee_image.hdf5"), workers=1)
    ep, _ = data.run_episode("coffee", 0, images=True)          # the episode of demo_0, rendered as it ran
    with data.open_dataset(out) as f, data.open_dataset(path) as g:
        assert data.masks(g)["failed"] == ["demo_1"] and "demo_1" not in f["data"]     # left out, not rendered
        assert data.masks(f) == {"train": ["demo_0"], "valid": [], "failed": []}
        assert f["data"].attrs["total"] == len(eps[0]["actions"])
        d = data.load_demo(f, "demo_0", data.IMAGE_KEYS)
        np.testing.assert_array_equal(d["states"], ep["states"])
        for k in data.IMAGE_KEYS:   # measured: 7e-4 of the pixels 1 level apart, 7e-6 more (a polygon's edge)
            diff = np.abs(d["obs"][k].astype(int) - ep["obs"][k].astype(int)).max(-1)
            assert d["obs"][k].shape == ep["obs"][k].shape and (diff > 0).mean() < 5e-3 and (diff > 1).mean() < 1e-4, k
        assert d["model_file"] == ep["model_file"]
        assert data.env_args(f)["env_kwargs"]["use_camera_obs"] and json.loads(f["data"].attrs["frames_from"])["source"] == "coffee.hdf5"
        np.testing.assert_array_equal(f["data/demo_0/actions"][()], g["data/demo_0/actions"][()])
    assert not os.path.exists(out + ".partial") and not os.path.exists(out + ".frames")
