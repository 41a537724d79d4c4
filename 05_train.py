"""05 - Joint training of the subgoal planner and the action policy (paper Sec. IV-B, Fig. 1).

"The labeled subgoals and expert action are used to train the subgoal planner and action
policy jointly": on every batch of length-10 windows the planner (03_cvae.py) encodes
each step's labelled subgoal(s) into a posterior latent l_t, the policy (04_policy.py)
reads [observation, l_t] and scores the demonstrated action, and one optimiser follows

    L = L_policy (action NLL) + L_planner (Eq. 11: -log p(g(s_t) | l_t, s_t, g) + beta KL)
        [+ lambda_GAN L_GAN + lambda_VIP L_VIP, image modality]

with the policy's gradient flowing into the posterior (DESIGN.md 5). The goal-conditioned
baseline has no planner: its policy reads the goal. At rollout (`Agent`) the latent comes
from the prior, re-planned every step.

Sections
  1. Sizes per scale, and the ten policy names (DESIGN.md 1b)
  2. Preparation: collect the dataset and label subgoals when missing
  3. Training arrays and batches (flat arrays, one gather per batch)
  4. Models and the joint loss
  5. Checkpoints (state_dicts + plain dicts, atomic), the loss guard, logs and plot
  6. The training loop (`--resume` continues bit for bit)
  7. Agent: a checkpoint as a policy for rollouts (used by 06_eval.py)

Run
  python 05_train.py --task coffee --obs state --policy pds-l1   # course scale, ~7.5 min on 2 cores
  -> runs/coffee/state/pds-l1/{checkpoint.pt, losses.csv, losses.png}

Imports 01_data.py, 02_subgoals.py, 03_cvae.py, 04_policy.py; imported by 06_eval.py.
"""
import csv
import dataclasses
import importlib
import os
import signal
import sys
import time
from dataclasses import dataclass

import numpy as np
import torch
from tqdm import tqdm

D = importlib.import_module("01_data")
S = importlib.import_module("02_subgoals")
C = importlib.import_module("03_cvae")
P = importlib.import_module("04_policy")


@dataclass
class Args:
    task: str = "coffee"
    """task name (DESIGN.md 1b)"""
    obs: str = "state"
    """state | image"""
    policy: str = "pds-l1"
    """goal, time-1, time-2, visual-1, visual-2, language-1, pds-t2, pds-v1, pds-v2, pds-l1 (paper spellings too)"""
    scale: str = "course"
    """course (a 2-core laptop) | paper (the paper's sizes)"""
    steps: int = 0
    """gradient steps (0: the scale's default)"""
    demos: int = 0
    """demos to collect when the dataset is missing (0: the scale's default)"""
    dataset: str = ""
    """dataset path (default data/<task>.hdf5, data/<task>_image.hdf5 for images)"""
    run: str = ""
    """run folder (default runs/<task>/<obs>/<policy>)"""
    resume: bool = False
    """continue from the run folder's checkpoint"""
    lr: float = 0.0
    """Adam learning rate (0: the scale's default)"""
    beta: float = 1.0
    """maximum KL weight of the cyclical schedule (Eq. 11)"""
    gan_weight: float = 0.0
    """patch-GAN weight on the decoded subgoal frames (image obs; 0 turns it off)"""
    vip_weight: float = 1.0
    """VIP loss weight on the planner's frame embedding for time-I policies (image obs)"""
    ckpt_every: int = 500
    """steps between checkpoints"""
    log_every: int = 50
    """steps between rows of losses.csv"""
    workers: int = 2
    """worker processes when the dataset has to be collected"""
    seed: int = 0
    """seed for initialisation, batches and collection"""
    device: str = "cpu"
    """cpu | cuda"""
    kill_at: int = 0
    """testing aid: die abruptly (no clean-up) when this step starts; 0 never"""


# ============================================================================ 1. Sizes
SCALES = {
    # course: finishes on 2 CPU cores (DESIGN.md 8). paper: robomimic's BC-RNN-GMM sizes, 64-d latent.
    "course": dict(hidden=256, image_hidden=400, layers=2, planner_hidden=(256, 256), latent=64,
                   steps=5000, lr=1e-3, batch=100, image_batch=16, demos=100),
    "paper": dict(hidden=400, image_hidden=1000, layers=2, planner_hidden=(300, 400), latent=64,
                  steps=100_000, lr=1e-4, batch=100, image_batch=16, demos=1000),
}
POLICIES = S.SINGLE + list(S.DUAL)


class TrainingError(Exception):
    """A run that cannot go on (message says why and what is kept)."""


def resolve(args):
    """Canonical names, default paths and the scale's sizes; clear errors for bad names."""
    import tasks
    task = tasks.resolve(args.task)
    policy = S.canonical(args.policy)
    if args.obs not in ("state", "image"):
        raise KeyError(f"unknown observation modality {args.obs!r}; choose state or image")
    if args.scale not in SCALES:
        raise KeyError(f"unknown scale {args.scale!r}; choose course or paper")
    sc = SCALES[args.scale]
    return dataclasses.replace(
        args, task=task, policy=policy,
        steps=args.steps or sc["steps"], lr=args.lr or sc["lr"], demos=args.demos or sc["demos"],
        dataset=args.dataset or os.path.join("data", f"{task}{'_image' if args.obs == 'image' else ''}.hdf5"),
        run=args.run or os.path.join("runs", task, args.obs, policy))


# ============================================================================ 2. Preparation
def prepare(args):
    """Collect the dataset and label its subgoals if either is missing (progress bars)."""
    if not os.path.exists(args.dataset):
        print(f"{args.dataset} is missing: collecting {args.demos} demos")
        D.collect(D.Args(task=args.task, n=args.demos, images=args.obs == "image",
                         workers=args.workers, seed=args.seed, out=args.dataset))
    with D.open_dataset(args.dataset) as f:
        import tasks
        name = D.env_args(f).get("task") or D.env_args(f)["env_name"]
        if tasks.resolve(name) != args.task:
            raise D.DataError(f"{args.dataset} holds {name}, not {args.task}; pass --dataset or --task to match.")
    if not os.path.exists(S.sidecar_path(args.dataset)):   # labels made by hand with other options are kept
        S.label(args.dataset, S.Args(dataset=args.dataset, seed=args.seed, device=args.device))


# ============================================================================ 3. Training arrays
def load_arrays(args, split="train", stats=None):
    """Flat (N, ...) arrays over a split's steps: x (normalised low-dim obs), proprio, frames,
    actions, sub_rows (N, n_sub) and goal_row (N,), plus the window index."""
    image = args.obs == "image"
    keys = D.LOW_DIM_KEYS + (D.IMAGE_KEYS if image else [])
    demos = D.load_demos(args.dataset, keys, split)
    if not demos:
        return None, stats
    labels = S.load_labels(args.dataset, "time-1" if args.policy == "goal" else args.policy)
    stats = stats or D.normalization_stats(demos, D.LOW_DIM_KEYS)
    x, sub_rows, goal_row = C.subgoal_arrays(demos, labels, stats, D.LOW_DIM_KEYS)
    seq = D.SequenceDataset(demos, P.PROPRIO_KEYS + (D.IMAGE_KEYS if image else []), 10)
    arrays = {"x": x, "sub_rows": sub_rows, "goal_row": goal_row, "actions": seq.arrays["actions"],
              "proprio": D.obs_vector(seq.arrays, stats, P.PROPRIO_KEYS),
              "first_row": seq.demo_start[seq.index_demo]}
    if image:
        arrays.update({k: seq.arrays[k] for k in D.IMAGE_KEYS})
    return {"arrays": arrays, "seq": seq}, stats


def make_batch(data, starts, image, device):
    """One training batch from window starts: a single fancy-index gather per array.
    state: s (B, T, D), g (B, T, D), sub (B, T, n_sub, D); image: the same as agentview
    frames (uint8), plus both cameras and proprio for the policy."""
    a = data["arrays"]
    rows, mask = data["seq"].rows(starts)                                    # (B, T)
    g_rows, s_rows = a["goal_row"][rows], a["sub_rows"][rows]                # (B, T), (B, T, n_sub)
    src = a["agentview_image"] if image else a["x"]
    out = {"s": src[rows], "g": src[g_rows], "sub": src[s_rows], "actions": a["actions"][rows], "pad_mask": mask}
    if image:
        out["obs"] = {"proprio": a["proprio"][rows], **{k: a[k][rows] for k in D.IMAGE_KEYS}}
        # VIP tuples (o_0, o_t, o_t+1, g) from each window's first two steps (time-I policies)
        out["vip"] = np.stack([src[a["first_row"][rows[:, 0]]], src[rows[:, 0]], src[rows[:, 1]], src[g_rows[:, 0]]])
    else:
        out["obs"] = out["s"]
    return to_torch(out, device)


def to_torch(x, device):
    if isinstance(x, dict):
        return {k: to_torch(v, device) for k, v in x.items()}
    return torch.from_numpy(np.ascontiguousarray(x)).to(device)


# ============================================================================ 4. Models and the joint loss
def model_spec(args, data, stats):
    sc = SCALES[args.scale]
    image = args.obs == "image"
    return {"policy": args.policy, "image": image, "obs_dim": int(data["arrays"]["x"].shape[1]),
            "proprio_dim": int(data["arrays"]["proprio"].shape[1]),
            "n_sub": 0 if args.policy == "goal" else int(data["arrays"]["sub_rows"].shape[1]),
            "latent": sc["latent"], "modes": 10, "planner_hidden": list(sc["planner_hidden"]),
            "hidden": sc["image_hidden" if image else "hidden"], "layers": sc["layers"], "gmm_modes": 5,
            "seq_len": 10, "sigma": 0.1, "batch": sc["image_batch" if image else "batch"]}


def build_models(spec):
    """{'planner', 'goal_encoder', 'policy', 'disc'} for a spec (None where unused)."""
    image = spec["image"]
    planner = goal_enc = None
    if spec["n_sub"]:
        planner = C.Planner(spec["obs_dim"], spec["n_sub"], spec["latent"], spec["modes"],
                            tuple(spec["planner_hidden"]), spec["sigma"], image)
        cond_dim = spec["latent"]
    else:   # goal-conditioned baseline: the policy reads the goal itself
        goal_enc = S.FrameEncoder(64) if image else torch.nn.Identity()
        cond_dim = 64 if image else spec["obs_dim"]
    policy = P.Policy(spec["proprio_dim"] if image else spec["obs_dim"], cond_dim, 7, spec["hidden"],
                      spec["layers"], spec["gmm_modes"], image, spec["seq_len"])
    disc = C.PatchDiscriminator() if image and planner is not None else None
    return {"planner": planner, "goal_encoder": goal_enc, "policy": policy, "disc": disc}


def joint_loss(models, batch, beta, args, spec):
    """L = L_policy + L_planner (Eq. 11) [+ GAN + VIP]; returns (total, terms, d_loss)."""
    B, T = batch["pad_mask"].shape
    flat = lambda v: v.flatten(0, 1)
    terms, d_loss = {}, None
    if models["planner"] is not None:
        l, planner_loss, info, recon = models["planner"](flat(batch["s"]), flat(batch["g"]), flat(batch["sub"]), beta)
        terms.update(recon=info["recon"], kl=info["kl"])
        cond = l.view(B, T, -1)                                              # l_t, (B, T, Z)
        total = planner_loss
        if spec["image"] and args.gan_weight > 0:
            g_loss, d_loss = C.discriminator_losses(models["disc"], flat(recon), batch["sub"].flatten(0, 2).float() / 255)
            terms["gan"] = g_loss
            total = total + args.gan_weight * g_loss
        if spec["image"] and (args.policy == "time-1" or args.policy in S.DUAL) and args.vip_weight > 0:
            # Sec. IV-B: the VIP loss keeps the time-I embedding smooth and goal-directed
            phi = models["planner"].encoder(batch["vip"].flatten(0, 1)).view(4, B, -1)
            terms["vip"] = S.vip_loss(*phi)
            total = total + args.vip_weight * terms["vip"]
    else:
        cond = models["goal_encoder"](flat(batch["g"])).view(B, T, -1)
        total = 0.0
    pol_loss, _ = models["policy"]({"obs": batch["obs"], "cond": cond, "actions": batch["actions"],
                                    "pad_mask": batch["pad_mask"]})
    terms["policy_nll"] = pol_loss
    return total + pol_loss, terms, d_loss


# ============================================================================ 5. Checkpoints, guard, logs
def trainable(models):
    return [p for k in ("planner", "goal_encoder", "policy") if models[k] is not None for p in models[k].parameters()]


def save_checkpoint(path, models, opts, args, spec, stats, env_args, step, rng):
    """State_dicts and plain dicts only (loads with weights_only=True); written atomically."""
    ckpt = {"step": step, "args": dataclasses.asdict(args), "spec": spec, "env_args": env_args,
            "stats": {k: {"mean": v["mean"].tolist(), "std": v["std"].tolist()} for k, v in stats.items()},
            "models": {k: m.state_dict() for k, m in models.items() if m is not None},
            "opts": {k: o.state_dict() for k, o in opts.items()},
            "rng": {"numpy": rng.bit_generator.state, "torch": torch.get_rng_state()}}
    tmp = path + ".partial"
    torch.save(ckpt, tmp)
    os.replace(tmp, path)


def load_checkpoint(path, device="cpu"):
    if not os.path.exists(path):
        raise D.DataError(f"no checkpoint at {path}; train one with `python 05_train.py` (see --help).")
    try:
        ckpt = torch.load(path, map_location=device, weights_only=True)
    except Exception as e:  # a truncated or foreign file
        raise D.DataError(f"{path} is not a readable checkpoint ({type(e).__name__}); delete it and retrain.")
    ckpt["stats"] = {k: {"mean": np.array(v["mean"]), "std": np.array(v["std"])} for k, v in ckpt["stats"].items()}
    return ckpt


def check_terms(terms, step, ckpt_path, limit=1e6):
    """NaN or exploding loss: stop, naming the term and the step; the last checkpoint is good."""
    for name, v in terms.items():
        v = float(v)
        if not np.isfinite(v) or abs(v) > limit:
            kept = f"the last good checkpoint {ckpt_path} is kept" if os.path.exists(ckpt_path) else "no checkpoint was written yet"
            raise TrainingError(f"loss term '{name}' is {v:.3g} at step {step}; {kept}; "
                                f"lower --lr (or --beta) and rerun with --resume.")


def plot_losses(csv_path, png_path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    with open(csv_path) as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return
    cols = [c for c in rows[0] if c not in ("step", "beta", "time_s") and any(r[c] for r in rows)]   # no valid split: no valid_nll
    fig, axes = plt.subplots(1, len(cols), figsize=(3.2 * len(cols), 2.8))
    step = [int(r["step"]) for r in rows]
    for ax, c in zip(np.atleast_1d(axes), cols):
        y = np.array([float(r[c]) if r[c] else np.nan for r in rows])
        ax.plot(step, y)
        if np.nanmin(y) > 0 and np.nanmax(y) > 100 * np.nanmin(y):
            ax.set_yscale("log")                 # the reconstruction term falls by orders of magnitude
        ax.set_title(c)
        ax.set_xlabel("step")
    fig.tight_layout()
    fig.savefig(png_path, dpi=100)
    plt.close(fig)


# ============================================================================ 6. Training loop
def train(args):
    args = resolve(args)
    os.makedirs(args.run, exist_ok=True)
    ckpt_path = os.path.join(args.run, "checkpoint.pt")
    csv_path = os.path.join(args.run, "losses.csv")
    ck = load_checkpoint(ckpt_path) if os.path.exists(ckpt_path) else None
    if ck is not None and ck["step"] >= args.steps:      # finished: nothing to do, with or without --resume
        print(f"{ckpt_path} is complete ({ck['step']} steps)")
        return ckpt_path
    if ck is not None and not args.resume:
        raise TrainingError(f"{ckpt_path} exists (step {ck['step']} of {args.steps}); pass --resume to continue "
                            f"it or choose another --run folder.")
    prepare(args)
    torch.set_flush_denormal(True)   # tiny weights late in training make CPU math 2x slower otherwise
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    data, stats = load_arrays(args, "train")
    valid, _ = load_arrays(args, "valid", stats)
    with D.open_dataset(args.dataset) as f:
        env_args = D.env_args(f)
    spec = model_spec(args, data, stats)
    models = build_models(spec)
    vip = S.vip_weights_path(args.dataset)
    if spec["image"] and models["planner"] is not None and os.path.exists(vip) and ck is None:
        # Sec. IV-B: the shared encoder starts from the VIP-trained one of 02_subgoals.py
        models["planner"].encoder.load_state_dict(torch.load(vip, map_location="cpu", weights_only=True))
        print(f"planner image encoder initialised from {vip}")
    for m in models.values():
        if m is not None:
            m.to(args.device).train()
    opts = {"main": torch.optim.Adam(trainable(models), lr=args.lr)}
    if models["disc"] is not None:
        opts["disc"] = torch.optim.Adam(models["disc"].parameters(), lr=args.lr)
    start = 0
    if ck is not None:                # here only with --resume
        for k, sd in ck["models"].items():
            models[k].load_state_dict(sd)
        for k, sd in ck["opts"].items():
            opts[k].load_state_dict(sd)
        rng.bit_generator.state = ck["rng"]["numpy"]
        torch.set_rng_state(ck["rng"]["torch"])
        start = ck["step"]
        print(f"resuming {ckpt_path} at step {start}")
    keep_log(csv_path, start)
    valid_starts = np.random.default_rng(12345).integers(len(valid["seq"]), size=spec["batch"]) if valid else None
    save = lambda step: save_checkpoint(ckpt_path, models, opts, args, spec, stats, env_args, step, rng)
    t0 = time.time()
    stop = []   # Ctrl-C sets this; the step in progress finishes, then a checkpoint is written
    old_handler = signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    bar = tqdm(range(start, args.steps), initial=start, total=args.steps, desc=f"train {args.policy}", unit="step")
    try:
        for step in bar:
            if args.kill_at and step == args.kill_at:
                os._exit(137)                              # simulate a crash (tests)
            batch = make_batch(data, rng.integers(len(data["seq"]), size=spec["batch"]), spec["image"], args.device)
            beta = C.cyclical_beta(step, args.steps, 4, 0.5, args.beta)
            loss, terms, d_loss = joint_loss(models, batch, beta, args, spec)
            terms = {k: float(v.detach()) for k, v in terms.items()}
            check_terms(terms, step, ckpt_path)
            opts["main"].zero_grad()
            loss.backward()
            opts["main"].step()
            if d_loss is not None:
                opts["disc"].zero_grad()
                d_loss.backward()
                opts["disc"].step()
            if step % args.log_every == 0 or step == args.steps - 1:
                row = {"step": step, "beta": beta, "time_s": round(time.time() - t0, 1),
                       **terms, "valid_nll": valid_nll(models, valid, valid_starts, args, spec)}
                write_log(csv_path, row)
                bar.set_postfix(nll=f"{row['policy_nll']:.2f}", **({"recon": f"{row['recon']:.1f}"} if "recon" in row else {}))
            if (step + 1) % args.ckpt_every == 0 or stop:
                save(step + 1)
            if stop:
                raise TrainingError(f"interrupted: checkpoint {ckpt_path} at step {step + 1}; continue with --resume")
    finally:
        signal.signal(signal.SIGINT, old_handler)
        bar.close()
    save(args.steps)
    plot_losses(csv_path, os.path.join(args.run, "losses.png"))
    print(f"trained {args.policy} on {args.task} ({args.obs}, {args.scale}) in {time.time() - t0:.0f} s -> {ckpt_path}")
    return ckpt_path


@torch.no_grad()
def valid_nll(models, valid, starts, args, spec):
    if valid is None:
        return ""
    for m in models.values():
        if m is not None:
            m.eval()
    torch_state = torch.get_rng_state()          # keep the training RNG stream untouched
    _, terms, _ = joint_loss(models, make_batch(valid, starts, spec["image"], args.device), 1.0, args, spec)
    torch.set_rng_state(torch_state)
    for m in models.values():
        if m is not None:
            m.train()
    return float(terms["policy_nll"])


def keep_log(csv_path, start):
    """On resume keep only the rows before the checkpoint's step (they are recomputed)."""
    if not os.path.exists(csv_path):
        return
    with open(csv_path) as f:
        rows = [r for r in csv.DictReader(f) if int(r["step"]) < start]
    os.remove(csv_path)
    for r in rows:
        write_log(csv_path, r)


def write_log(csv_path, row):
    new = not os.path.exists(csv_path)
    with open(csv_path, "a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(row))
        if new:
            w.writeheader()
        w.writerow(row)


# ============================================================================ 7. Agent
class Agent:
    """A trained checkpoint as a policy: `reset(goal_obs)`, then `act(obs)` per step. The
    planner re-plans l_t from the prior at every step; `subgoal` holds its decoded subgoal(s)."""

    def __init__(self, ckpt_path, device="cpu", sample=False, decode=True):
        torch.set_flush_denormal(True)   # trained weights: denormal arithmetic is slow on CPUs
        ck = load_checkpoint(ckpt_path, device)
        self.spec, self.stats, self.env_args, self.args = ck["spec"], ck["stats"], ck["env_args"], ck["args"]
        self.device, self.sample, self.decode = device, sample, decode
        self.models = build_models(self.spec)
        for k, sd in ck["models"].items():
            self.models[k].load_state_dict(sd)
        for m in self.models.values():
            if m is not None:
                m.to(device).eval()
        self.subgoal = None

    def _inputs(self, obs):
        x = torch.as_tensor(D.obs_vector(obs, self.stats, D.LOW_DIM_KEYS), device=self.device)
        if not self.spec["image"]:
            return x, x
        prop = torch.as_tensor(D.obs_vector(obs, self.stats, P.PROPRIO_KEYS), device=self.device)
        frames = {k: torch.as_tensor(np.ascontiguousarray(obs[k]), device=self.device) for k in D.IMAGE_KEYS}
        return frames["agentview_image"], {"proprio": prop, **frames}

    def reset(self, goal_obs):
        self.g, _ = self._inputs(goal_obs)
        self.models["policy"].reset()
        self.subgoal = None

    @torch.inference_mode()
    def act(self, obs):
        s, pol_obs = self._inputs(obs)
        if self.models["planner"] is not None:
            l, self.subgoal = self.models["planner"].plan(s[None], self.g[None], self.sample, self.decode)
            cond = l[0]                                                      # l_t from the prior
        else:
            cond = self.models["goal_encoder"](self.g[None])[0]
        return self.models["policy"].act(pol_obs, cond)


def parse(argv=None):
    p = D.build_parser(Args, __doc__.split("\n")[0], None, None)
    return Args(**vars(p.parse_args(argv)))


def main(args):
    return train(args)


if __name__ == "__main__":
    try:
        main(parse())
    except (D.DataError, KeyError, TrainingError) as e:
        print(f"error: {e.args[0] if e.args else e}", file=sys.stderr)
        sys.exit(2)
