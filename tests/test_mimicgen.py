"""mimicgen.py: the object-centric pose transform against hand-built rigid motions and a round
trip; interpolation; MimicGen's segmentation on hand-made signals."""
import numpy as np
import pytest

import mimicgen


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
