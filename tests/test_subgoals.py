"""02_subgoals.py: every definition on hand-made trajectories, UVD on a curve with known
turning points, the VIP loss against the formula, the sidecar, and the variance."""
import importlib
import os
import subprocess
import sys

import h5py
import numpy as np
import pytest
import torch

from conftest import ROOT

subgoals = importlib.import_module("02_subgoals")


def test_goal_and_time_definitions_by_hand():
    np.testing.assert_array_equal(subgoals.goal(4), [3, 3, 3, 3])
    np.testing.assert_array_equal(subgoals.time_1(5, n=10), [4, 4, 4, 4, 4])          # demo shorter than n
    np.testing.assert_array_equal(subgoals.time_1(13, n=10), [10, 11, 12] + [12] * 10)
    # K = 4 on T = 10: M = ceil([2.5, 5, 7.5, 10]) - 1 = [2, 4, 7, 9]
    np.testing.assert_array_equal(subgoals.time_2(10, K=4), [2, 2, 4, 4, 7, 7, 7, 9, 9, 9])


def test_every_definition_points_forward():
    T = 37
    for idx in (subgoals.goal(T), subgoals.time_1(T, 10), subgoals.time_2(T, 8), subgoals.from_boundaries(T, [3, 20])):
        assert idx[-1] == T - 1 and np.all(idx[:-1] > np.arange(T - 1))


def test_language_1_by_hand():
    sig = {"grasp": [0, 0, 1, 1, 0, 0, 0, 0], "insert": [1, 0, 0, 0, 0, 1, 1, 1]}
    # grasp first fires at 2; insert's first firing after that is 5; the end closes at 7
    np.testing.assert_array_equal(subgoals.language_1(8, sig), [2, 2, 5, 5, 5, 7, 7, 7])
    # a step that never fires is skipped
    np.testing.assert_array_equal(subgoals.language_1(6, {"a": [0] * 6, "b": [0, 0, 0, 1, 1, 1]}), [3, 3, 3, 5, 5, 5])
    # a file without the plan order (alphabetical keys) is ordered by first firing
    unordered = {"a_late": [0, 0, 0, 0, 1, 1], "b_early": [0, 1, 1, 1, 1, 1]}
    np.testing.assert_array_equal(subgoals.language_1(6, unordered, ordered=False), [1, 4, 4, 4, 5, 5])


def test_language_1_on_a_mimicgen_layout_file(tmp_path):
    """A file in MimicGen's own layout (no plan order, no masks, no rewards): language-I's
    boundaries are where MimicGen's segmentation ends each subtask, the first index at
    which its signal turns on (diff of the signal, + 1), computed here independently."""
    path = str(tmp_path / "mg.hdf5")
    T, on = 40, {"grasp_mug": 12, "place_mug": 30}               # alphabetical order = HDF5's order
    rng = np.random.default_rng(0)
    with h5py.File(path, "w") as f:
        g0 = f.create_group("data")
        g0.attrs["env_args"] = '{"env_name": "Coffee_D0", "type": 1, "env_kwargs": {}}'
        g = g0.create_group("demo_0")
        g["actions"], g["states"] = rng.uniform(-1, 1, (T, 7)), rng.normal(size=(T, 5))
        for k, dim in (("object", 4), ("robot0_eef_pos", 3)):
            g[f"obs/{k}"] = rng.normal(size=(T, dim))
        for k, t in on.items():
            g[f"datagen_info/subtask_term_signals/{k}"] = (np.arange(T) >= t).astype(np.int64)
    subgoals.label(path, subgoals.Args(), defs=["language-1"])   # no frame embedder needed
    idx = subgoals.load_labels(path, ["language-1"])["demo_0"][:, 0]
    with h5py.File(path, "r") as f:
        sig = {k: v[()] for k, v in f["data/demo_0/datagen_info/subtask_term_signals"].items()}
    ends = sorted(int(np.flatnonzero(np.diff(v))[0]) + 1 for v in sig.values())   # MimicGen's subtask ends
    assert ends == [12, 30]
    want = np.array([next((e for e in ends + [T - 1] if e > t), T - 1) for t in range(T)])
    np.testing.assert_array_equal(idx, want)


def test_rbf_smoothing_is_kernel_regression():
    y = np.array([0.0, 1.0, 4.0, 2.0])
    w = lambda i, j: np.exp(-0.08 * (i - j) ** 2)
    want = [sum(w(i, j) * y[j] for j in range(4)) / sum(w(i, j) for j in range(4)) for i in range(4)]
    np.testing.assert_allclose(subgoals.rbf_smooth(y, 0.08), want)


def test_uvd_finds_known_turning_points():
    # 1-D embedding: up 0 -> 1 (frames 0-39), down to 0 (40-79), up again (80-119); the goal
    # is e = 1. Distance to the goal peaks where the last approach starts (79); from there
    # the distance to e(79) = 0 peaks where the second segment starts (39).
    e = np.concatenate([np.linspace(0, 1, 40), np.linspace(1, 0, 41)[1:], np.linspace(0, 1, 41)[1:]])[:, None]
    pts = subgoals.uvd(e, 0.08, 18)
    assert len(pts) == 3 and pts[-1] == 119
    assert abs(pts[0] - 39) <= 2 and abs(pts[1] - 79) <= 2


def test_uvd_without_maxima_keeps_only_the_goal():
    e = np.linspace(0, 1, 60)[:, None]                    # a straight approach: no turning point
    assert subgoals.uvd(e, 0.08, 18) == [59]
    np.testing.assert_array_equal(subgoals.visual_1(e, 0.08, 18), [59] * 60)


def test_visual_2_nearest_frames_to_centres():
    emb = {"a": np.arange(30.0)[:, None], "b": np.arange(30.0)[:, None]}
    pts = {"a": [5, 15, 29], "b": [7, 17, 29]}             # K = 3 centres: 6, 16, 29
    out = subgoals.visual_2(emb, pts, delta=3)
    for n in emb:
        np.testing.assert_array_equal(out[n], subgoals.from_boundaries(30, [6, 16, 29]))


def test_visual_2_drops_a_cluster_with_no_frame_far_enough():
    emb = {"a": np.arange(7.0)[:, None], "b": np.arange(7.0)[:, None]}
    pts = {"a": [2, 5], "b": [2, 5]}                       # 2 centres, but delta = 10 > T
    out = subgoals.visual_2(emb, pts, delta=10)
    kept = set(np.unique(out["a"][:-1]).tolist()) - {6}
    assert len(kept) == 1 and kept <= {2, 5}


def test_vip_loss_matches_the_formula():
    torch.manual_seed(0)
    phi = [torch.randn(5, 3, dtype=torch.float64) for _ in range(4)]
    got = subgoals.vip_loss(*phi, gamma=0.98).item()
    p0, pt, pt1, pg = [p.numpy() for p in phi]
    V = lambda a, b: -np.sqrt(((a - b) ** 2).sum(1))
    want = (1 - 0.98) * np.mean(-V(p0, pg)) + np.log(np.mean(np.exp(-(-1 + 0.98 * V(pt1, pg) - V(pt, pg)))))
    assert got == pytest.approx(want, rel=1e-10)


def test_vip_training_reduces_the_loss():
    rng = np.random.default_rng(0)
    frames = {"d": (np.linspace(0, 255, 12)[:, None, None, None] * np.ones((1, 84, 84, 3))
                    + rng.normal(0, 3, (12, 84, 84, 3))).clip(0, 255).astype(np.uint8)}
    torch.manual_seed(0)
    before = subgoals.vip_loss(*subgoals.FrameEncoder(32)(torch.as_tensor(frames["d"][[0, 3, 4, 11]])).split(1), 0.98).item()
    enc = subgoals.vip.train_vip(frames, subgoals.Args(vip_steps=30, vip_batch=8))
    after = subgoals.vip_loss(*enc(torch.as_tensor(frames["d"][[0, 3, 4, 11]])).split(1), 0.98).item()
    assert after < before


def test_names_and_aliases():
    assert subgoals.canonical("PDS-l1") == "pds-l1" and subgoals.canonical("Visual-II") == "visual-2"
    assert subgoals.canonical("Goal-Cond.") == "goal" and subgoals.canonical("time-I") == "time-1"
    with pytest.raises(subgoals.data.UserError, match="choose one of"):
        subgoals.canonical("visual-3")
    # what each policy conditions on: the one table every chapter reads
    assert subgoals.parts("goal") == [] and subgoals.parts("time-2") == ["time-2"]
    assert subgoals.parts("pds-l1") == ["time-1", "language-1"] and subgoals.parts("pds-v2") == ["time-1", "visual-2"]
    assert [len(subgoals.parts(p)) for p in subgoals.POLICIES] == [0, 1, 1, 1, 1, 1, 2, 2, 2, 2]
    with pytest.raises(subgoals.data.UserError, match="unknown policy 'PDS-l1'"):   # canonical names only, past the CLI
        subgoals.parts("PDS-l1")


def tiny_dataset(data, path, n=4, T=60):
    """State-only demos with two plan signals, written in the project layout."""
    rng = np.random.default_rng(0)
    eps = []
    for i in range(n):
        x = np.concatenate([np.linspace(0, 1, T // 2), np.linspace(1, 0, T - T // 2)])
        obj = np.stack([x + rng.normal(0, 0.01, T), np.sin(3 * x)], 1)
        eps.append({"obs": {"object": obj, "robot0_eef_pos": np.stack([x, x, x], 1)},
                    "actions": rng.uniform(-1, 1, (T, 7)), "states": np.zeros((T, 3)),
                    "rewards": np.zeros(T), "dones": np.eye(1, T, T - 1)[0], "model_file": "",
                    "signals": {"up": (np.arange(T) >= 20 + i).astype(int), "down": (np.arange(T) >= 45).astype(int)},
                    "plan": [["up", "go up"], ["down", "come down"]], "success": True})
    data.write_dataset(path, eps, {"env_name": "toy"})
    return path


def test_sidecar_round_trip_and_rerun_is_a_no_op(data, tmp_path, capsys):
    path = tiny_dataset(data, str(tmp_path / "toy.hdf5"))
    cfg = subgoals.Args(embedder="state")
    side = subgoals.label(path, cfg)
    demos = data.load_demos(path, ["robot0_eef_pos", "object"], "all")
    want, _ = subgoals.label_all(demos, path, cfg)
    for c in subgoals.SINGLE:
        got = subgoals.load_labels(path, [c])
        for n in demos:
            np.testing.assert_array_equal(got[n][:, 0], want[c][n])
    np.testing.assert_array_equal(subgoals.load_labels(path, ["language-1"])["demo_1"][:22, 0], [21] * 21 + [45])
    dual = subgoals.load_labels(path, subgoals.parts("pds-l1"))["demo_0"]
    assert dual.shape == (60, 2)
    np.testing.assert_array_equal(dual[:, 0], np.minimum(np.arange(60) + 10, 59))       # time-I, Eq. 8
    np.testing.assert_array_equal(dual[:, 1], want["language-1"]["demo_0"])
    assert subgoals.load_labels(path, subgoals.parts("goal"))["demo_0"].shape == (60, 0)
    mtime = os.path.getmtime(side)
    subgoals.label(path, cfg)
    assert "up to date" in capsys.readouterr().out and os.path.getmtime(side) == mtime
    # a changed parameter relabels: time-I with n = 5 (Eq. 8)
    subgoals.label(path, subgoals.Args(embedder="state", n=5))
    assert "labelling again" in capsys.readouterr().out
    np.testing.assert_array_equal(subgoals.load_labels(path, ["time-1"])["demo_0"][:3, 0], [5, 6, 7])
    with h5py.File(path, "r") as f:   # the dataset itself is never modified
        assert "subgoals" not in f["data/demo_0"]


def test_our_rules_for_time_2_K_and_visual_2_delta(data, tmp_path):
    """K = 1 + the larger mean subgoal count per demo of visual-I and language-I; delta = half
    the median gap between consecutive visual-I subgoals (docs/subgoals.md: our choices)."""
    v1 = {"a": np.array([3, 3, 3, 7, 7, 9, 9, 9, 9, 9]), "b": np.array([2, 2, 5, 5, 5, 6, 9, 9, 9, 9])}   # 3 and 4 subgoals
    l1 = {"a": np.array([1, 2, 3, 4, 9, 9, 9, 9, 9, 9]), "b": np.array([4, 4, 4, 4, 5, 9, 9, 9, 9, 9])}   # 5 and 3
    assert subgoals.segments_rule(v1, l1) == 1 + 4                          # ceil(max(3.5, 4.0)) + 1
    assert subgoals.delta_rule({"a": [20, 45, 80], "b": [30, 60]}, 18) == 15   # gaps 25, 35, 30 -> median 30
    assert subgoals.delta_rule({"a": [59]}, 18) == 18                       # no gap: UVD's own minimum
    path = tiny_dataset(data, str(tmp_path / "toy.hdf5"))
    subgoals.label(path, subgoals.Args(embedder="state"))
    with h5py.File(subgoals.sidecar_path(path), "r") as f:
        K, delta = int(f.attrs["segments"]), int(f.attrs["delta"])
        uvd_points = {n: f[f"uvd_subgoals/{n}"][()] for n in f["uvd_subgoals"]}
    labels = {c: {n: idx[:, 0] for n, idx in subgoals.load_labels(path, [c]).items()} for c in subgoals.SINGLE}
    assert K == subgoals.segments_rule(labels["visual-1"], labels["language-1"])
    assert delta == subgoals.delta_rule(uvd_points, 18)
    count = lambda c: np.mean([len(np.unique(v)) for v in labels[c].values()])
    assert count("time-2") > max(count(c) for c in ("visual-1", "visual-2", "language-1"))   # Sec. V-D: the most
    np.testing.assert_array_equal(labels["time-2"]["demo_0"], subgoals.time_2(60, K))


def test_subgoal_variance_matches_a_direct_computation():
    feats = {n: np.zeros((5, 2)) for n in "abc"}           # all states alike: one group per anchor
    groups, _ = subgoals.similar_state_groups(feats, eps=0.1, stride=5)
    assert len(groups) == 3 and all(len(g) == 3 for g in groups)
    values = {"a": np.array([[0.0], [1.0], [2.0], [3.0], [4.0]]), "b": np.array([[0.0], [0.0], [0.0], [6.0], [0.0]]),
              "c": np.array([[0.0], [0.0], [0.0], [0.0], [9.0]])}
    idx = {"a": np.array([3] * 5), "b": np.array([3] * 5), "c": np.array([4] * 5)}
    # each group's subgoals: a -> 3.0, b -> 6.0, c -> 9.0: variance 6.0
    assert subgoals.subgoal_variance(groups, values, idx) == pytest.approx(np.var([3.0, 6.0, 9.0]))


@pytest.mark.slow
def test_a_state_only_file_gets_its_visual_subgoals_from_rendered_frames(data, tmp_path, monkeypatch):
    """`label` on a state-only file renders agentview frames by replaying the stored states
    (they match the frames an image collection stored for those states to within a few
    pixels), caches them, and runs VIP + UVD on them; `--embedder state` only when asked."""
    import tasks
    vip = subgoals.vip
    ep, _ = data.run_episode("coffee", 0, images=True)
    stored = ep["obs"].pop("agentview_image")
    ep["obs"].pop("robot0_eye_in_hand_image")
    path = str(tmp_path / "coffee.hdf5")
    data.write_dataset(path, [ep], tasks.get("coffee")[0].env_args_static(), valid_frac=0)
    got = vip.frames(path, ["demo_0"], workers=1)["demo_0"]
    assert got.shape == stored.shape and got.dtype == np.uint8
    differ = (got != stored).any(-1).mean((1, 2))                       # fraction of pixels per frame
    assert differ.max() < 0.01 and np.abs(got.astype(int) - stored).mean() < 0.5, differ.max()
    monkeypatch.setattr(vip, "render_frames", lambda *a, **k: pytest.fail("rendered again"))
    np.testing.assert_array_equal(vip.frames(path, ["demo_0"])["demo_0"], got)   # from the cache
    subgoals.label(path, subgoals.Args(vip_steps=3))
    with h5py.File(subgoals.sidecar_path(path), "r") as f:
        assert f.attrs["embedder"] == "vip" and f["embedding/demo_0"].shape == (len(got), 32)
    assert os.path.exists(vip.weights_path(path))
    subgoals.label(path, subgoals.Args(embedder="state"))
    with h5py.File(subgoals.sidecar_path(path), "r") as f:
        assert f.attrs["embedder"] == "state"


def test_labels_already_there_are_read_without_waiting_on_the_lock(data, tmp_path, monkeypatch):
    """A policy whose definitions are in the sidecar does not take its lock (a cell never waits
    on another cell's labelling, which may be rendering frames for an hour); one that needs a
    definition not there yet does, and gets it."""
    path = tiny_dataset(data, str(tmp_path / "toy.hdf5"))
    cfg = subgoals.Args(embedder="state")
    subgoals.label(path, cfg, defs=["goal", "time-1"])
    taken = []
    locked = subgoals.artifacts.locked
    monkeypatch.setattr(subgoals.artifacts, "locked", lambda p: taken.append(p) or locked(p))
    subgoals.label(path, cfg, defs=["time-1"])
    assert taken == []
    subgoals.label(path, cfg, defs=["visual-1"])
    assert taken == [subgoals.sidecar_path(path)] and "visual-1" in subgoals.sidecar_info(taken[0])[1]


def test_a_killed_frame_render_resumes_from_the_demos_it_finished(data, tmp_path, monkeypatch):
    """vip.frames keeps each rendered demo in a journal: a render killed on its third demo
    renders only the last two when rerun, its cache holds what an unbroken render gives
    (each demo's own frames), and the journal is gone once the cache is written."""
    vip = subgoals.vip
    path = tiny_dataset(data, str(tmp_path / "toy.hdf5"))
    with h5py.File(path, "a") as f:                      # demo i's states all equal i: its frames can name it
        for i in range(4):
            f[f"data/demo_{i}/states"][...] = i
    calls = []

    def render(job):                                     # a stand-in renderer: frames filled with state + 1
        calls.append(job)
        if len(calls) == 3 and kill:
            raise KeyboardInterrupt
        return np.full((len(job[2]), 2, 2, 3), job[2][0, 0] + 1, np.uint8)
    monkeypatch.setattr(vip, "_render_demo", render)
    names = [f"demo_{i}" for i in range(4)]
    kill = True
    with pytest.raises(KeyboardInterrupt):
        vip.frames(path, names, workers=1)
    journal = str(tmp_path / "toy.frames.journal")
    assert not os.path.exists(vip.frames_path(path)) and len(os.listdir(journal)) == 3   # two demos + the key
    kill, calls[:] = False, []
    got = vip.frames(path, names, workers=1)
    assert [int(j[2][0, 0]) for j in calls] == [2, 3]                                  # only the unfinished two
    for i, n in enumerate(names):
        np.testing.assert_array_equal(got[n], np.full((60, 2, 2, 3), i + 1, np.uint8))
    assert not os.path.exists(journal)
    with h5py.File(vip.frames_path(path), "r") as f:
        assert sorted(f[vip.CAMERA]) == names and int(f[f"{vip.CAMERA}/demo_3"][0, 0, 0, 0]) == 4


@pytest.mark.slow
def test_cli_label_variance_plot(data, tmp_path):
    path = tiny_dataset(data, str(tmp_path / "toy.hdf5"))
    run = lambda *a: subprocess.run([sys.executable, os.path.join(ROOT, "02_subgoals.py"), *a], cwd=ROOT,
                                    capture_output=True, text=True)
    assert run("label", path, "--embedder", "state").returncode == 0
    r = run("variance", path)
    assert r.returncode == 0 and "time-1" in r.stdout, r.stderr[-1500:]
    assert run("plot", path, "--demo", "1").returncode == 0
    assert os.path.exists(str(tmp_path / "toy.variance.png")) and os.path.exists(str(tmp_path / "toy.timeline_demo_1.png"))
    r = run("label", str(tmp_path / "missing.hdf5"))
    assert r.returncode == 2 and "collect" in r.stderr


def test_variance_per_camera_and_both(data, tmp_path):
    """Two cameras: one column each, checked against a direct loop over the groups, and
    "both" (frames side by side, equal pixel counts) = the mean of the two columns."""
    path = tiny_dataset(data, str(tmp_path / "toy.hdf5"))
    rng = np.random.default_rng(1)
    with h5py.File(path, "a") as f:
        for n in f["data"]:
            T = f[f"data/{n}/actions"].shape[0]
            for k in ("agentview_image", "robot0_eye_in_hand_image"):
                f[f"data/{n}/obs"].create_dataset(k, data=rng.integers(0, 256, (T, 6, 6, 3), dtype=np.uint8))
    subgoals.label(path, subgoals.Args(embedder="state"))
    table = subgoals.variance(path)
    assert list(table) == ["agentview", "eye-in-hand", "both"]
    demos = data.load_demos(path, ["robot0_eef_pos", "object", "agentview_image"], "all")
    with h5py.File(subgoals.sidecar_path(path), "r") as f:
        emb = {n: f[f"embedding/{n}"][()] for n in demos}
    groups, _ = subgoals.similar_state_groups(emb, 0.0)
    idx = {n: v[:, 0] for n, v in subgoals.load_labels(path, ["time-1"]).items()}
    per_group = []
    for members in groups:
        x = np.array([demos[b]["obs"]["agentview_image"][idx[b][s]] for b, s in members], dtype=np.float64)
        per_group.append(np.mean(((x - x.mean(0)) ** 2).mean(0)))
    assert table["agentview"]["time-1"] == pytest.approx(np.mean(per_group))
    for c in subgoals.SINGLE:
        assert table["both"][c] == pytest.approx((table["agentview"][c] + table["eye-in-hand"][c]) / 2)
