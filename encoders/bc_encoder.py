"""A frozen frame encoder for the course image mode, pretrained by behaviour cloning (docs/models.md).

The paper trains each image policy's frame encoder jointly with its planner and policy
(Sec. IV-B). On a 2-core CPU that costs seconds a step, so the course scale freezes one
encoder per dataset and trains every policy on its cached per-frame features (05's features
mode). The course default freezes the dataset's VIP embedder (encoders/vip.py), trained on the
agentview frames with VIP's temporal-distance objective: the hand camera's frames go through
an encoder that never saw one, and nothing in its objective is about control. On its features
the goal-conditioned Coffee image policy grasps the pod and never inserts it (time-I does).

This file is the alternative, `--image-encoder bc`: a frozen encoder whose training signal is
about control. It did not do better where it was measured (docs/models.md, "Which frozen
encoder"), so it is an option, not the default. It is the same
FrameEncoder (encoders/vip.py's four stride-2 convolutions), applied to both cameras as 03's
CameraEncoder applies it, with a small head that reads [both cameras' features, proprio]
and regresses the demonstrated action (mean squared error), on random-shift augmented frames
(pad 4, crop 84, as DrQ and robomimic's crop randomiser do). It sees what the paper's joint
training sees (frames, proprio, actions) and nothing privileged; after it the head is
dropped and the encoder is frozen for all ten definitions alike, so the comparison between
definitions stays fair.

    DEVIATION (`--image-encoder bc`): the encoder learns from the action loss
    of a goal-free behaviour-cloning head, once per dataset, instead of from each policy's own
    losses; it is then frozen.

Sections
  1. The configuration
  2. The behaviour-cloning net and its batches (random-shift augmentation)
  3. Training, cached beside the dataset (`<stem>.bc.pt`, keyed by the data and the settings)
  4. The features mode's frozen encoder and features, of either kind (bc, or VIP's: `--image-encoder frozen`)

Imports 01_data.py, 04_policy.py, encoders/vip.py; imported by 05_train.py and 08_multitask.py.
"""
import importlib
import os
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
from tqdm import tqdm

from common import artifacts
from encoders import vip

data = importlib.import_module("01_data")
PROPRIO_KEYS = importlib.import_module("04_policy").PROPRIO_KEYS     # what the policy reads beside the frames


# ============================================================================ 1. Configuration
@dataclass
class Args:
    """The behaviour-cloning pretraining of the course's frozen frame encoder (05's `--bc.*`)."""
    updates: int = 1500
    """gradient steps (named apart from 05's `steps`, which a run may extend)"""
    batch: int = 32
    """frames per camera per step"""
    lr: float = 1e-3
    """Adam's learning rate"""
    hidden: int = 256
    """the action head's width (two layers)"""
    shift: int = 4
    """random-shift augmentation: pad by this many pixels (edge-replicated), crop back to 84"""


# ============================================================================ 2. The net and its batches
class BCNet(nn.Module):
    """[each camera's frame -> FrameEncoder(dim)] + proprio -> MLP -> action (tanh, in [-1, 1])."""

    def __init__(self, dim, proprio_dim, action_dim, hidden):
        super().__init__()
        self.frame = vip.FrameEncoder(dim)                                   # one encoder, both cameras (03's)
        self.head = nn.Sequential(nn.Linear(2 * dim + proprio_dim, hidden), nn.ReLU(),
                                  nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, action_dim), nn.Tanh())

    def forward(self, frames, proprio):   # frames (B, C, 84, 84, 3) uint8, proprio (B, P)
        feats = self.frame(frames.flatten(0, 1)).view(len(frames), -1)      # (B, C dim)
        return self.head(torch.cat([feats, proprio], -1))


def random_shift(frames, pad, rng):
    """(N, 84, 84, 3) uint8 -> the same, each frame padded by `pad` (edge values) and cropped back
    at a random offset drawn from `rng`."""
    if pad == 0:
        return frames
    n, h, w, _ = frames.shape
    padded = F.pad(frames.permute(0, 3, 1, 2).float(), (pad,) * 4, mode="replicate").to(torch.uint8)
    dy, dx = rng.integers(0, 2 * pad + 1, size=(2, n))
    rows = torch.as_tensor(dy)[:, None] + torch.arange(h)                   # (N, h)
    cols = torch.as_tensor(dx)[:, None] + torch.arange(w)                   # (N, w)
    out = padded[torch.arange(n)[:, None, None, None], torch.arange(3)[None, :, None, None],
                 rows[:, None, :, None], cols[:, None, None, :]]            # (N, 3, h, w)
    return out.permute(0, 2, 3, 1)


def arrays(demos):
    """Flat training arrays of {demo: dict with obs (both cameras, proprio) and actions}."""
    cams = np.stack([np.concatenate([d["obs"][k] for d in demos.values()]) for k in data.IMAGE_KEYS], 1)
    stats = data.normalization_stats(demos, PROPRIO_KEYS)
    prop = np.concatenate([data.obs_vector(d["obs"], stats, PROPRIO_KEYS) for d in demos.values()])
    return {"frames": torch.as_tensor(cams), "proprio": torch.as_tensor(prop),
            "actions": torch.as_tensor(np.concatenate([d["actions"] for d in demos.values()]), dtype=torch.float32)}


def update(net, opt, a, cfg, rng, device="cpu"):
    """One Adam step on a random batch of the arrays `a`: mean squared action error; returns it."""
    idx = torch.as_tensor(rng.integers(len(a["actions"]), size=cfg.batch))
    c = a["frames"].shape[1]
    frames = random_shift(a["frames"][idx].flatten(0, 1), cfg.shift, rng).view(cfg.batch, c, 84, 84, 3)
    loss = F.mse_loss(net(frames.to(device), a["proprio"][idx].to(device)), a["actions"][idx].to(device))
    opt.zero_grad()
    loss.backward()
    opt.step()
    return loss.item()


def pretrain(demos, dim, cfg, seed=0, device="cpu"):
    """Train a BCNet on `demos` (cfg: Args); returns its FrameEncoder, in eval mode, and the losses."""
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    a = arrays(demos)
    net = BCNet(dim, a["proprio"].shape[1], a["actions"].shape[1], cfg.hidden).to(device)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr)
    losses = []
    bar = tqdm(range(cfg.updates), desc="BC-pretrained encoder", unit="step")
    for step in bar:
        losses.append(update(net, opt, a, cfg, rng, device))
        if step % 50 == 49:
            bar.set_postfix(mse=f"{np.mean(losses[-50:]):.4f}")
    return net.frame.eval(), losses


# ============================================================================ 3. Cached beside the dataset
def weights_path(dataset):
    return os.path.splitext(dataset)[0] + ".bc.pt"


def features_path(dataset):
    return os.path.splitext(dataset)[0] + ".bc.features.hdf5"


def fingerprint(dataset, dim, cfg, seed):
    """What a pretrained encoder depends on: the data's content and every setting."""
    return {"dataset": artifacts.fingerprint(dataset), "dim": dim, "seed": seed, **vars(cfg)}


def encoder_weights(dataset, demos, dim, cfg, seed=0, device="cpu"):
    """The FrameEncoder state_dict pretrained on `demos` (a callable: read only when training is
    needed), loaded from `<stem>.bc.pt` when it was made from the same data and settings, else
    trained and saved there. `dataset`: the file (or 08's manifest) the demos come from."""
    path, fp = weights_path(dataset), fingerprint(dataset, dim, cfg, seed)
    with artifacts.locked(path):
        if os.path.exists(path):
            got = artifacts.read(path, lambda p: torch.load(p, map_location="cpu", weights_only=True),
                                 "BC-pretrained encoder file")
            if got is not None and got.get("fingerprint") == fp:
                return got["encoder"]
        enc, losses = pretrain(demos() if callable(demos) else demos, dim, cfg, seed, device)
        weights = {k: v.cpu() for k, v in enc.state_dict().items()}
        artifacts.torch_save(path, {"encoder": weights, "fingerprint": fp, "losses": losses})
        print(f"wrote {path} (final action mse {np.mean(losses[-50:]):.4f})")
    return weights


def dataset_demos(dataset, split="train"):
    """A dataset's demos as pretraining reads them: both cameras, proprio, actions."""
    return data.load_demos(dataset, PROPRIO_KEYS + data.IMAGE_KEYS, split)


# ============================================================================ 4. The features mode's encoder, by kind
def frozen_weights(args, dataset):
    """The features mode's frozen FrameEncoder weights for a dataset (args: 05's configuration): pretrained by
    behaviour cloning on its training demos (bc, cached beside it), or its VIP embedder's (frozen; 05's `prepare`)."""
    if args.image_encoder == "bc":
        return encoder_weights(dataset, lambda: dataset_demos(dataset), args.subgoals.vip_dim, args.bc, args.seed,
                               args.device)
    return vip.load_weights(vip.weights_path(dataset))[0]


def features_cache(args, dataset):
    """Where a dataset's frozen features are cached: one file per kind of encoder."""
    return (features_path if args.image_encoder == "bc" else vip.features_path)(dataset)


def frozen_features(args, dataset, weights=None):
    """{demo: (T, C dim)}: every frame of both cameras through the frozen encoder (`weights`: a checkpoint's)."""
    weights = frozen_weights(args, dataset) if weights is None else weights
    return vip.features(dataset, weights, args.device, features_cache(args, dataset))
