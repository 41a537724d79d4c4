"""Training throughput at robomimic's BC-RNN-GMM sizes, against a bare loop in the same run.

    python bench/train_speed.py [--dataset data/coffee.hdf5] [--steps 20] [--rounds 3]

Sizes: LSTM 2 x 400, sequence 10, batch 100, state observations (05_train.py's `paper`
scale). Samples/s (a sample = one length-10 window) of
  policy   this project's policy-only training step (04_policy.Policy, the goal baseline)
  bare     a reference: plain torch.nn.LSTM + linear GMM head (torch.distributions) + Adam
           on pre-built tensors of the same shapes
  batch    this project's batch assembly from the dataset (05_train.make_batch, to tensors)
  full     the planner + policy joint step (pds-l1)
Targets: policy >= 0.9x bare; batch >= 5x policy. Best of `rounds`, interleaved,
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
S = importlib.import_module("02_subgoals")
T = importlib.import_module("05_train")


def timed(fn, steps):
    fn()                                   # warm-up
    t0 = time.perf_counter()
    for _ in range(steps):
        fn()
    return steps / (time.perf_counter() - t0)


def bare_loop(in_dim, hidden, layers, modes, B, L, act_dim=7):
    """The reference: no project code at all (sizes from the configuration)."""
    lstm = torch.nn.LSTM(in_dim, hidden, layers, batch_first=True)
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
    args = T.at_scale("paper", task="coffee", policy=policy, dataset=dataset)
    data, stats = T.load_arrays(args)
    dims = T.data_dims(data)
    models = T.build_models(args, dims)
    opt = torch.optim.Adam(T.trainable(models), lr=args.lr)
    rng = np.random.default_rng(0)
    starts = lambda: rng.integers(len(data["seq"]), size=args.batch)
    fixed = T.make_batch(data, starts(), "state", "cpu")

    def train_step():
        loss, _, _ = T.joint_loss(models, fixed, args.planner.beta, args)
        opt.zero_grad()
        loss.backward()
        opt.step()
    return train_step, (lambda: T.make_batch(data, starts(), "state", "cpu")), args, dims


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
    S.label(a.dataset, S.Args())
    policy_step, batch_step, cfg, dims = project_steps(a.dataset, "goal")
    full_step, _, _, _ = project_steps(a.dataset, "pds-l1")
    net = cfg.policy_net
    B = cfg.batch
    bare = bare_loop(2 * dims["obs_dim"], net.hidden, net.layers, net.modes, B, net.seq_len)
    best = {"policy": 0.0, "bare": 0.0, "batch": 0.0, "full": 0.0}
    for _ in range(a.rounds):
        best["bare"] = max(best["bare"], B * timed(bare, a.steps))
        best["policy"] = max(best["policy"], B * timed(policy_step, a.steps))
        best["batch"] = max(best["batch"], B * timed(batch_step, 20 * a.steps))
        best["full"] = max(best["full"], B * timed(full_step, a.steps))
    print(f"sizes: LSTM {net.layers}x{net.hidden}, seq {net.seq_len}, batch {B}, state obs ({dims['obs_dim']} dims), "
          f"torch threads {torch.get_num_threads()}")
    for k, v in best.items():
        print(f"  {k:8s} {v:10.0f} samples/s")
    print(f"policy / bare  = {best['policy'] / best['bare']:.2f}x   (target >= 0.9)")
    print(f"batch / policy = {best['batch'] / best['policy']:.1f}x   (target >= 5)")
    print(f"full / policy  = {best['full'] / best['policy']:.2f}x   (the planner's cost)")


if __name__ == "__main__":
    main()
