"""One course image cell: what its parts cost, against references measured in the
same run, and the cell's projected wall time on this machine.

    MUJOCO_GL=egl python bench/image_cell.py [--dataset data/coffee_image.hdf5] [--workers 2]
                                             [--steps 10] [--env-steps 100] [--rounds 2]

Training steps (pds-l1 at the course scale, best of `rounds`, interleaved):
  state     the state cell's step (batch 64): the reference
  features  the course image step: both cameras' frozen features, cached (batch 64); timed on the
            VIP encoder's features, which cost the same as the BC-pretrained encoder's (same network)
  joint     the paper's image step, encoders trained jointly (image batch 16, GAN off as at course)
  multi     the multi-task step of 08_multitask.py at the course scale: features, l_t 7 x 64 wide
  bc        one update of the BC pretraining of the course's frozen encoder (encoders/bc_encoder.py): once
            per dataset, shared by its ten cells, like the labels
Rollouts (each of `workers` processes one core, as 06_eval.py's, all at once):
  agent     an image env step with the features agent acting (render both cameras, encode, plan, act)
  random    the same env stepped with random actions: the rendering alone, the reference
  goal      one trial's goal with the expert unrendered (06's default for images) against the
            expert rendered at every step (the reference)
Projection: 5000 training steps + 60 rollouts (3 seeds x 20), each its goal plus every step
to the task's horizon (the worst case, every rollout failing), the rollouts spread over
`--workers` processes. Target: at most 25 min. Data preparation (generation, labelling, the
BC-pretrained encoder, the features cache) is once per task and not in a cell; the BC
pretraining's projected time is printed beside it. Also projected: a course multi-task cell
(5000 multi steps + 3 x 10 rollouts on each of the seven tasks, each to its horizon, at the
Coffee agent's step cost). Asserts nothing.
Without --dataset present, 3 scripted image demos are collected into a temporary folder.
"""
import argparse
import dataclasses
import importlib
import multiprocessing as mp
import os
import sys
import tempfile
import time

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
os.environ.setdefault("MUJOCO_GL", "egl")
import tasks  # noqa: E402
from encoders import bc_encoder  # noqa: E402

D = importlib.import_module("01_data")
T = importlib.import_module("05_train")
E = importlib.import_module("06_eval")
speed = importlib.import_module("bench.eval_speed")


def train_step(args):
    """A function doing one joint training step of `args` on a fixed batch, and its batch size."""
    data, _ = T.load_arrays(args)
    models = T.build_models(args, T.data_dims(data))
    opt = torch.optim.Adam(T.trainable(models), lr=args.lr)
    size = args.image_batch if T.mode(args) == "image" else args.batch
    batch = T.make_batch(data, np.random.default_rng(0).integers(len(data["seq"]), size=size), T.mode(args), "cpu")

    def step():
        loss, _, _ = T.joint_loss(models, batch, args.planner.beta, args)
        opt.zero_grad()
        loss.backward()
        opt.step()
    return step


def bc_update(dataset, demos=20):
    """A function doing one update of bc_encoder's pretraining (the course's settings) on `demos` demos."""
    cfg = T.at_scale("course", obs="image").bc
    got = bc_encoder.dataset_demos(dataset)
    a = bc_encoder.arrays({n: got[n] for n in list(got)[:demos]})
    net = bc_encoder.BCNet(T.SubgoalArgs().vip_dim, a["proprio"].shape[1], a["actions"].shape[1], cfg.hidden)
    opt, rng = torch.optim.Adam(net.parameters(), lr=cfg.lr), np.random.default_rng(0)
    return lambda: bc_encoder.update(net, opt, a, cfg, rng), cfg


def seconds_per(fn, n):
    fn()                                   # warm-up
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n


def rollout_worker(job):
    """(s per env step with the agent, s per env step with random actions, s per goal unrendered,
    s per goal rendered) in one process."""
    ckpt, task, steps = job
    torch.set_num_threads(1)
    Env, _ = tasks.get(task)
    env, plain = Env(use_camera_obs=True), Env(use_camera_obs=False)
    agent = E.Agent(ckpt)
    t0 = time.perf_counter()
    goal, _ = E.trial_goal(env, task, 0, 0, expert_env=plain)
    t_fast = time.perf_counter() - t0
    t0 = time.perf_counter()
    E.trial_goal(env, task, 0, 0)
    t_slow = time.perf_counter() - t0
    out = [speed.env_seconds(E, env, agent if use_agent else None, goal, steps) / steps for use_agent in (True, False)]
    return (*out, t_fast, t_slow)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--dataset", default="data/coffee_image.hdf5")
    p.add_argument("--task", default="coffee")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--steps", type=int, default=10, help="training steps timed per round and mode")
    p.add_argument("--env-steps", type=int, default=100, help="env steps timed per worker and kind")
    p.add_argument("--rounds", type=int, default=2)
    a = p.parse_args()
    tmp = tempfile.mkdtemp()
    vip_steps = T.SubgoalArgs().vip_steps       # 02's default, or a few steps for the throwaway demos
    if not os.path.exists(a.dataset):
        a.dataset, vip_steps = os.path.join(tmp, "coffee_image.hdf5"), 20   # a step costs the same whatever VIP learnt
        D.collect(D.Args(task=a.task, n=3, images=True, workers=min(a.workers, 3), out=a.dataset))
    common = dict(task=a.task, policy="pds-l1", dataset=a.dataset, subgoals={"vip_steps": vip_steps})
    cfg = {"state": T.at_scale("course", obs="state", **common),       # the same demos, read as state
           "features": T.at_scale("course", obs="image", image_encoder="frozen", **common),
           "joint": T.at_scale("course", obs="image", image_encoder="joint", **common)}
    base = cfg["features"].planner
    cfg["multi"] = dataclasses.replace(cfg["features"], planner=dataclasses.replace(base, latent=7 * base.latent))
    for k, args in cfg.items():
        T.prepare(args) if k != "multi" else None                    # labels (and, for images, the VIP encoder); a no-op when up to date
    torch.set_num_threads(1)
    steps = {k: train_step(v) for k, v in cfg.items()}
    steps["bc"], bc_cfg = bc_update(a.dataset)
    best = {k: np.inf for k in steps}
    for _ in range(a.rounds):
        for k, fn in steps.items():
            best[k] = min(best[k], seconds_per(fn, max(2, a.steps // (5 if k == "joint" else 1))))
    # a 1-step features checkpoint for the rollouts (an agent's speed does not depend on its weights)
    run = os.path.join(tmp, "run")
    ckpt = T.train(dataclasses.replace(cfg["features"], steps=1, run=run, threads=1))
    with mp.get_context("spawn").Pool(a.workers) as pool:
        outs = [pool.map(rollout_worker, [(ckpt, a.task, a.env_steps)] * a.workers) for _ in range(a.rounds)]
    agent, rand, fast, slow = np.min(np.array([np.max(o, 0) for o in outs]), 0)   # slowest worker, best round
    H, cell_steps, n_roll = tasks.get(a.task)[0].horizon_default, cfg["features"].steps, 60
    train_min = cell_steps * best["features"] / 60
    eval_min = n_roll * (fast + H * agent) / a.workers / 60
    print(f"{a.task}, torch 1 thread per process, {a.workers} rollout workers, dataset {a.dataset}")
    for k, v in best.items():
        print(f"  train step {k:8s} {1e3 * v:8.1f} ms")
    print(f"  env step   agent    {1e3 * agent:8.1f} ms   random {1e3 * rand:.1f} ms")
    print(f"  goal       unrendered {fast:6.1f} s   rendered {slow:.1f} s")
    print(f"features / state step  = {best['features'] / best['state']:.2f}x   (target: about 1)")
    print(f"joint / features step  = {best['joint'] / best['features']:.0f}x   (what the frozen features save)")
    print(f"agent / random env step = {agent / rand:.2f}x   (rendering both cameras is the rest)")
    print(f"unrendered / rendered goal = {fast / slow:.2f}x")
    print(f"BC-pretrained encoder (once per dataset): {bc_cfg.updates} updates x {1e3 * best['bc']:.0f} ms = "
          f"{bc_cfg.updates * best['bc'] / 60:.1f} min, {bc_cfg.updates * best['bc'] / 600:.1f} min per cell of ten")
    print(f"projected course image cell: train {train_min:.1f} min + evaluate {eval_min:.1f} min (every rollout to "
          f"the {H}-step horizon) = {train_min + eval_min:.1f} min   (target <= 25)")
    horizons = [tasks.get(t)[0].horizon_default for t in importlib.import_module("08_multitask").MIMICGEN_TASKS]
    multi_train, multi_eval = cell_steps * best["multi"] / 60, sum(30 * (fast + h * agent) for h in horizons) / a.workers / 60
    print(f"multi / features step  = {best['multi'] / best['features']:.2f}x   (l_t 7 x wider: the GMM prior's head)")
    print(f"projected course multi-task cell: train {multi_train:.1f} min + evaluate {multi_eval:.1f} min (7 tasks x 30 "
          f"rollouts, each to its horizon) = {multi_train + multi_eval:.1f} min")


if __name__ == "__main__":
    main()
