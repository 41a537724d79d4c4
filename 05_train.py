"""05 - Joint training of the subgoal planner and the action policy (paper Sec. IV-B, Fig. 1).

"The labeled subgoals and expert action are used to train the subgoal planner and action
policy jointly": on every batch of length-10 windows the planner (03_cvae.py) encodes
each step's labelled subgoal(s) into a posterior latent and learns Eq. 11, the policy
(04_policy.py) reads [observation, l_t] and scores the demonstrated action, and one optimiser
follows

    L = L_policy (action NLL) + L_planner (Eq. 11: -log p(g(s_t) | l_t, s_t, g) + beta KL)
        [+ lambda_GAN L_GAN + lambda_VIP L_VIP, image modality]

The policy's l_t is a prior sample, as at rollout (06's `Agent`): our measured choice over the
posterior's latent (docs/models.md). The goal baseline has no planner. Image observations train
their encoders jointly (the paper's; `--image-encoder joint`); the course scale freezes the VIP
encoder and trains on its cached per-frame features (docs/models.md; `--image-encoder bc`: encoders/bc_encoder.py's).

The configuration is one nested dataclass, the chapters' own `Args` inside (`subgoals`,
`planner`, `policy_net`), so `--planner.modes 5` reaches the model. The sizes that differ between the
course scale (`Args()`, the command line's default) and the paper's are one table, common/scales.py.

Sections
  1. The configuration and its scales
  2. Preparation: collect the dataset and label subgoals when missing
  3. Training arrays and batches (flat arrays, one gather per batch)
  4. Models and the joint loss
  5. The networks that train (checkpoints and the loss guard: common/checkpoints.py)
  6. The training loop (one trainer per run folder; `--resume` continues bit for bit)

Run
  python 05_train.py --policy pds-l1   # course, ~5 min on 2 cores -> runs/coffee/state/course/pds-l1/

Imports 01_data.py, 02_subgoals.py, 03_cvae.py, 04_policy.py; imported by 06_eval.py.
"""
import contextlib
import dataclasses
import importlib
import os
import time
from dataclasses import dataclass, field

import numpy as np
import torch
from tqdm import tqdm

import tasks
from common import artifacts, cli, scales
from common.checkpoints import (  # noqa: F401 (a run's checkpoint, kept steps and loss guard; 06 reads them here)
    TrainingError, check_terms, crash_if_asked, kept_path, load_checkpoint, save_checkpoint)
from datagen import mimicgen
from encoders import bc_encoder, vip

data = importlib.import_module("01_data")
subgoals = importlib.import_module("02_subgoals")
cvae = importlib.import_module("03_cvae")
gmm_rnn = importlib.import_module("04_policy")
UserError = data.UserError
SubgoalArgs, PlannerArgs, PolicyArgs, BCArgs = subgoals.Args, cvae.Args, gmm_rnn.Args, bc_encoder.Args   # nested below


# ============================================================================ 1. Configuration
@dataclass
class Args:
    """Train the planner and the policy jointly; the chapters' Args are nested inside."""
    task: str = "coffee"
    """task name (docs/names.md; MimicGen's env names too)"""
    obs: str = "state"
    """state | image"""
    image_encoder: str = scales.COURSE["image_encoder"]
    """image obs: joint (the encoders train with the planner and policy, the paper's) | frozen (the dataset's VIP
    encoder, frozen, its per-frame features cached: a step costs about a state step; the course scale's) | bc (the
    same with an encoder pretrained by behaviour cloning on the dataset, encoders/bc_encoder.py; docs/models.md)"""
    policy: str = "pds-l1"
    """goal, time-1, time-2, visual-1, visual-2, language-1, pds-t2, pds-v1, pds-v2, pds-l1 (paper spellings too);
    bc-rnn, a baseline outside Table I (the goal policy without its goal)"""
    scale: str = scales.DEFAULT
    """course (a 2-core laptop; these defaults) | lab | paper (the paper's sizes); each one's sizes: common/scales.py"""
    steps: cli.Count = scales.COURSE["steps"]
    """gradient steps"""
    demos: cli.Count = scales.COURSE["demos"]
    """demos to make when the dataset is missing (Sec. V-A: MimicGen's 1000)"""
    demos_from: str = "generated"
    """how a missing dataset is made: generated (MimicGen from datagen/teleop.py's 10 source demos, as the paper's) | scripted"""
    batch: cli.Count = scales.COURSE["batch"]
    """windows per step, state observations (robomimic: 100)"""
    image_batch: cli.Count = 16
    """windows per step, image observations"""
    lr: cli.Positive = scales.COURSE["lr"]
    """Adam learning rate (robomimic: 1e-4)"""
    train_latent: str = "prior"
    """the l_t the policy reads in training: prior (a sample of p(l | s_t, g), as it acts; our measured choice,
    docs/models.md) | posterior (a sample of q, its gradient reaching q: the design contract's reading of Fig. 1) | detached"""
    dataset: str = ""
    """dataset path (default data/<task>[_image][_paper][_scripted].hdf5)"""
    run: str = ""
    """run folder (default runs/<task>/<obs>/<scale>/<policy>[-<hash of a non-default configuration>])"""
    resume: bool = False
    """continue from the run folder's checkpoint"""
    ckpt_every: cli.Count = 500
    """steps between checkpoints"""
    keep_every: cli.Natural = 0
    """also keep the checkpoint of every this many steps as checkpoint_<step>.pt, to evaluate the run along the
    way (06's --at-step); 0: none. The run is the same either way"""
    log_every: cli.Count = 50
    """steps between rows of losses.csv"""
    workers: cli.Count = 2
    """worker processes when the dataset has to be collected"""
    seed: cli.Natural = 0
    """seed for initialisation, batches and collection"""
    threads: cli.Natural = 0
    """torch threads for training (0: torch's own count, one per core); part of a run's identity, since
    another count orders floating-point sums differently and the runs drift apart"""
    device: str = "cpu"
    """cpu | cuda"""
    subgoals: SubgoalArgs = field(default_factory=SubgoalArgs)      # 02_subgoals.Args
    planner: PlannerArgs = field(default_factory=lambda: scales.course(PlannerArgs, "planner"))        # 03_cvae.Args
    policy_net: PolicyArgs = field(default_factory=lambda: scales.course(PolicyArgs, "policy_net"))    # 04_policy.Args
    bc: BCArgs = field(default_factory=BCArgs)                       # bc_encoder.Args (--image-encoder bc)


def at_scale(scale, cls=None, **changes):
    """The configuration at a scale (common/scales.py; cls: Args or a dataclass extending it, as 06's), then `changes`."""
    return scales.at_scale(scale, cls or Args, **changes)


TRAIN_LATENTS = cvae.LATENTS[:3]    # posterior, detached, prior ("mode" is the rollouts' latent, for validation)


def resolve(args):
    """Names made canonical (paper spellings, MimicGen env names), once, where a user gives them."""
    for flag, value, choices in (("--obs", args.obs, ("state", "image")), ("--demos-from", args.demos_from, ("generated", "scripted")),
                                 ("--image-encoder", args.image_encoder, ("joint", "bc", "frozen")),
                                 ("--train-latent", args.train_latent, TRAIN_LATENTS)):
        if value not in choices:
            raise UserError(f"unknown {flag} {value!r}; choose one of: {', '.join(choices)}.")
    return dataclasses.replace(args, task=tasks.resolve(args.task), policy=subgoals.canonical(args.policy))


def mode(args):
    """What the networks see: state; image frames (encoders trained jointly); features (a frozen encoder's, docs/models.md)."""
    return "state" if args.obs == "state" else "image" if args.image_encoder == "joint" else "features"


def with_paths(args):
    """Default paths where none was given (docs/names.md): data/<task>[_image][_<scale>].hdf5 and
    runs/<task>/<obs>/<scale>/<policy>, plus a hash of the configuration where it is not the scale's."""
    args = dataclasses.replace(args, threads=args.threads or torch.get_num_threads(),   # the count used
                               dataset=os.fspath(args.dataset), run=os.fspath(args.run))  # a Path: saved as text
    # --steps is part of a run's identity: the cyclical beta schedule (Eq. 11) spans the whole run
    base = cli.outcome(at_scale(args.scale, task=args.task, obs=args.obs, policy=args.policy, threads=args.threads))
    mine = cli.outcome(args)
    variant = "" if mine == base else "-" + cli.digest(mine)
    name = (f"{args.task}{'_image' if args.obs == 'image' else ''}{'' if args.scale == 'course' else '_' + args.scale}"
            f"{'' if args.demos_from == 'generated' else '_scripted'}")
    return dataclasses.replace(args, dataset=args.dataset or os.path.join("data", f"{name}.hdf5"),
                               run=args.run or os.path.join("runs", args.task, args.obs, args.scale, args.policy + variant))


# ============================================================================ 2. Preparation
def prepare(args):
    """Collect the dataset if missing, label it if stale (progress bars); returns its env_args."""
    if not os.path.exists(args.dataset):   # an image row's default file: from the state row's, if that exists
        twin = with_paths(dataclasses.replace(args, obs="state", dataset="")).dataset
        own = args.obs == "image" and args.dataset == with_paths(dataclasses.replace(args, dataset="")).dataset
        mimicgen.make(args.demos_from, task=args.task, n=args.demos, images=args.obs == "image", workers=args.workers,
                      seed=args.seed, out=args.dataset, frames_from=twin if own and os.path.exists(twin) else None)
    with data.open_dataset(args.dataset) as f:
        env_args = data.env_args(f)
        name = env_args.get("task") or env_args["env_name"]
        if tasks.resolve(name) != args.task:
            raise UserError(f"{args.dataset} holds {name}, not {args.task}; pass --dataset or --task to match.")
        n = sum(len(v) for k, v in data.masks(f).items() if k != "failed")
    if n != args.demos:   # not an error (a MimicGen file has its own count), but never silent
        print(f"note: {args.dataset} holds {n} demos; --demos {args.demos} only sizes a new collection")
    defs = subgoals.parts(args.policy)
    if args.obs == "image" and (defs and mode(args) == "image" or args.image_encoder == "frozen"):
        defs = defs + list(subgoals.VISUAL)   # trains the VIP encoder: the image planner's starts from it (Sec. IV-B)
    subgoals.label(args.dataset, args.subgoals, args.device, defs)   # a no-op when up to date
    return env_args


# ============================================================================ 3. Training arrays
def load_split(args, split="train", feats=None, dataset=None):
    """A split's demos (obs, actions) and their subgoal labels, {demo: (T, n_sub)}; the features mode's
    demos hold both cameras' frozen features (feats: {demo: features}, when the caller has read them)."""
    image, dataset = mode(args) == "image", dataset or args.dataset
    demos = data.load_demos(dataset, data.LOW_DIM_KEYS + (data.IMAGE_KEYS if image else []), split)
    if mode(args) == "features" and demos:   # DEVIATION (course image mode): a frozen encoder's features
        feats = feats or bc_encoder.frozen_features(args, dataset)
        for n, d in demos.items():
            d["obs"][vip.FEATURES] = feats[n]                                # (T, C F)
    return demos, subgoals.load_labels(dataset, subgoals.parts(args.policy)) if demos else {}


def load_arrays(args, split="train", stats=None, feats=None, loaded=None):
    """Flat (N, ...) arrays over a split's steps (`loaded`: its `load_split`): x (the planner's normalised vector),
    proprio, frames, actions, sub_rows (N, n_sub), goal_row (N,), and the window index."""
    image, features = mode(args) == "image", mode(args) == "features"
    demos, labels = loaded or load_split(args, split, feats)
    if not demos:
        return None, stats
    vec = [vip.FEATURES] if features else data.LOW_DIM_KEYS              # what x holds
    stats = stats or data.normalization_stats(demos, data.LOW_DIM_KEYS + (vec if features else []))
    x, sub_rows, goal_row = cvae.subgoal_arrays(demos, labels, stats, vec)
    seq = data.SequenceDataset(demos, gmm_rnn.PROPRIO_KEYS + (data.IMAGE_KEYS if image else []),
                               args.policy_net.seq_len)
    arrays = {"x": x, "sub_rows": sub_rows, "goal_row": goal_row, "actions": seq.arrays["actions"],
              "proprio": data.obs_vector(seq.arrays, stats, gmm_rnn.PROPRIO_KEYS),
              "first_row": seq.demo_start[seq.index_demo]}
    if image:
        arrays.update({k: seq.arrays[k] for k in data.IMAGE_KEYS})
    return {"arrays": arrays, "seq": seq}, stats


def make_batch(d, starts, mode_, device):
    """One training batch from window starts: a single fancy-index gather per array.
    state (and features): s (B, T, D), g (B, T, D), sub (B, T, n_sub, D); image: the same as both
    cameras' frames (uint8, a camera axis C after T or n_sub), plus the policy's observation."""
    a, image = d["arrays"], mode_ == "image"
    rows, mask = d["seq"].rows(starts)                                    # (B, T)
    g_rows, s_rows = a["goal_row"][rows], a["sub_rows"][rows]                # (B, T), (B, T, n_sub)
    # the planner's s_t, g and subgoals: normalised state, or both cameras' frames (B, T, [n_sub,] C, 84, 84, 3)
    src = (lambda r: np.stack([a[k][r] for k in data.IMAGE_KEYS], r.ndim)) if image else (lambda r: a["x"][r])
    out = {"s": src(rows), "g": src(g_rows), "sub": src(s_rows), "actions": a["actions"][rows], "pad_mask": mask}
    if image:
        out["obs"] = {"proprio": a["proprio"][rows], **{k: a[k][rows] for k in data.IMAGE_KEYS}}
        # VIP tuples (o_0, o_t, o_t+1, g) of agentview frames from each window's first two steps (time-I policy)
        av = a["agentview_image"]
        out["vip"] = np.stack([av[a["first_row"][rows[:, 0]]], av[rows[:, 0]], av[rows[:, 1]], av[g_rows[:, 0]]])
    else:   # features: the policy reads them beside the proprio vector, as it reads its own encoders'
        out["obs"] = np.concatenate([out["s"], a["proprio"][rows]], -1) if mode_ == "features" else out["s"]
    return to_torch(out, device)


def to_torch(x, device):
    return ({k: to_torch(v, device) for k, v in x.items()} if isinstance(x, dict)
            else torch.from_numpy(np.ascontiguousarray(x)).to(device))


# ============================================================================ 4. Models and the joint loss
def data_dims(d):
    """What the networks' sizes take from the data (not from the configuration)."""
    return {"obs_dim": int(d["arrays"]["x"].shape[1]), "proprio_dim": int(d["arrays"]["proprio"].shape[1]),
            "train_demos": len(d["seq"].names)}   # the checkpoint says how many demos it really saw


def build_models(args, dims):
    """{'planner', 'goal_encoder', 'policy', 'disc', 'frames' (the features mode's frozen encoder)}, None if unused."""
    image, features = mode(args) == "image", mode(args) == "features"
    n_sub = len(subgoals.parts(args.policy))
    planner = goal_enc = None
    if n_sub:
        planner = cvae.Planner(dims["obs_dim"], n_sub, args.planner, image, args.subgoals.vip_dim)
        cond_dim = args.planner.latent
    elif args.policy == "bc-rnn":   # BC-RNN (a diagnosis baseline, not Table I's): no goal at all
        goal_enc, cond_dim = gmm_rnn.NoGoal(), 0
    else:   # goal-conditioned baseline: the policy reads the goal itself
        feat = args.policy_net.image_feat
        goal_enc = cvae.CameraEncoder(feat) if image else torch.nn.Identity()
        cond_dim = len(data.IMAGE_KEYS) * feat if image else dims["obs_dim"]
    pol_dim = dims["proprio_dim"] if image else dims["obs_dim"] + (dims["proprio_dim"] if features else 0)
    policy = gmm_rnn.Policy(pol_dim, cond_dim, args.policy_net, image, wide=args.obs == "image")
    disc = cvae.PatchDiscriminator() if image and planner is not None and args.planner.gan_weight > 0 else None
    # DEVIATION (features mode, docs/models.md): the planner reconstructs the subgoal's frozen features, not
    # its frames (no pixel decoder, so no GAN), and neither it nor the policy trains an encoder (so no VIP term)
    frames = cvae.CameraEncoder(args.subgoals.vip_dim).requires_grad_(False) if features else None
    return {"planner": planner, "goal_encoder": goal_enc, "policy": policy, "disc": disc, "frames": frames}


def joint_loss(models, batch, beta, args, latent=None):
    """L = L_policy + L_planner (Eq. 11) [+ GAN + VIP]; returns (total, terms, d_loss).
    latent: the l_t the policy reads (default --train-latent; cvae.LATENTS)."""
    B, T = batch["pad_mask"].shape
    flat = lambda v: v.flatten(0, 1)
    terms, d_loss = {}, None
    image, cfg = mode(args) == "image", args.planner
    if models["planner"] is not None:
        l, planner_loss, info, recon = models["planner"](flat(batch["s"]), flat(batch["g"]), flat(batch["sub"]), beta,
                                                      latent or args.train_latent)
        terms.update(recon=info["recon"], kl=info["kl"])
        cond = l.view(B, T, -1)                                              # l_t, (B, T, Z)
        total = planner_loss
        if image and cfg.gan_weight > 0:   # Sec. IV-B: a patch GAN on every decoded subgoal frame
            g_loss, d_loss = cvae.discriminator_losses(models["disc"], recon.flatten(0, 2),
                                                       batch["sub"].flatten(0, 3).float() / 255)
            terms["gan"] = g_loss
            total = total + cfg.gan_weight * g_loss
        if image and args.policy == "time-1" and cfg.vip_weight > 0:
            # Sec. IV-B: "VIP loss is applied in the time-I method" to keep its embedding smooth and
            # goal-directed; the duals, which also hold a time-I subgoal, are read as not included
            phi = models["planner"].encoder.frame(batch["vip"].flatten(0, 1)).view(4, B, -1)
            terms["vip"] = subgoals.vip_loss(*phi, args.subgoals.vip_gamma)
            total = total + cfg.vip_weight * terms["vip"]
    else:
        cond = models["goal_encoder"](flat(batch["g"])).view(B, T, -1)
        total = 0.0
    pol_loss, _ = models["policy"]({"obs": batch["obs"], "cond": cond, "actions": batch["actions"],
                                    "pad_mask": batch["pad_mask"]})
    terms["policy_nll"] = pol_loss
    return total + pol_loss, terms, d_loss


# ============================================================================ 5. Which networks train (checkpoints: common/checkpoints.py)
def built(models):
    """The networks this configuration uses (`build_models` gives None for the others)."""
    return [m for m in models.values() if m is not None]


def trainable(models):
    return [p for k in ("planner", "goal_encoder", "policy") if models[k] is not None for p in models[k].parameters()]


# ============================================================================ 6. Training loop
def matching_checkpoint(args, path):
    """The run folder's checkpoint if it is this configuration's, its length included (another dataset
    version's: moved aside). A run of another --steps is another run, even to resume: beta's cyclical schedule
    (Eq. 11) is laid over the whole run, so step k of a 60-step run is not step k of a 120-step one."""
    if not os.path.exists(path):
        return None
    ck = load_checkpoint(path)
    asked, had = cli.outcome(args), cli.outcome(cli.from_dict(Args, ck["args"]))
    if had.get("steps") != args.steps:
        raise TrainingError(f"{path} is a {had.get('steps')}-step run (at step {ck['step']}), not --steps {args.steps}; "
                            f"beta's cyclical schedule spans a run's length, so it cannot become one: pass "
                            f"--steps {had.get('steps')}, another --run, or leave --run out (each length has its own folder).")
    diff = [f"{k} {had.get(k)!r} (asked {v!r})" for k, v in asked.items() if had.get(k) != v]
    if diff:
        raise TrainingError(f"{path} is another run: {', '.join(diff[:4])}; pass another --run, or leave --run "
                            f"out (each configuration has its own default folder).")
    if ck["dataset_fingerprint"] != artifacts.fingerprint(args.dataset):
        print(f"{path} was trained on another version of {args.dataset}: moved aside to "
              f"{artifacts.set_aside(path, 'stale')}; training anew")
        return None
    return ck


def load_training(args):
    """(train set, validation set, stats, the frozen encoder's weights or None) of one task's dataset."""
    weights = bc_encoder.frozen_weights(args, args.dataset) if mode(args) == "features" else None
    feats = bc_encoder.frozen_features(args, args.dataset, weights) if weights is not None else None   # read once
    train_set, stats = load_arrays(args, "train", feats=feats)
    return train_set, load_arrays(args, "valid", stats, feats)[0], stats, weights


# What a run trains on: make it (-> env_args), load it, draw a batch's window starts from it. 05's own
# is one task's dataset, its windows drawn uniformly; 08_multitask.py passes a mixture of tasks.
ONE_TASK = (prepare, load_training, lambda train_set, rng, n: rng.integers(len(train_set["seq"]), size=n))


def train(args, source=ONE_TASK):
    """Train a configuration (canonical names) to args.steps -> its checkpoint path; a second trainer of one run waits."""
    args = with_paths(args)
    os.makedirs(args.run, exist_ok=True)
    ckpt_path = os.path.join(args.run, "checkpoint.pt")
    with artifacts.locked(ckpt_path):
        return train_locked(args, ckpt_path, os.path.join(args.run, "losses.csv"), source)


def train_locked(args, ckpt_path, csv_path, source=ONE_TASK):
    make_data, load_data, draw = source
    env_args = make_data(args)
    ck = matching_checkpoint(args, ckpt_path)
    if ck is not None and ck["step"] >= args.steps:      # finished: nothing to do, with or without --resume
        print(f"{ckpt_path} is complete ({ck['step']} steps)")
        return ckpt_path
    if ck is not None and not args.resume:
        raise TrainingError(f"{ckpt_path} exists (step {ck['step']} of {args.steps}); pass --resume to continue "
                            f"it or choose another --run folder.")
    rng = seeded(args)
    train_set, valid, stats, weights = load_data(args)
    image, dims = mode(args), data_dims(train_set)                     # image: state | image | features
    batch_size = args.image_batch if image == "image" else args.batch  # DEVIATION (features): the state batch
    models, opts, start = build_run(args, dims, weights, ck, rng)
    log = Log(args, csv_path, start, valid, batch_size)
    def save(step):   # and a copy the run never touches again (--keep-every)
        save_checkpoint(ckpt_path, models, opts, args, dims, stats, env_args, step, rng)
        if args.keep_every and step % args.keep_every == 0:
            artifacts.copy_file(ckpt_path, kept_path(args.run, step))
    bar = tqdm(range(start, args.steps), initial=start, total=args.steps, desc=f"train {args.policy}", unit="step")
    with artifacts.interrupt_flag() as stop, contextlib.closing(bar):   # Ctrl-C: the step finishes, then a checkpoint
        for step in bar:
            crash_if_asked(step)                                           # tests only
            batch = make_batch(train_set, draw(train_set, rng, batch_size), image, args.device)
            # Eq. (11): beta on the cyclical schedule (Fu et al. 2019), laid over the whole run
            beta = cvae.cyclical_beta(step, args.steps, args.planner.cycles, args.planner.ratio, args.planner.beta)
            loss, terms, d_loss = joint_loss(models, batch, beta, args)
            terms = check_terms(terms, step, ckpt_path)                    # NaN or exploding: stop, naming it
            optimise(opts, loss, d_loss)
            log(step, beta, terms, models, bar)
            if checkpoint_due(args, step + 1) or stop:
                save(step + 1)
            if stop:
                raise TrainingError(f"interrupted ({stop[0]}): checkpoint {ckpt_path} at step {step + 1}; "
                                    f"continue with --resume")
    save(args.steps)
    artifacts.plot_losses(csv_path, os.path.join(args.run, "losses.png"))
    print(f"trained {args.policy} on {args.task} ({args.obs}, {args.scale}) in {log.elapsed():.0f} s -> {ckpt_path}")
    return ckpt_path


def seeded(args):
    """torch's threads and seed set, and the batches' generator."""
    torch.set_flush_denormal(True)   # tiny weights late in training make CPU math 2x slower otherwise
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    return np.random.default_rng(args.seed)


def build_run(args, dims, weights, ck, rng):
    """(models, optimisers, first step): new, their encoders initialised as Sec. IV-B says, or the checkpoint's."""
    models = build_models(args, dims)
    vip_path = vip.weights_path(args.dataset)
    if mode(args) == "image" and models["planner"] is not None and os.path.exists(vip_path) and ck is None:
        # Sec. IV-B: the shared encoder starts from the VIP-trained one (encoders/vip.py, trained when labelling)
        models["planner"].encoder.frame.load_state_dict(vip.load_weights(vip_path)[0])
        print(f"planner image encoder initialised from {vip_path}")
    if mode(args) == "features" and ck is None:   # the encoder the cached features came from, kept for rollouts
        models["frames"].frame.load_state_dict(weights)
    for m in built(models):
        m.to(args.device).train()
    opts = {"main": torch.optim.Adam(trainable(models), lr=args.lr)}
    if models["disc"] is not None:
        opts["disc"] = torch.optim.Adam(models["disc"].parameters(), lr=args.lr)
    if ck is None:
        return models, opts, 0
    for saved, live in ((ck["models"], models), (ck["opts"], opts)):   # here only with --resume
        for k, sd in saved.items():
            live[k].load_state_dict(sd)
    rng.bit_generator.state = ck["rng"]["numpy"]
    torch.set_rng_state(ck["rng"]["torch"])
    print(f"resuming {os.path.join(args.run, 'checkpoint.pt')} at step {ck['step']}")
    return models, opts, ck["step"]


def optimise(opts, loss, d_loss):
    """One step of the joint objective's optimiser, then of the patch discriminator's (image GAN)."""
    opts["main"].zero_grad()
    loss.backward()
    opts["main"].step()
    if d_loss is not None:
        opts["disc"].zero_grad()
        d_loss.backward()
        opts["disc"].step()


def checkpoint_due(args, steps_done):
    return steps_done % args.ckpt_every == 0 or bool(args.keep_every and steps_done % args.keep_every == 0)


class Log:
    """losses.csv every --log-every steps (the validation NLLs beside the terms) and the progress bar's numbers."""
    def __init__(self, args, csv_path, start, valid, batch_size):
        self.args, self.csv_path, self.valid, self.t0 = args, csv_path, valid, time.time()
        artifacts.rewind_log(csv_path, start)              # a resumed run's rows after `start` are dropped
        self.starts = np.random.default_rng(12345).integers(len(valid["seq"]), size=batch_size) if valid else None

    def elapsed(self):
        return time.time() - self.t0

    def __call__(self, step, beta, terms, models, bar):
        if step % self.args.log_every and step != self.args.steps - 1:
            return
        row = {"step": step, "beta": beta, "time_s": round(self.elapsed(), 1),
               **terms, **valid_nll(models, self.valid, self.starts, self.args)}
        artifacts.append_log(self.csv_path, row)
        bar.set_postfix(nll=f"{row['policy_nll']:.2f}", **({"recon": f"{row['recon']:.1f}"} if "recon" in row else {}))


VALID_LATENTS = {"posterior": "valid_nll_posterior", "mode": "valid_nll_mode", "prior": "valid_nll_sample"}


@torch.no_grad()
def valid_nll(models, valid, starts, args):
    """Validation action NLL with each latent: the posterior's (Fig. 1's reading) and the two a rollout can act on,
    the prior's top-mode mean and a prior sample (06's --act-latent): docs/models.md's train/act gap."""
    if valid is None:
        return {col: "" for col in VALID_LATENTS.values()}
    for m in built(models):
        m.eval()
    torch_state = torch.get_rng_state()          # keep the training RNG stream untouched
    batch = make_batch(valid, starts, mode(args), args.device)
    out = {}
    for latent, col in VALID_LATENTS.items():    # the goal baseline has no latent: one value, three times
        _, terms, _ = joint_loss(models, batch, args.planner.beta, args, latent)
        out[col] = round(float(terms["policy_nll"]), 4)
    torch.set_rng_state(torch_state)
    for m in built(models):
        m.train()
    return out


def main(args):
    return train(resolve(args))


if __name__ == "__main__":
    cli.run(main, Args, defaults=scales.from_argv)
