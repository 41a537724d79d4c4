"""Evaluation speed: env steps/s with the trained agent in the loop against the same workers
stepping the env with random actions, measured in the same run.

    MUJOCO_GL=egl python bench/eval_speed.py [--checkpoint runs/coffee/state/pds-l1/checkpoint.pt]
                                             [--workers 2] [--steps 300] [--rounds 3]

Each worker (one core, as 06_eval.py's) runs `steps` env steps from a fixed initial state,
resetting (untimed) when an episode ends, first with random actions, then with the agent choosing
every action (planner re-planning each step + LSTM policy). Without a checkpoint an agent
is trained for one step in a temporary folder (its speed does not depend on its weights).
Target: agent >= 0.8x random. Also the agent's steps on an env with the numpy controller substep
(`lean="python"`, "today") against the default compiled one. Best of `rounds`. Asserts nothing.
"""
import argparse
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

E = importlib.import_module("06_eval")
T = importlib.import_module("05_train")


def worker(job):
    ckpt, task, steps, use_agent, lean = job
    torch.set_num_threads(1)
    env = tasks.make(task, lean=lean)
    agent = E.Agent(ckpt) if use_agent else None
    goal = E.initial_state(env, 0, 0)
    return steps, env_seconds(E, env, agent, goal, steps)


def env_seconds(E, env, agent, goal, steps):
    """Seconds inside `steps` env steps from trial (0, 0)'s initial state, the agent (toward `goal`)
    choosing every action, or random actions without one; resets are not timed (bench/image_cell.py too)."""
    rng = np.random.default_rng(0)
    obs = E.initial_state(env, 0, 0)
    if agent:
        agent.reset(goal)
    for _ in range(5):                          # warm-up
        env.step(rng.uniform(-1, 1, 7))
    total = 0.0
    for _ in range(steps):
        t0 = time.perf_counter()
        a = agent.act(obs) if agent else rng.uniform(-1, 1, 7)
        obs, _, done, _ = env.step(a)
        total += time.perf_counter() - t0
        if done:                                # only the agent ever gets there
            obs = E.initial_state(env, 0, 0)
            if agent:
                agent.reset(goal)
    return total


def rate(pool, ckpt, task, steps, workers, use_agent, lean=True):
    t0 = time.perf_counter()
    out = pool.map(worker, [(ckpt, task, steps, use_agent, lean)] * workers)
    wall = time.perf_counter() - t0
    return sum(s for s, _ in out) / max(t for _, t in out), wall


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--checkpoint", default="runs/coffee/state/course/pds-l1/checkpoint.pt")
    p.add_argument("--task", default="coffee")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--rounds", type=int, default=3)
    a = p.parse_args()
    if not os.path.exists(a.checkpoint):
        tmp = tempfile.mkdtemp()
        data = "data/coffee.hdf5" if os.path.exists("data/coffee.hdf5") else os.path.join(tmp, "coffee.hdf5")
        T.train(T.at_scale("course", task=a.task, policy="pds-l1", run=tmp, steps=1, demos=4, dataset=data))
        a.checkpoint = os.path.join(tmp, "checkpoint.pt")
    best = {"random": 0.0, "agent": 0.0, "agent, numpy substep": 0.0}
    with mp.get_context("spawn").Pool(a.workers) as pool:
        for _ in range(a.rounds):
            for kind in best:
                r, _ = rate(pool, a.checkpoint, a.task, a.steps, a.workers, kind != "random",
                            "python" if "numpy" in kind else True)
                best[kind] = max(best[kind], r)
    print(f"{a.task}, {a.workers} workers x {a.steps} steps, checkpoint {a.checkpoint}")
    for k, v in best.items():
        print(f"  {k:7s} {v:8.0f} env steps/s (all workers)")
    print(f"agent / random = {best['agent'] / best['random']:.2f}x   (target >= 0.8)")
    print(f"rollout steps with the compiled substep: {best['agent'] / best['agent, numpy substep']:.2f}x today "
          f"(the numpy substep's)")


if __name__ == "__main__":
    main()
