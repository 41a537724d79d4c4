"""06 - Seeded evaluation: success rates (Table I), subgoal fluctuation, videos (paper Sec. V-B, V-D).

The paper tests each policy with 500 rollouts, five seeds of 100, and reports the success
rate per seed as mean +- std (Sec. V-D, Table I). Each rollout here draws an initial state
from its seed, runs the task's scripted expert from it and takes the expert's final
observation as the goal g, then restarts from the same state and lets the trained agent
(05_train.py) act for the task's horizon: every goal is reachable and every rollout is
reproducible from (seed, index) alone, whatever the number of worker processes.
DEVIATION (the goal convention): the paper does not say where a rollout's goal comes from. It is
the expert's last frame here, the frame a training goal is; `--goal-source generated` draws it by
MimicGen's generation instead (docs/evaluation.md, docs/diagnosis.md arm 3).

Subgoal fluctuation (Sec. V-B). DEVIATION (reconstructed): the paper's measure is lost with its
Sec. III-B, and docs/evaluation.md reconstructs it. Each predicted subgoal is mapped to task progress,
the normalised time index t / (T - 1) of its nearest demonstration frame; a step
fluctuates when that progress drops by more than eta; a dual policy's step counts if
either subgoal fluctuates.

Sections
  1. A cell's success from its records (the results store: common/records.py)
  2. The agent: a trained checkpoint as a policy (the prior's latent, re-planned every step)
  3. One rollout: the trial's goal (its seeded expert or generator runs: datagen/goals.py), restart, agent
  4. Worker processes
  5. Evaluate a cell; the main command (trains what is missing first)
  6. Sweep (local, or on Ray: common/raysweep.py); videos (drawn by paper/videos.py)

Run
  python 06_eval.py --policy pds-l1      # the main command: generate the data, label, train, evaluate
  -> pds-l1  coffee  state  success 0.30 +- 0.11  (3 seeds x 20 rollouts; ...)   ~21 min on 2 cores, fresh clone
  python 06_eval.py sweep --tasks coffee,threading --policies all   # --backend ray: each cell a Ray task
  python -m paper.table1                 # Table I from the records: results/table.md, results/table.png
  python 06_eval.py --policy pds-l1 --video 2   # results/videos/*.mp4
  Every flag of 05_train.py works here too (`--planner.modes 5`): a cell is trained first.

Imports 01_data.py, 02_subgoals.py, 04_policy.py, 05_train.py and the support folders (datagen/goals.py, the trial
goals; common/records.py, the results store); imported by 07, 08 and paper/ (Table I: python -m paper.table1).
"""
import contextlib
import dataclasses
import importlib
import multiprocessing as mp
import os
import time
import traceback
from dataclasses import dataclass

import imageio
import numpy as np
import torch
from tqdm import tqdm

import tasks
from common import artifacts, cli, raysweep, scales, trial_goals
from common.records import (  # noqa: F401 (the results store; a cell's success from its records is this chapter's)
    LATER, RECORD, cell_path, check_results, load_cells, read_record, record_key)
from datagen import mimicgen
from datagen.goals import (  # noqa: F401 (each trial's seeded draws and goal runs)
    GEN_DRAWS, MAX_DRAWS, SEED_TAG, expert_final, first_success, generated_final, generation_of, initial_state, trial_seed)
from encoders import bc_encoder, vip
from paper import videos

data = importlib.import_module("01_data")
subgoals = importlib.import_module("02_subgoals")
gmm_rnn = importlib.import_module("04_policy")
training = importlib.import_module("05_train")
UserError = data.UserError


@dataclass
class Args(training.Args):
    """`eval` (the default): train the cell if needed (every flag of 05_train.py applies),
    then run its seeded rollouts; success mean +- std over seeds."""
    seeds: cli.Count = scales.COURSE["seeds"]
    """evaluation seeds (Sec. V-D: 5)"""
    rollouts: cli.Count = scales.COURSE["rollouts"]
    """rollouts per seed (Sec. V-D: 100)"""
    workers: cli.Natural = 0
    """worker processes for rollouts and collection (0: all cores); results do not depend on it"""
    horizon: cli.Natural = 0
    """rollout horizon (0: the task's, MimicGen's eval horizon)"""
    eta: cli.NonNegative = 0.1
    """fluctuation threshold on the drop in subgoal progress (reconstructed measure)"""
    act_latent: str = "mode"
    """the l_t a rollout acts on: mode (the prior's top-mode mean) | sample (a prior sample: mode by weight, then Gaussian)"""
    video: cli.Natural = 0
    """also write this many rollout videos (MP4) to results/videos"""
    results: str = "results"
    """results folder"""
    at_step: cli.Natural = 0
    """evaluate the checkpoint the run kept at this step (train with --keep-every) instead of its last; 0: the last"""
    goal_source: str = "expert"
    """a trial's goal: expert (the scripted expert's last frame from the trial's initial state) | generated (a
    MimicGen attempt from that state, with the sources and options the generated dataset was made with)"""


@dataclass
class Sweep(Args):
    """`sweep`: evaluate every task x policy cell (each trained first if needed); the store resumes."""
    tasks: str = "coffee"
    """comma-separated tasks"""
    policies: str = "all"
    """comma-separated policies, or all"""
    backend: str = "local"
    """local (one cell after another) | ray (each cell a Ray task with max(--workers, --threads) CPUs; common/raysweep.py)"""
    address: str = ""
    """--backend ray: the cluster's address (`ray start --head` prints it); empty: a local Ray instance"""


def at_scale(scale, cls=Args, **changes):
    """An evaluation configuration at a scale (common/scales.py: 05's sizes and the seeds x rollouts)."""
    return scales.at_scale(scale, cls, **changes)


# ============================================================================ 1. A cell's success (its records: common/records.py)
def summarise(records):
    """Success per seed, then mean +- std over seeds (population std, as over the paper's five groups)."""
    # BEGIN SOLUTION (assignment 6)
    rates = np.array([np.mean([r["success"] for r in rec["rollouts"]]) for rec in records])
    return float(rates.mean()), float(rates.std()), rates
    # END SOLUTION


# ============================================================================ 2. The agent
class Agent:
    """A trained checkpoint (05_train.py) as a policy: `reset(goal_obs)`, then `act(obs)` per step. The
    planner re-plans l_t from the prior at every step; `subgoal` holds its decoded subgoal(s).
    The networks are rebuilt from the configuration the checkpoint stores."""

    def __init__(self, ckpt_path, device="cpu", sample=False, decode=True, task=None, dataset=None):
        torch.set_flush_denormal(True)   # trained weights: denormal arithmetic is slow on CPUs
        # task: the one it acts in (unused here; 08's multi-task Agent needs it). dataset: where the training
        # data are now (the command's --dataset), which may not be the path the checkpoint stored (moved, or
        # relative to another folder); the progress map and frozen features read it
        ck = training.load_checkpoint(ckpt_path, device)
        self.args, self.stats, self.env_args = cli.from_dict(training.Args, ck["args"]), ck["stats"], ck["env_args"]
        if dataset:
            self.args = dataclasses.replace(self.args, dataset=dataset)
        self.mode = training.mode(self.args)       # state | image (frames in, frames decoded) | features
        self.parts, self.image = subgoals.parts(self.args.policy), self.mode == "image"
        self.device, self.sample, self.decode = device, sample, decode
        self.models = training.build_models(self.args, ck["dims"])
        for k, sd in ck["models"].items():
            self.models[k].load_state_dict(sd)
        for m in training.built(self.models):
            m.to(device).eval()
        self.subgoal = None

    def inputs(self, obs):
        """(the planner's s_t, the policy's observation) from an env observation."""
        if self.mode == "features":   # both cameras through the frozen encoder, as the cached features were made
            frames = torch.as_tensor(np.stack([obs[k] for k in data.IMAGE_KEYS])[None], device=self.device)
            feat = {vip.FEATURES: self.models["frames"](frames)[0].cpu().numpy()}
            x = torch.as_tensor(data.obs_vector(feat, self.stats, [vip.FEATURES]), device=self.device)
            prop = data.obs_vector(obs, self.stats, gmm_rnn.PROPRIO_KEYS)
            return x, torch.cat([x, torch.as_tensor(prop, device=self.device)])
        x = torch.as_tensor(data.obs_vector(obs, self.stats, data.LOW_DIM_KEYS), device=self.device)
        if not self.image:
            return x, x
        prop = torch.as_tensor(data.obs_vector(obs, self.stats, gmm_rnn.PROPRIO_KEYS), device=self.device)
        frames = {k: torch.as_tensor(np.ascontiguousarray(obs[k]), device=self.device) for k in data.IMAGE_KEYS}
        return torch.stack([frames[k] for k in data.IMAGE_KEYS]), {"proprio": prop, **frames}   # (C, 84, 84, 3)

    def demo_vectors(self, split="train"):
        """{demo: (T, D)}: the planner's normalised vectors (state, or frozen features) of a split's demos."""
        demos = data.load_demos(self.args.dataset, data.LOW_DIM_KEYS, split)
        if self.mode != "features":
            return {n: data.obs_vector(d["obs"], self.stats, data.LOW_DIM_KEYS) for n, d in demos.items()}
        feats = bc_encoder.frozen_features(self.args, self.args.dataset, self.models["frames"].frame.state_dict())
        return {n: data.obs_vector({vip.FEATURES: feats[n]}, self.stats, [vip.FEATURES]) for n in demos}

    def reset(self, goal_obs):
        self.g, _ = self.inputs(goal_obs)
        self.models["policy"].reset()
        self.subgoal = None

    @torch.inference_mode()
    def act(self, obs):
        s, pol_obs = self.inputs(obs)
        if self.models["planner"] is not None:
            l, self.subgoal = self.models["planner"].plan(s[None], self.g[None], self.sample, self.decode)
            cond = l[0]                                                      # l_t from the prior
        else:
            cond = self.models["goal_encoder"](self.g[None])[0]
        return self.models["policy"].act(pol_obs, cond)


# ============================================================================ 3. One rollout
def fluctuations(progress, eta=0.1):
    """Steps t >= 1 at which any subgoal's progress drops by more than eta: progress (T, n_sub).
    DEVIATION: the paper's own measure is lost; this one is reconstructed (docs/evaluation.md)."""
    # BEGIN SOLUTION (assignment 6)
    p = np.asarray(progress, float).reshape(len(progress), -1)
    if len(p) < 2:
        return 0
    return int(((p[:-1] - p[1:]) > eta).any(1).sum())
    # END SOLUTION


class ProgressMap:
    """Predicted subgoal -> progress of the nearest training-demo frame (t / (T - 1)): nearest in
    pixels (4x4-pooled agentview) for decoded frames, else in the planner's vector space."""

    def __init__(self, agent):
        self.image = agent.image
        if self.image:
            demos = data.load_demos(agent.args.dataset, ["agentview_image"], "train")
            vectors = {n: self._small(d["obs"]["agentview_image"]) for n, d in demos.items()}
        else:
            vectors = agent.demo_vectors()
        self.frames = torch.as_tensor(np.concatenate(list(vectors.values())))
        self.progress = np.concatenate([np.arange(len(v)) / max(len(v) - 1, 1) for v in vectors.values()])
        self.frames_aug = augmented(self.frames)

    @staticmethod
    def _small(frames):   # (N, 84, 84, 3) in 0-255 or [0, 1] -> (N, 21*21*3) in [0, 1], 4x4 mean-pooled
        f = np.asarray(frames, np.float32)
        f = f / 255.0 if f.max() > 1.5 else f
        return f.reshape(len(f), 21, 4, 21, 4, 3).mean((2, 4)).reshape(len(f), -1)

    def __call__(self, subgoals):
        """subgoals: (n_sub, D) states or (n_sub, C, 84, 84, 3) frames (agentview first) -> (n_sub,) progress."""
        q = torch.as_tensor(self._small(subgoals[:, 0].cpu().numpy()) if self.image else subgoals.cpu().float())
        d = cdist_mm(q, self.frames_aug) if len(self.frames) > 25 else torch.cdist(q, self.frames)
        return self.progress[d.argmin(1).numpy()]


def augmented(frames):
    """[y, 1, |y|^2]: the frames' half of torch.cdist's matrix-product form, built once."""
    norm = frames.pow(2).sum(-1, keepdim=True)
    return torch.cat([frames, torch.ones_like(norm), norm], -1)


def cdist_mm(q, frames_aug):
    """torch.cdist(q, y) as torch computes it for more than 25 rows, [-2x, |x|^2, 1] @ [y, 1, |y|^2]^T,
    clamped and rooted: the same numbers bitwise (tested), without rebuilding y's half at every step."""
    norm = q.pow(2).sum(-1, keepdim=True)
    return torch.cat([q.mul(-2), norm, torch.ones_like(norm)], -1).matmul(frames_aug.mT).clamp_min_(0).sqrt_()


def trial_goal(env, task, seed, i, expert_env=None, goals=None, gen=None):
    """Trial (seed, i)'s goal and draw: the last stored frame of the expert's episode, recorded as a
    demo is (01's run_episode), the frame a training goal is (docs/evaluation.md). A failed expert
    run is replaced by the next draw (1, 2, ...); deterministic in (seed, i). With `expert_env` (the
    task without cameras) the expert runs unrendered and only its last stored state is rendered, in
    `env`: the same observation (a pure function of the state, tasks/base.py), a few times faster.
    `goals` (trial_goals.Store) keeps each trial's draw, state and low-dim goal for the task's next cell.
    gen: (sources, options): the goal from MimicGen's generation instead (generated_final)."""
    hit = goals.get(seed, i) if goals else None
    runner = expert_env or env
    draw, state, last = hit or (generated_final(runner, task, seed, i, gen) if gen else expert_final(runner, task, seed, i))
    low = {k: v for k, v in last.items() if k not in data.IMAGE_KEYS}
    if goals and not hit:
        goals.put(seed, i, draw, state, low)
    if not env.use_camera_obs or (runner is env and not hit):
        return last, draw                             # the expert's last stored frame itself
    initial_state(env, seed, i, draw)                 # the same scene in `env`, then the goal's state, rendered
    obs = data.reset_to(env, state)
    return {k: obs[k] for k in [*low, *data.IMAGE_KEYS] if k in obs}, draw


def rollout(env, task, agent, seed, i, progress_map=None, on_step=None, expert_env=None, goals=None, gen=None):
    """One evaluation rollout. Returns its record; on_step(env, obs, agent, t) sees every step (paper/videos.py)."""
    # the goal: the scripted expert's last stored frame from this initial state (a failed expert: the next draw)
    goal_obs, draw = trial_goal(env, task, seed, i, expert_env, goals, gen)
    # restart from the same state and let the agent act
    obs = initial_state(env, seed, i, draw)
    torch.manual_seed(seed * 1_000_003 + i)                     # the GMM's mode draws
    agent.reset(goal_obs)
    success, progress, steps, reached, plan = False, [], 0, 0, [s.name for s in env.plan()]
    for steps in range(1, env.horizon + 1):
        a = agent.act(obs)
        if progress_map is not None and agent.subgoal is not None:
            progress.append(np.round(progress_map(agent.subgoal[0]), 3).tolist())
        if on_step is not None:
            on_step(env, obs, agent, steps)
        obs, _, done, info = env.step(a)
        success = bool(info["success"])
        reached = max(reached, furthest_step(env.plan_signals()))
        if done:
            break
    # draw: how many failed expert draws this trial replaced (expert success = trials / (trials + draws));
    # reached: how far along the language plan the rollout got (a diagnostic only; it changes nothing)
    return {"i": i, "success": int(success), "steps": steps, "draw": draw, "reached": reached,
            "fluctuations": fluctuations(progress) if progress else 0, "progress": progress, "plan": plan}


def furthest_step(signals):
    """1 + the index of the last plan step whose signal is on now (0: none). signals: {name: 0/1} in plan order."""
    on = [k + 1 for k, v in enumerate(signals.values()) if v]
    return on[-1] if on else 0


def compact(rollouts):
    """What a record keeps of each rollout: all but its per-step subgoal progress (the count stays) and
    the plan's step names (the record keeps them once)."""
    return [{k: v for k, v in r.items() if k not in ("progress", "plan")} for r in rollouts]


def expert_success(rollouts):
    """The scripted expert's success rate over every draw a cell's trials made."""
    return len(rollouts) / (len(rollouts) + sum(r["draw"] for r in rollouts)) if rollouts else float("nan")


# ============================================================================ 4. Workers
_W = {}


class WorkerStartError(UserError):
    """A rollout worker could not start: the command fails with the worker's reason (never a respawn loop)."""


def _init_worker(*init):
    """A Pool respawns a worker whose initializer raises, for ever: the failure is kept and raised by its first job."""
    try:
        _start_worker(*init)
    except Exception as e:
        _W["error"] = (str(e) if isinstance(e, UserError) else
                       f"{type(e).__name__}: {e}\n{''.join(traceback.format_exception(e))}")


def _start_worker(ckpt, task, eta, horizon, sample, agent_cls=None, dataset=None, goal_source="expert"):
    torch.set_num_threads(1)          # one core per worker; the same numerics for any worker count
    torch.set_flush_denormal(True)
    Env, _ = tasks.get(task)
    agent = (agent_cls or Agent)(ckpt, sample=sample, task=task, dataset=dataset)    # 08's multi-task agent: its own
    image = agent.args.obs == "image"
    env, expert_env = Env(use_camera_obs=image, horizon=horizon or None), Env(use_camera_obs=False) if image else None
    gen, made = None, None                               # image trials: the expert (or generator) unrendered
    if goal_source == "generated":
        source, opts = generation_of(agent.args.dataset, task)
        gen, made = (mimicgen.load_sources(source, task, expert_env or env), opts), (artifacts.fingerprint(source), opts)
    _W.update(env=env, task=task, agent=agent, eta=eta, expert_env=expert_env, gen=gen,
              pm=ProgressMap(agent) if agent.models["planner"] else None, goals=trial_goals.Store(task, goal_code(made)))


def goal_code(generated=None):
    """What a trial's goal depends on, hashed (common/trial_goals.py): a change to any of it is a new goal store.
    generated: (sources' fingerprint, options) of --goal-source generated, whose goals are a store of their own."""
    if generated is None:
        return trial_goals.code_digest([data.run_episode, data.Recorder, data.reset_to, trial_seed, initial_state,
                                        trial_goal, first_success, expert_final], (SEED_TAG, MAX_DRAWS))
    return trial_goals.code_digest([data.Recorder, data.reset_to, trial_seed, initial_state, trial_goal, first_success,
                                    generated_final, mimicgen], (SEED_TAG, GEN_DRAWS, "generated", generated))


def _run(job):
    if "error" in _W:
        raise WorkerStartError(f"a rollout worker could not start: {_W['error']}")
    seed, i = job
    r = rollout(_W["env"], _W["task"], _W["agent"], seed, i, _W["pm"], expert_env=_W["expert_env"], goals=_W["goals"],
                gen=_W["gen"])
    r["fluctuations"] = fluctuations(r["progress"], _W["eta"]) if r["progress"] else 0
    return r


def run_rollouts(ckpt, task, jobs, workers, eta, desc, horizon=0, act_latent="mode", agent_cls=None, dataset=None,
                 goal_source="expert"):
    """Rollouts in `workers` spawned processes (always at least one, so that the numerics
    are the same single-thread ones whatever the count); results in job order, as they come.
    agent_cls: the agent's class (default this file's Agent, 08's MultiAgent for the mixture); dataset: the training data's path
    as the command was given it (default the checkpoint's). A worker that cannot start fails the command.
    goal_source: expert | generated (Args.goal_source)."""
    ctx = mp.get_context("spawn")
    with ctx.Pool(max(1, workers), initializer=_init_worker,
                  initargs=(ckpt, task, eta, horizon, act_latent == "sample", agent_cls, dataset, goal_source)) as pool:
        yield from tqdm(pool.imap(_run, jobs), total=len(jobs), desc=desc, unit="rollout")


# ============================================================================ 5. Evaluate a cell
def train_args(args):   # 05's configuration inside an evaluation's: the cell trains (or resumes) with it
    return training.with_paths(cli.narrow(training.Args, args, resume=True))


def resolve_counts(args):
    """What 0 means for --workers (all cores) and --threads (torch's own count), resolved here: the
    training's thread count keys the records, so a Ray cell gets the counts its sweep started with."""
    args = dataclasses.replace(args, workers=args.workers or os.cpu_count() or 1)
    return dataclasses.replace(args, threads=train_args(args).threads)


def evaluate(args):
    """Evaluate every seed not yet in the store (training the cell first if one is missing); returns the
    records. Names must be canonical (`training.resolve`); workers 0 means all cores."""
    if args.act_latent not in ("mode", "sample"):
        raise UserError(f"unknown --act-latent {args.act_latent!r}; choose mode or sample.")
    if args.goal_source not in ("expert", "generated"):
        raise UserError(f"unknown --goal-source {args.goal_source!r}; choose expert or generated.")
    args = resolve_counts(args)
    check_results(args.results)
    targs = train_args(args)
    ckpt = training.kept_path(targs.run, args.at_step) if args.at_step else os.path.join(targs.run, "checkpoint.pt")
    if args.at_step and (args.at_step > args.steps or not targs.keep_every or args.at_step % targs.keep_every):
        raise UserError(f"--at-step {args.at_step} is not a step this run keeps; train with --keep-every K "
                        f"(K dividing {args.at_step}) and --steps >= {args.at_step}.")
    training.prepare(targs) if not os.path.exists(targs.dataset) else None     # the records need its hash
    outcome, key = record_key(args, targs.dataset)
    scale = args.scale + ("-sample" if args.act_latent == "sample" else "")   # sampled latents: a row of their own
    paths = [cell_path(args.results, args.task, args.obs, args.policy, scale, key, seed) for seed in range(args.seeds)]
    if not all(os.path.exists(p) for p in paths):
        training.train(targs)              # a no-op when the checkpoint is complete
        if not os.path.exists(ckpt):       # a run trained before --keep-every kept nothing along the way
            raise UserError(f"{targs.run} kept no checkpoint at step {args.at_step} (it was trained without "
                            f"--keep-every); pass another --run to train one that keeps them.")
    made = {"data": mimicgen.kind(targs.dataset), "sources": mimicgen.sources(targs.dataset)}   # how its data were made
    records = run_seeds(args, ckpt, args.task, paths, {"key": key, "outcome": outcome, "scale": scale,
                                                        **{k: v for k, v in made.items() if v}}, dataset=targs.dataset)
    mean, std, _ = summarise(records)
    print(f"{args.policy}  {args.task}  {args.obs}  success {mean:.2f} +- {std:.2f}  "
          f"({args.seeds} seeds x {args.rollouts} rollouts; the expert that gives the goals succeeded in "
          f"{expert_success(sum((r['rollouts'] for r in records), [])):.2f} of its runs)")
    if args.video:
        write_videos(args, ckpt)
    return records


def run_seeds(args, ckpt, task, paths, fields, agent_cls=None, dataset=None):
    """The records at `paths` (seed s at paths[s]) of a checkpoint on a task: the missing seeds' rollouts
    run in one pool, and each seed is written when its rollouts are done. fields: the record's key,
    outcome, scale, data (and whatever else it should hold); dataset: the training data's path now."""
    with contextlib.ExitStack() as held:
        for path in paths:                 # a second evaluator of these records waits, then reuses them
            held.enter_context(artifacts.locked(path))
        records = [read_record(path) for path in paths]
        if any(rec is not None and rec.get("outcome") != fields["outcome"] for rec in records):
            raise UserError(f"{os.path.dirname(paths[0])} holds a record of other settings under key {fields['key']} "
                            f"(a collision); move it away and rerun.")
        todo = [seed for seed, rec in enumerate(records) if rec is None]
        if todo:                           # every missing seed's rollouts in one pool; a seed is written when done
            outs, t0, machine = [], time.time(), artifacts.machine(args.threads)
            for o in run_rollouts(ckpt, task, [(seed, i) for seed in todo for i in range(args.rollouts)],
                                  args.workers, args.eta, f"{args.policy} {task} seeds {todo}", args.horizon,
                                  args.act_latent, agent_cls, dataset, getattr(args, "goal_source", "expert")):
                outs.append(o)
                if len(outs) % args.rollouts == 0:
                    seed, mine = todo[len(outs) // args.rollouts - 1], outs[-args.rollouts:]
                    records[seed] = artifacts.write_json(paths[seed], {
                        "task": task, "obs": args.obs, "policy": args.policy, "seed": seed, **fields,
                        "commit": artifacts.commit(), "machine": machine,
                        "args": dataclasses.asdict(args),
                        "checkpoint": ckpt, "success_rate": float(np.mean([o["success"] for o in mine])),
                        "expert_success": expert_success(mine), "eta": args.eta,
                        "wall_s": round(time.time() - t0, 1), "plan": mine[0]["plan"], "rollouts": compact(mine)})
                    t0 = time.time()
    return records


# ============================================================================ 6. Sweep and Table I
def sweep(args):
    if args.backend not in ("local", "ray"):
        raise UserError(f"unknown --backend {args.backend!r}; choose local or ray.")
    check_results(args.results)
    policies = subgoals.POLICIES if args.policies == "all" else [subgoals.canonical(p) for p in args.policies.split(",")]
    cells = [cli.narrow(Args, args, task=task, policy=policy, video=0)
             for task in [tasks.resolve(t) for t in args.tasks.split(",")] for policy in policies]
    if args.backend == "ray":          # the same cells, each evaluate() a Ray task: the same records
        return raysweep.run([resolve_counts(c) for c in cells], cell_success, args.address)
    for cell in cells:
        evaluate(cell)


def cell_success(cell):
    """One sweep cell as a Ray task runs it (common/raysweep.py): evaluate, then its success mean and std."""
    mean, std, _ = summarise(evaluate(cell))
    return mean, std


def write_videos(args, ckpt):
    """--video N: N rollouts of a cell's checkpoint (trials (0, 0), (0, 1), ...) as MP4 files in results/videos,
    each frame drawn by paper/videos.py (the agentview, the plan's progress, the planner's subgoal decoded)."""
    Env, _ = tasks.get(args.task)
    agent = Agent(ckpt, sample=args.act_latent == "sample", dataset=args.dataset or None)  # --dataset, if given
    env = Env(use_camera_obs=True, horizon=args.horizon or None)
    if not agent.image and agent.models["planner"] is not None:
        agent.render_subgoal = videos.SubgoalRenderer(agent, Env)
    out_dir = os.path.join(args.results, "videos")
    os.makedirs(out_dir, exist_ok=True)
    for i in range(args.video):
        frames, done = [], [0]

        def on_step(env, obs, agent, t):
            done[0] = videos.plan_progress(env, done[0])
            frames.append(videos.video_frame(env, obs, agent, t, done[0]))
        r = rollout(env, args.task, agent, 0, i, on_step=on_step)
        path = os.path.join(out_dir, f"{args.task}_{args.obs}_{args.policy}_seed0_{i}_{'success' if r['success'] else 'fail'}.mp4")
        imageio.mimwrite(path, frames, fps=20, macro_block_size=1)
        print(f"wrote {path}")


def main(args):
    if isinstance(args, Sweep):
        return sweep(args)
    if args.task == "multi":   # a later chapter's cell, which this one does not know
        raise UserError("one policy for all seven tasks is 08_multitask.py's cell: run `python 08_multitask.py` "
                        "with the same flags (without --task).")
    return evaluate(training.resolve(args))


if __name__ == "__main__":   # run as 06_eval, not __main__: a Ray sweep's cells and workers find it by that name
    me = importlib.import_module("06_eval")
    cli.run(me.main, {"eval": me.Args, "sweep": me.Sweep}, default="eval", defaults=scales.from_argv)
