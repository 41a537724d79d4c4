"""The frame embedder of the visual subgoals (paper Sec. IV-A, IV-B): frames, a VIP-trained encoder.

Visual-I and visual-II (02_subgoals.py) run UVD on an embedding of each demo's agentview
frames, and the image planner's shared encoder (03_cvae.py) starts from the same
encoder. This file gives both what they need, for any dataset:

- **Frames.** An image dataset stores them. A state-only dataset (the paper's state rows)
  stores the MuJoCo state of every step instead, so its frames are rendered by replaying
  those states, once, and cached beside the dataset (`<stem>.frames.hdf5`; a render killed
  midway resumes from the demos it finished, kept in `<stem>.frames.journal/`). The visual
  subgoals of a state row are then the paper's: chosen on frames, not on the state vector.
- **The encoder.** VIP (Ma et al. 2023) trained on the dataset's own frames, cached beside
  the dataset (`<stem>.vip.pt`) with the fingerprint of what it was trained on.
- **Frozen features** (the course image mode of 05_train.py, docs/models.md): every stored
  frame of both cameras through that encoder, once, cached beside the dataset
  (`<stem>.features.hdf5`), so that an image training step costs about what a state step does.

Sections
  1. Frames: stored, or rendered from the stored states (worker processes, cached); an image
     dataset made from a state one (`add_frames`)
  2. The encoder: four stride-2 convolutions, and the VIP objective
  3. Training and loading (cached), embedding
  4. Frozen per-frame features of both cameras (cached)

Imports 01_data.py, common/trial_goals.py (a code digest); imported by 02_subgoals.py (and through it by 03_cvae.py
and 05_train.py).
"""
import functools
import hashlib
import importlib
import json
import multiprocessing as mp
import os
import shutil

import h5py
import numpy as np
import torch
import torch.nn as nn
from tqdm import tqdm

import tasks
from common import artifacts, trial_goals

data = importlib.import_module("01_data")
CAMERA = "agentview_image"        # the camera UVD and VIP see (Sec. IV-A: visual subgoals)


# ============================================================================ 1. Frames
def frames_path(dataset):
    return os.path.splitext(dataset)[0] + ".frames.hdf5"


def has_frames(dataset):
    with data.open_dataset(dataset) as f:
        return CAMERA in f["data"][data.check_layout(f)[0]]["obs"]


def _render_env(task, size):
    """This worker's image env of `task` (made once, then reused by every demo it renders)."""
    if (task, size) not in _RENDER:
        _RENDER[(task, size)] = tasks.make(task, use_camera_obs=True, camera_size=size)
        _RENDER[(task, size)].reset()
    return _RENDER[(task, size)]


def _render_demo(job):
    """Worker: one demo's agentview frames, rendered from its stored states. The task's
    step() makes an observation a pure function of the state (tasks/base.py), so these
    equal the frames an image collection stores for the same states."""
    task, size, states, model_file = job
    env = _render_env(task, size)
    if model_file and model_file != _RENDER.get("model"):
        env.reset_from_xml_string(model_file)
        _RENDER["model"] = model_file
    out = np.empty((len(states), size, size, 3), np.uint8)
    for t, s in enumerate(states):
        env.sim.set_state_from_flattened(s)
        env.sim.forward()
        out[t] = env.sim.render(camera_name=CAMERA[: -len("_image")], width=size, height=size)
    return out


_RENDER = {}


def render_frames(dataset, names, journal, workers=2, size=84):
    """{demo: (T, size, size, 3) uint8} agentview frames rendered by replaying the stored states.
    Each finished demo is kept in the `journal` folder (artifacts.Journal), so a render killed
    midway (a thousand demos took 82 min on two render processes) resumes where it stopped."""
    with data.open_dataset(dataset) as f:
        a = data.env_args(f)
        task = a.get("task") or a["env_name"]
        jobs = [(task, size, f["data"][n]["states"][()], data.load_demo(f, n, [])["model_file"]) for n in names]
    code = trial_goals.code_digest([_render_demo, _render_env], size)          # the render path
    journal = artifacts.Journal(journal, {"dataset": artifacts.fingerprint(dataset), "code": code, "demos": list(names)})
    if journal.found:
        print(f"resuming: {journal.found} of {len(jobs)} demos' frames in {journal.folder}")
    run, items = functools.partial(journal.run, _render_demo), list(enumerate(jobs))
    bar = dict(total=len(jobs), desc="render frames from states", unit="demo")
    if workers > 1:
        with mp.get_context("spawn").Pool(workers) as pool:
            out = list(tqdm(pool.imap(run, items), **bar))
    else:
        out = list(tqdm(map(run, items), **bar))
        _RENDER.clear()
    return dict(zip(names, out))


def frames(dataset, names, workers=2):
    """{demo: (T, 84, 84, 3) uint8}: the stored agentview frames, or, for a state-only
    dataset, frames rendered from its states (rendered once, then read from the cache)."""
    if has_frames(dataset):
        demos = data.load_demos(dataset, [CAMERA], "all")
        return {n: demos[n]["obs"][CAMERA] for n in names}
    path, fp = frames_path(dataset), artifacts.fingerprint(dataset)

    def reader(p):
        with h5py.File(p, "r") as f:
            if f.attrs["dataset"] != fp or any(n not in f[CAMERA] for n in names):
                return None
            return {n: f[f"{CAMERA}/{n}"][()] for n in names}
    with artifacts.locked(path):
        got = artifacts.read(path, reader, "rendered-frames cache")
        if got is None:
            journal = os.path.splitext(path)[0] + ".journal"          # <stem>.frames.journal/: the demos rendered so far
            got = render_frames(dataset, names, journal, workers)
            tmp = path + ".partial"
            artifacts.room_for(tmp, sum(x.nbytes for x in got.values()))
            with h5py.File(tmp, "w") as f:
                f.attrs["dataset"] = fp
                for n, x in got.items():
                    f.create_dataset(f"{CAMERA}/{n}", data=x, **data.frame_storage(x))
            os.replace(tmp, path)
            shutil.rmtree(journal, ignore_errors=True)
            print(f"wrote {path} ({sum(len(x) for x in got.values())} frames rendered from the stored states)")
    return got


def _render_cameras(job):
    """Worker: one demo's frames of both cameras (data.IMAGE_KEYS), rendered at its stored states
    in an image env, and that env's model XML (the image env's: its fast-frames setting included)."""
    task, size, states, model_file = job
    env = _render_env(task, size)
    data.reset_to(env, states[0], model_file)
    _RENDER["model"] = model_file
    out = {k: np.empty((len(states), size, size, 3), np.uint8) for k in data.IMAGE_KEYS}
    for t, s in enumerate(states):
        obs = data.reset_to(env, s)
        for k in data.IMAGE_KEYS:
            out[k][t] = obs[k]
    return out, env.sim.model.get_xml()


def add_frames(source, out, workers=2, size=84):
    """An image dataset made from a state-only one: a copy of `source` (its demos, masks and attributes)
    with both cameras' frames rendered at its stored states, as an image collection or generation of
    the same episodes stores them (the states are the same, since rendering does not touch the
    physics; the frames differ in under 0.1% of their pixels, docs/data.md). A generated file's failed
    attempts, which no policy reads, are left out, and so not rendered. Made under the output's lock
    (a second maker waits, then finds it made); each finished demo is journaled (`<out>.frames/`), so
    a killed run resumes."""
    with data.open_dataset(source) as f:
        a = data.env_args(f)
        failed = data.masks(f).get("failed", [])
        names = [n for n in sorted(f["data"], key=data.demo_sort_key) if n not in failed]
        jobs = [((a.get("task") or a["env_name"]), size, f["data"][n]["states"][()], f["data"][n].attrs["model_file"])
                for n in names]
    artifacts.write_once(out, lambda: _write_with_frames(source, out, failed, dict(zip(names, jobs)), workers, size),
                         exist_ok=True)
    return out


def _write_with_frames(source, out, failed, jobs, workers, size):
    """add_frames' file: the source copied to `<out>.partial`, its failed demos dropped, each kept demo's
    frames rendered (in `workers` processes, journaled) and written, the attributes updated, renamed."""
    code = trial_goals.code_digest([_render_cameras, _render_env, data.reset_to], size)   # all the render path
    journal = artifacts.Journal(out + ".frames", {"source": artifacts.fingerprint(source), "code": code, "demos": list(jobs)})
    if journal.found:
        print(f"resuming: {journal.found} demos' frames in {journal.folder}")
    tmp, pool, done = out + ".partial", mp.get_context("spawn").Pool(workers) if workers > 1 else None, False
    shutil.copyfile(source, tmp)
    try:
        with h5py.File(tmp, "a") as f:
            for n in failed:
                del f["data"][n]
            if "mask" in f and "failed" in f["mask"]:
                del f["mask/failed"]
                f.create_dataset("mask/failed", data=np.array([], dtype="S"))
            f["data"].attrs["total"] = sum(len(j[2]) for j in jobs.values())
            run = functools.partial(journal.run, _render_cameras)
            results = (pool.imap if pool else map)(run, enumerate(jobs.values()))
            for n, (frames, xml) in tqdm(zip(jobs, results), total=len(jobs), desc="render both cameras", unit="demo"):
                artifacts.room_for(tmp, sum(x.nbytes for x in frames.values()))
                for k, x in frames.items():                                  # (T, 84, 84, 3) uint8, as collect writes
                    f["data"][n].create_dataset(f"obs/{k}", data=x, **data.frame_storage(x))
                f["data"][n].attrs["model_file"] = xml
            env_args = json.loads(f["data"].attrs["env_args"])
            env_args["env_kwargs"] = {**env_args.get("env_kwargs", {}), "use_camera_obs": True,
                                      "camera_heights": size, "camera_widths": size}
            f["data"].attrs["env_args"] = json.dumps(env_args)
            if "mimicgen" in f["data"].attrs:               # a generated file's record says it has images now
                f["data"].attrs["mimicgen"] = json.dumps({**json.loads(f["data"].attrs["mimicgen"]), "images": True})
            f["data"].attrs["frames_from"] = json.dumps({"source": os.path.basename(source), "failed_left_out": len(failed),
                                                         "fingerprint": artifacts.fingerprint(source)})
        os.replace(tmp, out)
        done = True
    finally:
        if pool:
            (pool.close if done else pool.terminate)(), pool.join()
        _RENDER.clear()
        if os.path.exists(tmp):
            os.remove(tmp)
    shutil.rmtree(journal.folder, ignore_errors=True)
    print(f"wrote {out} ({len(jobs)} demos, both cameras rendered from {source}'s states)")


# ============================================================================ 2. Encoder and VIP loss
class FrameEncoder(nn.Module):
    """(B, 84, 84, 3) uint8 frames -> (B, dim) embeddings: four stride-2 convs + a linear."""

    def __init__(self, dim):
        super().__init__()
        self.net = nn.Sequential(
            nn.Conv2d(3, 32, 5, 2, 2), nn.ReLU(),      # (B, 32, 42, 42)
            nn.Conv2d(32, 64, 3, 2, 1), nn.ReLU(),     # (B, 64, 21, 21)
            nn.Conv2d(64, 64, 3, 2, 1), nn.ReLU(),     # (B, 64, 11, 11)
            nn.Conv2d(64, 64, 3, 2, 1), nn.ReLU(),     # (B, 64, 6, 6)
            nn.Flatten(), nn.Linear(64 * 6 * 6, dim))

    def forward(self, x):
        return self.net(x.permute(0, 3, 1, 2).float() / 255.0 - 0.5)


def vip_loss(phi_0, phi_t, phi_t1, phi_g, gamma, r=-1.0):
    """VIP (Ma et al. 2023) with V(o, g) = -||phi(o) - phi(g)||:
    L = (1 - gamma) E[-V(o_0, g)] + log E[exp(-(r + gamma V(o_{t+1}, g) - V(o_t, g)))]."""
    V = lambda a, b: -torch.linalg.norm(a - b, dim=-1)                       # (B,)
    term1 = (1 - gamma) * (-V(phi_0, phi_g)).mean()
    x = -(r + gamma * V(phi_t1, phi_g) - V(phi_t, phi_g))                    # (B,)
    term2 = torch.logsumexp(x, 0) - np.log(len(x))                           # log mean exp
    return term1 + term2


# ============================================================================ 3. Training, loading, embedding
def train_vip(frames_, cfg, device="cpu"):
    """Train a FrameEncoder with the VIP objective on a dataset's agentview frames
    (cfg: 02_subgoals.Args). Each sample: one demo, a start s, a step t in [s, e), t+1,
    and an end e > t (docs/subgoals.md).
    DEVIATION: VIP's official weights (ResNet-50 on Ego4D) cannot be downloaded here."""
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    enc = FrameEncoder(cfg.vip_dim).to(device)
    opt = torch.optim.Adam(enc.parameters(), lr=cfg.vip_lr)
    names = list(frames_)
    batch = cfg.vip_batch
    for _ in tqdm(range(cfg.vip_steps), desc="VIP embedder", unit="step"):
        picks = []
        for _ in range(batch):
            f = frames_[names[rng.integers(len(names))]]
            s, e = sorted(rng.choice(len(f), 2, replace=False))
            t = rng.integers(s, e)
            picks.append((f, s, t, t + 1, e))
        ims = [torch.as_tensor(np.stack([p[0][p[k]] for p in picks])).to(device) for k in (1, 2, 3, 4)]
        phi = enc(torch.cat(ims))                                            # (4B, dim)
        loss = vip_loss(*phi.split(batch), cfg.vip_gamma)
        opt.zero_grad()
        loss.backward()
        opt.step()
    return enc.eval()


def weights_path(dataset):
    return os.path.splitext(dataset)[0] + ".vip.pt"


def vip_fingerprint(dataset, cfg):
    """What a trained encoder depends on: the dataset's content and the VIP settings."""
    return {"dataset": artifacts.fingerprint(dataset), "dim": cfg.vip_dim, "steps": cfg.vip_steps,
            "batch": cfg.vip_batch, "lr": cfg.vip_lr, "gamma": cfg.vip_gamma, "seed": cfg.seed}


def load_weights(path):
    """A FrameEncoder state_dict from `path`: ours ({"encoder", "fingerprint"}) or a bare state_dict."""
    got = artifacts.read(path, lambda p: torch.load(p, map_location="cpu", weights_only=True), "FrameEncoder weights file")
    if got is None:
        raise data.UserError(f"no embedder weights at {path}; pass vip, state, auto or a FrameEncoder state_dict file.")
    return got.get("encoder", got), got.get("fingerprint")


def encoder(dataset, frames_, cfg, device="cpu"):
    """The dataset's VIP encoder: loaded from `<stem>.vip.pt` if it was trained on this
    dataset with these settings, else trained on `frames_` and saved there."""
    path, fp = weights_path(dataset), vip_fingerprint(dataset, cfg)
    enc = FrameEncoder(cfg.vip_dim)
    with artifacts.locked(path):
        weights, made_from = load_weights(path) if os.path.exists(path) else (None, None)
        if made_from == fp:
            enc.load_state_dict(weights)
            return enc.to(device).eval()
        enc = train_vip(frames_() if callable(frames_) else frames_, cfg, device)   # a callable: read only if needed
        artifacts.torch_save(path, {"encoder": enc.state_dict(), "fingerprint": fp})
    return enc


@torch.no_grad()
def embed_frames(enc, frames_, device="cpu", chunk=256):
    return np.concatenate([enc(torch.as_tensor(frames_[i:i + chunk]).to(device)).cpu().numpy()
                           for i in range(0, len(frames_), chunk)])


# ============================================================================ 4. Frozen features
FEATURES = "image_features"      # the obs key the features take in 05's arrays (both cameras, data.IMAGE_KEYS order)


def features_path(dataset):
    return os.path.splitext(dataset)[0] + ".features.hdf5"


@torch.no_grad()
def camera_features(enc, frames_by_camera, device="cpu"):
    """(T, C dim) float32 features of one demo: each camera's frames (C arrays (T, 84, 84, 3) uint8,
    data.IMAGE_KEYS order) through the FrameEncoder `enc`, side by side, as 03's CameraEncoder puts them."""
    return np.concatenate([embed_frames(enc, f, device) for f in frames_by_camera], 1).astype(np.float32)


def weights_digest(weights):
    """A short hash of a state_dict's names and values: which encoder made a features cache."""
    h = hashlib.sha256()
    for k in sorted(weights):
        h.update(k.encode())
        h.update(weights[k].detach().cpu().numpy().tobytes())
    return h.hexdigest()[:16]


def features(dataset, weights, device="cpu", path=None):
    """{demo: (T, C dim) float32}: every stored frame of every camera through the frozen encoder
    with these FrameEncoder `weights` (05 uses the dataset's VIP ones); computed once per dataset
    and encoder, then read from `path` (default `<stem>.features.hdf5`; 08's shared encoder: its own)."""
    enc = FrameEncoder(weights["net.9.weight"].shape[0])
    enc.load_state_dict(weights)
    enc = enc.to(device).eval()
    path = path or features_path(dataset)
    fp = json.dumps({"dataset": artifacts.fingerprint(dataset), "encoder": weights_digest(weights)})

    def reader(p):
        with h5py.File(p, "r") as f:
            return {n: f[n][()] for n in f} if f.attrs["fingerprint"] == fp else None
    with artifacts.locked(path):
        got = artifacts.read(path, reader, "frozen-features cache")
        if got is None:
            with data.open_dataset(dataset) as f:
                names = data.check_layout(f)
                if any(k not in f["data"][names[0]]["obs"] for k in data.IMAGE_KEYS):
                    raise data.UserError(f"{dataset} stores no {' and '.join(data.IMAGE_KEYS)} frames; image "
                                         f"observations need an image dataset (`01_data.py collect --images`).")
                got = {n: camera_features(enc, [f["data"][n]["obs"][k][()] for k in data.IMAGE_KEYS], device)
                       for n in tqdm(names, desc="frozen features", unit="demo")}
            tmp = path + ".partial"
            artifacts.room_for(tmp, sum(x.nbytes for x in got.values()))
            with h5py.File(tmp, "w") as f:
                f.attrs["fingerprint"] = fp
                for n, x in got.items():
                    f.create_dataset(n, data=x)
            os.replace(tmp, path)
            print(f"wrote {path} ({sum(len(x) for x in got.values())} frames x {len(data.IMAGE_KEYS)} cameras)")
    return got
