"""Fig. 4(a) in simulation: each definition's predicted subgoal for one state, as an image, next to
the real future frame it stands for (paper Fig. 4(a), Sec. V-B).

    python -m paper.fig4 --task coffee [--demo 0] [--at 0.3]   # -> docs/fig4a_coffee.png

The course image planners (05_train.py, `--image-encoder frozen`) predict a subgoal's frozen VIP
features, not its pixels (docs/models.md). To see a prediction, this file learns the way back:
an *inversion decoder* (03's transposed-conv ImageDecoder) trained once per dataset to turn an
agentview feature vector into the agentview frame it came from (mean squared error on the
training split's frames; cached as `<stem>.inverse.pt`). Each row of the figure is one
definition's trained planner (its run folder's checkpoint), at one state s_t of a validation
demo with that demo's goal g (the last stored frame, as in training):

    s_t | the real subgoal frame(s) g(s_t) (the labels) | the inversion of the real subgoal's
    features (the best the decoder can show) | the inversion of the planner's prediction
    (the prior's top mode, as a rollout acts)

DEVIATION: the paper's planner decodes frames itself (with a GAN); here the picture of a
prediction passes through a second, separately trained network, whose own blur the third
column shows. A definition whose run is missing is trained first (`06_eval.py` would train
the same run).

Imports 01_data.py, 02_subgoals.py, 03_cvae.py, 05_train.py, 06_eval.py, encoders/vip.py.
"""
import importlib
import os
from dataclasses import dataclass

import numpy as np
import torch
from tqdm import tqdm

import tasks
from common import artifacts, cli
from encoders import bc_encoder, vip

data = importlib.import_module("01_data")
subgoals = importlib.import_module("02_subgoals")
cvae = importlib.import_module("03_cvae")
training = importlib.import_module("05_train")
evaluation = importlib.import_module("06_eval")
DEFINITIONS = ["goal", "time-1", "time-2", "visual-1", "visual-2", "language-1"]   # one planner each (Fig. 4(a))


@dataclass
class Args:
    """Fig. 4(a): every definition's predicted subgoal for one state, decoded, beside the real one."""
    task: str = "coffee"
    """task (its course image runs are used, trained first where missing)"""
    policies: str = ",".join(DEFINITIONS[1:])
    """comma-separated policies, one row each (duals give two subgoals)"""
    demo: cli.Natural = 0
    """which validation demo"""
    at: float = 0.3
    """the state: this fraction of the demo's length"""
    inverse_steps: cli.Count = 3000
    """inversion decoder training steps"""
    out: str = ""
    """figure path (default docs/fig4a_<task>.png)"""
    seed: cli.Natural = 0
    """seed of the inversion decoder's training"""
    threads: cli.Natural = 0
    """the torch thread count the runs were trained with (part of a run's identity, docs/scales.md)"""


# ============================================================================ 1. The inversion decoder
def agentview(features):
    """The agentview camera's part of a (..., C dim) features vector (data.IMAGE_KEYS order)."""
    return features[..., :features.shape[-1] // len(data.IMAGE_KEYS)]


# DEVIATION: the paper's planner decodes frames itself; the frozen-feature planner's predictions are
# drawn through this second network, fitted after the fact (its blur is its own, not the planner's)
def train_inverse(frames, feats, steps, seed=0, batch=32):
    """ImageDecoder(dim -> one 84x84 frame) fitted to frames (N, 84, 84, 3) uint8 from feats (N, dim)."""
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    dec = cvae.ImageDecoder(feats.shape[1], 1)
    opt = torch.optim.Adam(dec.parameters(), lr=1e-3)
    mu, sd = feats.mean(0), feats.std(0) + 1e-6
    x = torch.as_tensor((feats - mu) / sd, dtype=torch.float32)           # (N, dim), normalised
    for _ in tqdm(range(steps), desc="inversion decoder", unit="step"):
        r = rng.integers(len(x), size=batch)
        # mean squared error between the decoded frame (B, 84, 84, 3) and the real one, both in [0, 1]
        loss = ((dec(x[r])[:, 0] - torch.as_tensor(frames[r]).float() / 255) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    return {"decoder": dec.state_dict(), "mean": mu.tolist(), "std": sd.tolist(), "steps": steps, "seed": seed}


def inverse(dataset, weights, steps, seed=0, cache=None):
    """The dataset's inversion decoder for the encoder `weights`: loaded if it was trained on
    this dataset, encoder and settings, else trained and saved (`<stem>.inverse.pt`)."""
    path = os.path.splitext(dataset)[0] + ".inverse.pt"
    fp = {"dataset": artifacts.fingerprint(dataset), "encoder": vip.weights_digest(weights), "steps": steps, "seed": seed}
    with artifacts.locked(path):
        got = artifacts.read(path, lambda p: torch.load(p, weights_only=True), "inversion decoder")
        if got is None or got["fingerprint"] != fp:
            feats = vip.features(dataset, weights, path=cache)   # cache: the encoder kind's features file
            demos = data.load_demos(dataset, [vip.CAMERA], "train")
            frames = np.concatenate([d["obs"][vip.CAMERA] for d in demos.values()])
            got = {**train_inverse(frames, agentview(np.concatenate([feats[n] for n in demos])), steps, seed),
                   "fingerprint": fp}
            artifacts.torch_save(path, got)
    return inverse_fn(got)


def inverse_fn(got):
    """A trained inversion decoder (`train_inverse`'s dict) as: features (C dim,) -> agentview frame
    (84, 84, 3) in [0, 1]."""
    dec = cvae.ImageDecoder(len(got["mean"]), 1)
    dec.load_state_dict(got["decoder"])
    dec.eval()
    mu, sd = np.array(got["mean"], np.float32), np.array(got["std"], np.float32)
    return lambda f: dec(torch.as_tensor((agentview(f) - mu) / sd, dtype=torch.float32)[None])[0, 0].detach().numpy()


# ============================================================================ 2. The figure
def checkpoint(task, policy, threads=0):
    """A definition's course image run (trained first if missing: the run 06_eval.py would make)."""
    return training.train(training.resolve(training.at_scale("course", task=task, obs="image", policy=policy,
                                                             threads=threads, resume=True)))


@torch.no_grad()
def panels(agent, demo, t, decode):
    """For one trained agent at step t of a demo: [(title, frame (84, 84, 3) in [0, 1]), ...]."""
    ob = lambda k: {key: v[k] for key, v in demo["obs"].items()}
    T = len(demo["actions"])
    agent.reset(ob(T - 1))                                       # the goal: the demo's last stored frame
    x, _ = agent.inputs(ob(t))
    _, pred = agent.models["planner"].plan(x[None], agent.g[None])   # (1, n_sub, C dim), normalised
    st = agent.stats[vip.FEATURES]
    raw = lambda v: np.asarray(v, np.float32) * st["std"] + st["mean"]
    idx = subgoals.load_labels(agent.args.dataset, agent.parts)[demo["name"]][t]   # (n_sub,) frame indices
    out = []
    for j, part in enumerate(agent.parts):
        real = demo["obs"][vip.CAMERA][idx[j]]
        real_f = raw(agent.inputs(ob(idx[j]))[0].numpy())
        out += [(f"{part}: real g(s_t) = frame {idx[j]}", real / 255.0),
                (f"{part}: inverted real features", decode(real_f)),
                (f"{part}: predicted (decoded)", decode(raw(pred[0, j].numpy())))]
    return out


def figure(args):
    task, rows = tasks.resolve(args.task), []
    for policy in [subgoals.canonical(p) for p in args.policies.split(",")]:
        agent = evaluation.Agent(checkpoint(task, policy, args.threads))
        if agent.mode != "features" or not agent.parts:
            raise data.UserError(f"{policy}: the figure needs a course image run with a planner (frozen features).")
        rows.append((policy, agent))
    dataset = rows[0][1].args.dataset
    agent = rows[0][1]
    decode = inverse(dataset, agent.models["frames"].frame.state_dict(), args.inverse_steps, args.seed,
                     bc_encoder.features_cache(agent.args, dataset))
    demos = data.load_demos(dataset, data.LOW_DIM_KEYS + data.IMAGE_KEYS, "valid") or \
        data.load_demos(dataset, data.LOW_DIM_KEYS + data.IMAGE_KEYS, "train")
    name = sorted(demos, key=data.demo_sort_key)[min(args.demo, len(demos) - 1)]
    demo = {**demos[name], "name": name}
    t = int(args.at * (len(demo["actions"]) - 1))
    plt = artifacts.pyplot()
    grid = [[("s_t (step %d)" % t, demo["obs"][vip.CAMERA][t] / 255.0)] + panels(agent, demo, t, decode)
            for _, agent in rows]
    cols = max(len(g) for g in grid)
    fig, axes = plt.subplots(len(grid), cols, figsize=(1.9 * cols, 2.1 * len(grid)), squeeze=False)
    for r, ((policy, _), row) in enumerate(zip(rows, grid)):
        for c in range(cols):
            ax = axes[r, c]
            ax.axis("off")
            if c < len(row):
                ax.imshow(np.clip(row[c][1][::-1], 0, 1))             # frames are stored upside down
                ax.set_title(row[c][0], fontsize=6)
        axes[r, 0].text(-8, 42, policy, rotation=90, va="center", ha="right", fontsize=8)
    fig.suptitle(f"{task} {name}: predicted subgoals (decoded through the inversion decoder) vs real", fontsize=8)
    fig.tight_layout()
    out = args.out or os.path.join("docs", f"fig4a_{task}.png")
    artifacts.save_figure(fig, out, 120)
    return out


if __name__ == "__main__":
    cli.run(figure, Args)
