"""encoders/bc_encoder.py: the random shift against a direct construction, pretraining that learns where a
blob is from pixels alone, and the cache that is reused for the same data and settings only."""
import numpy as np
import pytest
import torch

from encoders import bc_encoder


def test_random_shift_is_an_edge_padded_crop_at_the_drawn_offsets():
    rng = np.random.default_rng(3)
    frames = torch.as_tensor(rng.integers(0, 256, size=(5, 84, 84, 3)), dtype=torch.uint8)
    got = bc_encoder.random_shift(frames, 4, np.random.default_rng(7))
    dy, dx = np.random.default_rng(7).integers(0, 9, size=(2, 5))     # the same draws, made again
    padded = np.pad(frames.numpy(), ((0, 0), (4, 4), (4, 4), (0, 0)), mode="edge")
    want = np.stack([padded[i, dy[i]:dy[i] + 84, dx[i]:dx[i] + 84] for i in range(5)])
    np.testing.assert_array_equal(got.numpy(), want)
    assert got.dtype == torch.uint8
    assert bc_encoder.random_shift(frames, 0, rng) is frames


def blob_demos(n=48, seed=0):
    """One demo of n frames, each with a white 10x10 square at a random place on both cameras; the
    action's first two numbers are the square's position, scaled to [-0.8, 0.8]; proprio is noise."""
    rng = np.random.default_rng(seed)
    xy = rng.integers(8, 66, size=(n, 2))
    frames = np.zeros((n, 84, 84, 3), np.uint8)
    for i, (x, y) in enumerate(xy):
        frames[i, y:y + 10, x:x + 10] = 255
    actions = np.zeros((n, 7), np.float32)
    actions[:, :2] = (xy - 37) / 36
    obs = {"agentview_image": frames, "robot0_eye_in_hand_image": frames,
           "robot0_eef_pos": rng.normal(size=(n, 3)), "robot0_eef_quat": rng.normal(size=(n, 4)),
           "robot0_gripper_qpos": rng.normal(size=(n, 2))}
    return {"demo_0": {"obs": obs, "actions": actions}}


@pytest.mark.slow
def test_pretraining_learns_the_action_from_the_frames():
    torch.set_num_threads(1)
    cfg = bc_encoder.Args(updates=120, batch=16, lr=1e-3, shift=2)
    enc, losses = bc_encoder.pretrain(blob_demos(), 16, cfg)
    assert np.mean(losses[-15:]) < 0.5 * np.mean(losses[:15])          # only the frames say where the blob is
    assert not enc.training and isinstance(enc, bc_encoder.vip.FrameEncoder)


def test_the_cache_is_reused_for_the_same_data_and_settings_only(tmp_path, monkeypatch):
    import importlib
    data = importlib.import_module("01_data")
    path = str(tmp_path / "blob.hdf5")
    demos = blob_demos(12)
    ep = {**demos["demo_0"], "rewards": np.zeros(12, np.float32), "dones": np.eye(1, 12, 11)[0].astype(int),
          "states": np.zeros((12, 3)), "model_file": "<mujoco/>", "signals": {}, "plan": [], "success": True}
    data.write_dataset(path, [ep], {"env_name": "Coffee_D0"}, valid_frac=0)
    calls = []
    real = bc_encoder.pretrain
    monkeypatch.setattr(bc_encoder, "pretrain", lambda *a, **k: calls.append(1) or real(*a, **k))
    cfg = bc_encoder.Args(updates=2, batch=4)
    w1 = bc_encoder.encoder_weights(path, lambda: demos, 8, cfg)
    w2 = bc_encoder.encoder_weights(path, lambda: pytest.fail("the cached encoder should be read"), 8, cfg)
    assert len(calls) == 1 and all(torch.equal(w1[k], w2[k]) for k in w1)
    bc_encoder.encoder_weights(path, lambda: demos, 8, bc_encoder.Args(updates=3, batch=4))   # other settings
    assert len(calls) == 2
