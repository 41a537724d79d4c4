"""datagen/mimicgen.py: the object-centric pose transform against hand-built rigid motions and a round
trip; interpolation; MimicGen's segmentation on hand-made signals."""
import json
import os

import numpy as np
import pytest

from common import artifacts
from datagen import mimicgen


def rot_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def rigid(R, p):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def test_pose_and_inverse_against_hand_built_matrices():
    # a quarter turn about z, xyzw (0, 0, sin 45, cos 45), at (1, 2, 3)
    T = mimicgen.pose([1, 2, 3], [0, 0, np.sin(np.pi / 4), np.cos(np.pi / 4)])
    np.testing.assert_allclose(T, rigid(rot_z(np.pi / 2), [1, 2, 3]), atol=1e-12)
    np.testing.assert_allclose(mimicgen.inverse(T) @ T, np.eye(4), atol=1e-12)
    np.testing.assert_allclose(mimicgen.inverse(T), np.linalg.inv(T), atol=1e-12)
    batch = mimicgen.pose(np.zeros((5, 3)), np.tile([0, 0, 0, 1.0], (5, 1)))
    assert batch.shape == (5, 4, 4) and np.allclose(batch, np.eye(4))


def test_segment_follows_a_moved_object():
    rng = np.random.default_rng(0)
    src = rigid(rot_z(0.3), [0.1, -0.2, 0.8])
    # the object moved 5 cm along x and turned a quarter about its own z
    new = rigid(rot_z(0.3 + np.pi / 2), [0.15, -0.2, 0.8])
    eef = np.stack([rigid(rot_z(a), p) for a, p in zip(rng.uniform(-1, 1, 6), rng.uniform(-0.3, 0.3, (6, 3)) + [0, 0, 1])])
    got = mimicgen.transform_segment(eef, src, new)
    # independent: the eef pose in the object's frame is what is kept
    for g, e in zip(got, eef):
        np.testing.assert_allclose(np.linalg.inv(new) @ g, np.linalg.inv(src) @ e, atol=1e-12)
    # positions by hand: rotate the offset from the object by a quarter turn, then add the new origin
    offset = eef[:, :3, 3] - src[:3, 3]
    want = (rot_z(np.pi / 2) @ offset.T).T + new[:3, 3]
    np.testing.assert_allclose(got[:, :3, 3], want, atol=1e-12)
    # a pure translation of the object translates the segment by the same amount
    moved = mimicgen.transform_segment(eef, src, rigid(src[:3, :3], src[:3, 3] + [0.02, 0.03, 0]))
    np.testing.assert_allclose(moved[:, :3, 3] - eef[:, :3, 3], np.tile([0.02, 0.03, 0], (6, 1)), atol=1e-12)
    np.testing.assert_allclose(moved[:, :3, :3], eef[:, :3, :3], atol=1e-12)
    # round trip: carried to the new pose and back is the source segment
    np.testing.assert_allclose(mimicgen.transform_segment(got, new, src), eef, atol=1e-12)


def test_interpolation_is_linear_in_position_and_slerp_in_rotation():
    a, b = rigid(np.eye(3), [0, 0, 0]), rigid(rot_z(np.pi / 2), [1.0, 2.0, 0])
    path = mimicgen.interpolate(a, b, 5)
    assert path.shape == (5, 4, 4)
    np.testing.assert_allclose(path[:, :3, 3], np.outer(np.arange(1, 6) / 5, [1, 2, 0]), atol=1e-12)
    for k, T in enumerate(path, 1):                      # the angle grows evenly: 18, 36, ... 90 degrees
        np.testing.assert_allclose(T[:3, :3], rot_z(np.pi / 2 * k / 5), atol=1e-12)
    np.testing.assert_allclose(path[-1], b, atol=1e-12)


def test_delta_actions_and_target_poses_round_trip_and_clip():
    rng = np.random.default_rng(3)
    T = rigid(rot_z(0.4), [0.1, 0.2, 1.0])
    a = rng.uniform(-0.9, 0.9, 6)
    target = mimicgen.target_pose(T, a)
    np.testing.assert_allclose(target[:3, 3], T[:3, 3] + 0.05 * a[:3], atol=1e-12)   # 5 cm per unit
    np.testing.assert_allclose(mimicgen.delta_action(T, target), a, atol=1e-9)        # and back
    # a turn about z by 0.25 rad is the action (0, 0, 0, 0, 0, 0.5); a far target clips at 1
    np.testing.assert_allclose(mimicgen.delta_action(T, rigid(rot_z(0.65), [0.1, 0.2, 1.0])), [0, 0, 0, 0, 0, 0.5], atol=1e-12)
    np.testing.assert_allclose(mimicgen.delta_action(T, rigid(rot_z(0.4), [1.1, 0.2, 1.0]))[:3], [1, 0, 0], atol=1e-12)


def test_segmentation_at_the_signals_with_and_without_offsets():
    T = 40
    sig = {"grasp": (np.arange(T) >= 12).astype(int), "place": (np.arange(T) >= 30).astype(int),
           "done": np.zeros(T, int)}
    assert mimicgen.subtask_ends(sig, ["grasp", "place", "done"], T) == [12, 30, 40]
    assert mimicgen.segments(sig, ["grasp", "place", "done"], T) == [(0, 12), (12, 30), (30, 40)]
    # a signal that switches off again: the first 0 -> 1 step counts
    sig2 = {"a": np.array([0, 0, 1, 1, 0, 1, 1, 1]), "b": np.zeros(8, int)}
    assert mimicgen.segments(sig2, ["a", "b"], 8) == [(0, 2), (2, 8)]
    # offsets move each end within the range, and the segments still tile the demo
    for seed in range(20):
        seg = mimicgen.segments(sig, ["grasp", "place", "done"], T, (-3, 5), np.random.default_rng(seed))
        assert seg[0][0] == 0 and seg[-1][1] == T and all(a < b for a, b in seg)
        assert all(s1[1] == s2[0] for s1, s2 in zip(seg, seg[1:]))
        assert 9 <= seg[0][1] <= 17 and 27 <= seg[1][1] <= 35
    with pytest.raises(ValueError, match="never turns on"):
        mimicgen.segments({"a": np.zeros(5, int), "b": np.zeros(5, int)}, ["a", "b"], 5)


# ----------------------------------------------------------------------------- datagen_info and generation
from scipy.spatial.transform import Rotation  # noqa: E402


def test_datagen_info_is_recorded_before_each_step_and_recomputed_by_replay(data, coffee_file):
    path, eps = coffee_file
    src = mimicgen.load_sources(path, "coffee")
    assert [s["name"] for s in src] == ["demo_0", "demo_1"]
    ep, info = eps[0], src[0]["info"]
    T = len(ep["actions"])
    assert info["eef_pose"].shape == (T, 4, 4) and info["gripper_action"].shape == (T, 1)
    # independent: the eef pose is at the stored observation's eef position, and turned from the
    # hand body's quaternion (robot0_eef_quat, xyzw) by the grip site's fixed offset
    np.testing.assert_allclose(info["eef_pose"][:, :3, 3], ep["obs"]["robot0_eef_pos"], atol=1e-9)
    R_obs = Rotation.from_quat(ep["obs"]["robot0_eef_quat"]).as_matrix()
    offset = np.swapaxes(R_obs, 1, 2) @ info["eef_pose"][:, :3, :3]
    np.testing.assert_allclose(offset, np.broadcast_to(offset[0], offset.shape), atol=1e-5)
    # the pod's pose is the `object` vector's first 7 numbers (position, xyzw quaternion)
    np.testing.assert_allclose(info["object_poses"]["coffee_pod"][:, :3, 3], ep["obs"]["object"][:, :3], atol=1e-9)
    # the target asks for 5 cm per action unit from where the eef is; the gripper action is a[6]
    np.testing.assert_allclose(info["target_pose"][:, :3, 3] - info["eef_pose"][:, :3, 3],
                               0.05 * ep["actions"][:, :3], atol=1e-6)
    np.testing.assert_allclose(info["gripper_action"][:, 0], ep["actions"][:, 6], atol=1e-6)
    # round trip: a file without datagen_info gets the same numbers back by replaying its states
    import tasks
    again = mimicgen.datagen_by_replay(tasks.make("coffee"), {**ep, "signals": {}})
    for k in ("eef_pose", "target_pose", "gripper_action"):
        np.testing.assert_allclose(again[k], info[k], atol=1e-6, err_msg=k)   # 1e-7: rounding in MuJoCo
    for k in info["object_poses"]:
        np.testing.assert_allclose(again["object_poses"][k], info["object_poses"][k], atol=1e-6, err_msg=k)
    for k, v in ep["signals"].items():
        np.testing.assert_array_equal(again["subtask_term_signals"][k], v)


def test_segmentation_of_a_hand_made_file_in_mimicgens_layout(data, tmp_path):
    """A file written by hand with h5py, as MimicGen writes one: no mask, no rewards, dones or plan."""
    import h5py
    path = str(tmp_path / "hand.hdf5")
    T = 30
    with h5py.File(path, "w") as f:
        d = f.create_group("data")
        d.attrs["env_args"] = '{"env_name": "Coffee_D0", "type": 1, "env_kwargs": {}}'
        g = d.create_group("demo_0")
        g["actions"] = np.zeros((T, 7))
        g["states"] = np.zeros((T, 34))
        g["obs/robot0_eef_pos"] = np.zeros((T, 3))
        dg = g.create_group("datagen_info")
        for k in ("eef_pose", "target_pose"):
            dg[k] = np.tile(np.eye(4), (T, 1, 1))
        dg["gripper_action"] = np.zeros((T, 1))
        for k in ("coffee_pod", "coffee_machine"):
            dg[f"object_poses/{k}"] = np.tile(np.eye(4), (T, 1, 1))
        dg["subtask_term_signals/grasp"] = (np.arange(T) >= 11).astype(int)
    src = mimicgen.load_sources(path, "coffee")
    order = ["grasp", "(end)"]
    assert mimicgen.segments(src[0]["info"]["subtask_term_signals"], order, T) == [(0, 11), (11, 30)]
    # Coffee's spec moves the grasp boundary 5 to 10 steps later, as MimicGen's config does
    ends = {mimicgen.segments(src[0]["info"]["subtask_term_signals"], order, T,
                              [s.offset for s in mimicgen.SUBTASKS["coffee"][:-1]], np.random.default_rng(k))[0][1]
            for k in range(40)}
    assert ends <= set(range(16, 22)) and len(ends) > 3


def test_every_spec_names_its_plan_steps_and_objects():
    import tasks
    for task, spec in mimicgen.SUBTASKS.items():
        env_cls, _ = tasks.get(task)
        assert spec[-1].signal is None and spec[-1].offset == (0, 0), task
        assert {s.object for s in spec} <= set(mimicgen.OBJECTS[task]), task
        env = tasks.make(task)
        steps = [s.name for s in env.plan()]
        assert all(s.signal in steps for s in spec[:-1]), task
        signal_order = [steps.index(s.signal) for s in spec[:-1]]
        assert signal_order == sorted(signal_order), task
        for body in mimicgen.OBJECTS[task].values():
            env.body_pos(body)                                   # a body of the scene


def test_nearest_selection_picks_among_the_nearest_reference_poses():
    def src(x):
        T = np.tile(np.eye(4), (4, 1, 1))
        T[:, 0, 3] = x
        return {"info": {"object_poses": {"o": T}}}
    sources = [src(x) for x in (0.0, 0.5, 0.11, 0.09, 2.0)]
    bounds = [[(0, 2), (2, 4)]] * 5
    now = np.eye(4)
    now[0, 3] = 0.1
    sub = mimicgen.Subtask("o", None)
    picks = {mimicgen.select_source(sources, bounds, 0, sub, now, np.random.default_rng(k), "nearest", nn_k=3)
             for k in range(50)}
    assert picks == {0, 2, 3}
    assert mimicgen.select_source(sources, bounds, 0, sub, now, np.random.default_rng(0), "nearest", nn_k=1) in (2, 3)


@pytest.fixture(scope="module")
def generated(data, coffee_file, tmp_path_factory):
    """Two generated Coffee demos from the two scripted source demos, with 1 and with 2 workers."""
    src, _ = coffee_file
    out = {}
    for w in (1, 2):
        path = str(tmp_path_factory.mktemp(f"gen{w}") / "coffee_generated.hdf5")
        mimicgen.generate(mimicgen.Args(task="coffee", source=src, n=2, workers=w, out=path, valid_frac=0.5))
        out[w] = path
    return out


@pytest.mark.slow
def test_generated_file_keeps_the_layout_and_records_provenance(data, generated, coffee_file):
    import h5py
    path = generated[1]
    with data.open_dataset(path) as f, data.open_dataset(coffee_file[0]) as c:
        m = data.masks(f)
        assert len(m["train"]) + len(m["valid"]) == 2 and "failed" in m
        record = json.loads(f["data"].attrs["mimicgen"])
        assert record["successes"] == 2 and record["attempts"] == 2 + len(m["failed"])
        assert record["success_rate"] == pytest.approx(2 / record["attempts"])
        assert record["source"] == os.path.basename(coffee_file[0])
        assert record["source_fingerprint"] == artifacts.fingerprint(coffee_file[0])
        assert set(f["data"].attrs) == set(c["data"].attrs) | {"mimicgen"}
        assert set(data.load_demos(path, [], "all")) == set(m["train"] + m["valid"])   # failures never load
        for name in m["train"] + m["valid"] + m["failed"]:
            g, g0 = f["data"][name], c["data"]["demo_0"]
            assert set(g["obs"]) == set(g0["obs"]) and set(g.attrs) == set(g0.attrs)
            assert set(g["datagen_info"]) == set(g0["datagen_info"])
            assert set(g) == set(g0) | {"src_demo_inds", "src_demo_labels", "src_segments"}
            T = len(g["actions"])
            labels, inds = g["src_demo_labels"][()], g["src_demo_inds"][()]
            assert labels.shape == (T, 1) and set(labels[:, 0]) <= set(inds) and set(inds) <= {0, 1}
            seg = g["src_segments"][()]
            assert seg[0][0] == 0 and all(a < b for a, b in seg)
            assert int(g.attrs["success"]) == (name not in m["failed"])
            d = data.load_demo(f, name)
            assert d["actions"].shape == (T, 7) and np.abs(d["actions"]).max() <= 1


@pytest.mark.slow
def test_generated_demo_replays_from_its_stored_states(data, generated):
    import tasks
    env = tasks.make("coffee")
    with data.open_dataset(generated[1]) as f:
        d = data.load_demo(f, data.masks(f)["train"][0])
    obs = data.reset_to(env, d["states"][0], d["model_file"])
    np.testing.assert_allclose(obs["object"], d["obs"]["object"][0], atol=1e-6)   # robosuite rounds obs to float32
    arm, err, success = env.robots[0]._ref_joint_pos_indexes, [], False
    for t in range(len(d["actions"])):                      # the stored actions from the stored start
        _, _, _, info = env.step(d["actions"][t])
        success = success or info["success"]
        if t + 1 < len(d["actions"]):
            err.append(np.abs(env.sim.data.qpos[arm] - d["states"][t + 1][1:][arm]).max())
    # MuJoCo's solver warm start is not part of a stored state: a few um at the first step, which
    # contacts (the lid, the pod in the holder) can grow; the arm keeps to the demo and it succeeds
    assert max(err) < 1e-2 and success, (np.round(err[::10], 5), success)
    for t in range(len(d["actions"])):                      # and each stored state gives its observation back
        obs = data.reset_to(env, d["states"][t])
        for k in ("robot0_eef_pos", "robot0_gripper_qpos", "object"):
            np.testing.assert_allclose(obs[k], d["obs"][k][t], atol=1e-6, err_msg=f"{k} t={t}")


@pytest.mark.slow
def test_generated_file_does_not_depend_on_the_worker_count(data, generated):
    with data.open_dataset(generated[1]) as a, data.open_dataset(generated[2]) as b:
        assert data.check_layout(a) == data.check_layout(b)
        for name in data.check_layout(a):
            for k in ("actions", "states", "src_demo_labels"):
                np.testing.assert_array_equal(a["data"][name][k][()], b["data"][name][k][()])
        assert json.loads(a["data"].attrs["mimicgen"])["attempts"] == json.loads(b["data"].attrs["mimicgen"])["attempts"]
    # byte for byte, though made in two folders: a fresh clone anywhere makes the file its records key on
    assert artifacts.fingerprint(generated[1]) == artifacts.fingerprint(generated[2])


def test_a_source_file_of_another_task_is_refused_in_one_sentence(data, coffee_file):
    with pytest.raises(data.UserError, match="holds coffee demos, not threading"):
        mimicgen.load_sources(coffee_file[0], "threading")
    with pytest.raises(data.UserError, match="no dataset at"):
        mimicgen.generate(mimicgen.Args(task="coffee", source="/nonexistent/source.hdf5", n=1))


def test_training_generates_a_missing_dataset_by_default(tmp_path, monkeypatch):
    import importlib
    training = importlib.import_module("05_train")
    made = []

    class Made(Exception):
        pass

    fake = lambda kind: lambda a, exist_ok=False: made.append((kind, a.task, a.n, a.out))
    monkeypatch.setattr(mimicgen, "generate", fake("generated"))
    monkeypatch.setattr(training.data, "collect", fake("scripted"))
    monkeypatch.setattr(training.data, "open_dataset", lambda p: (_ for _ in ()).throw(Made()))
    monkeypatch.chdir(tmp_path)                                     # no data/ here: both must be made
    for how in ("generated", "scripted"):
        args = training.with_paths(training.resolve(training.at_scale("course", demos_from=how)))
        with pytest.raises(Made):
            training.prepare(args)
    assert made == [("generated", "coffee", 100, "data/coffee.hdf5"), ("scripted", "coffee", 100, "data/coffee_scripted.hdf5")]
    with pytest.raises(training.UserError, match="unknown --demos-from"):
        training.resolve(training.at_scale("course", demos_from="human"))


def test_every_task_generates_from_the_calibrated_operators_sources_by_default(monkeypatch):
    """Every task's default sources are 10 of the operator model's at the pace calibrated on Square, the
    long tasks' too (the fixed operator fitted neither horizon, and the scripted expert stood in)."""
    data, made = mimicgen.data, []
    monkeypatch.setattr(data, "collect", lambda a, exist_ok=False: made.append(("scripted", a.task)))
    monkeypatch.setattr(mimicgen.teleop, "collect_sources", lambda a, exist_ok=False: made.append(
        ("teleoperated", a.task, a.n, a.operator, a.out)))
    for task in ("coffee", "kitchen", "coffee_preparation", "hammer_cleanup"):
        mimicgen.make_sources(task, f"data/{task}_source.hdf5")
    assert made == [("teleoperated", t, 10, "calibrated", f"data/{t}_source.hdf5")
                    for t in ("coffee", "kitchen", "coffee_preparation", "hammer_cleanup")]
    assert mimicgen.teleop.OPERATOR == mimicgen.teleop.OPERATORS["calibrated"] == mimicgen.teleop.operator(
        mimicgen.teleop.Args().operator)
