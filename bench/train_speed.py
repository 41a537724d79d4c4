"""Training throughput at robomimic's BC-RNN-GMM sizes, against a bare loop in the same run.

    python bench/train_speed.py [--dataset data/coffee.hdf5] [--steps 20] [--rounds 3]

Sizes: LSTM 2 x 400, sequence 10, batch 100, state observations (05_train.py's `paper`
scale). Samples/s (a sample = one length-10 window) of
  policy   this project's policy-only training step (04_policy.Policy, the goal baseline)
  bare     a reference: plain torch.nn.LSTM + linear GMM head (torch.distributions) + Adam
           on pre-built tensors of the same shapes
  batch    this project's batch assembly from the dataset (05_train.make_batch, to tensors)
  full     the planner + policy joint step (pds-l1)
Targets (issue 5): policy >= 0.9x bare; batch >= 5x policy. Best of `rounds`, interleaved,
so a burst of other work on a shared machine hits both sides alike. Asserts nothing.
"""
import argparse
import importlib
import os
import sys
import tempfile
import time

import numpy as np
import torch
import torch.distributions as td

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
D = importlib.import_module("01_data")
P = importlib.import_module("04_policy")
T = importlib.import_module("05_train")


def timed(fn, steps):
    fn()                                   # warm-up
    t0 = time.perf_counter()
    for _ in range(steps):
        fn()
    return steps / (time.perf_counter() - t0)


def bare_loop(in_dim, act_dim=7, hidden=400, modes=5, B=100, L=10):
    """The reference: no project code at all."""
    lstm = torch.nn.LSTM(in_dim, hidden, 2, batch_first=True)
    head = torch.nn.Linear(hidden, modes * (1 + 2 * act_dim))
    opt = torch.optim.Adam(list(lstm.parameters()) + list(head.parameters()), lr=1e-4)
    x, a = torch.randn(B, L, in_dim), torch.rand(B, L, act_dim) * 2 - 1

    def step():
        h, _ = lstm(x)
        o = head(h)
        logits, rest = o[..., :modes], o[..., modes:].reshape(B, L, modes, 2, act_dim)
        mu, std = torch.tanh(rest[..., 0, :]), torch.nn.functional.softplus(rest[..., 1, :]) + 1e-4
        dist = td.MixtureSameFamily(td.Categorical(logits=logits), td.Independent(td.Normal(mu, std), 1))
        loss = -dist.log_prob(a).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    return step


def project_steps(dataset, policy):
    args = T.resolve(T.Args(task="coffee", policy=policy, scale="paper", dataset=dataset))
    data, stats = T.load_arrays(args)
    spec = T.model_spec(args, data, stats)
    models = T.build_models(spec)
    opt = torch.optim.Adam(T.trainable(models), lr=1e-4)
    rng = np.random.default_rng(0)
    starts = lambda: rng.integers(len(data["seq"]), size=spec["batch"])
    fixed = T.make_batch(data, starts(), False, "cpu")

    def train_step():
        loss, _, _ = T.joint_loss(models, fixed, 1.0, args, spec)
        opt.zero_grad()
        loss.backward()
        opt.step()
    return train_step, (lambda: T.make_batch(data, starts(), False, "cpu")), spec


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--dataset", default="data/coffee.hdf5")
    p.add_argument("--steps", type=int, default=20)
    p.add_argument("--rounds", type=int, default=3)
    a = p.parse_args()
    if not os.path.exists(a.dataset):
        tmp = tempfile.mkdtemp()
        a.dataset = os.path.join(tmp, "coffee.hdf5")
        D.collect(D.Args(task="coffee", n=4, workers=2, out=a.dataset))
    S = importlib.import_module("02_subgoals")
    S.label(a.dataset, S.Args(dataset=a.dataset))
    policy_step, batch_step, spec = project_steps(a.dataset, "goal")
    full_step, _, _ = project_steps(a.dataset, "pds-l1")
    bare = bare_loop(2 * spec["obs_dim"], hidden=spec["hidden"])
    B = spec["batch"]
    best = {"policy": 0.0, "bare": 0.0, "batch": 0.0, "full": 0.0}
    for _ in range(a.rounds):
        best["bare"] = max(best["bare"], B * timed(bare, a.steps))
        best["policy"] = max(best["policy"], B * timed(policy_step, a.steps))
        best["batch"] = max(best["batch"], B * timed(batch_step, 20 * a.steps))
        best["full"] = max(best["full"], B * timed(full_step, a.steps))
    print(f"sizes: LSTM {spec['layers']}x{spec['hidden']}, seq 10, batch {B}, state obs ({spec['obs_dim']} dims), "
          f"torch threads {torch.get_num_threads()}")
    for k, v in best.items():
        print(f"  {k:8s} {v:10.0f} samples/s")
    print(f"policy / bare  = {best['policy'] / best['bare']:.2f}x   (target >= 0.9)")
    print(f"batch / policy = {best['batch'] / best['policy']:.1f}x   (target >= 5)")
    print(f"full / policy  = {best['full'] / best['policy']:.2f}x   (the planner's cost)")


if __name__ == "__main__":
    main()
