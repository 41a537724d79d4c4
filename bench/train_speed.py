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

    python bench/train_speed.py --course [--dataset data/coffee.hdf5]

instead measures the main command's training step (pds-l1, state, the course scale) as 05 runs it: its
floating-point work (torch's FlopCounterMode over one step, forward and backward; 2 FLOP per multiply-add,
pointwise work not counted), where a step's wall time goes (batch, forward, backward, optimiser, and the
validation pass every --log-every steps, amortised), and its GFLOP/s against a 1024 x 1024 float32 matmul on
the same threads, the same run's practical peak. torch counts nothing for the CPU's fused LSTM layer
(aten.mkldnn_rnn_layer), so its two matmuls are counted here: 2 x tokens x 4h x (d + h) forward, twice that
backward (the gradients of the input and of the weights).
"""
import argparse
import importlib
import math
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


def matmul_peak(n=1024, calls=10):
    """GFLOP/s of an n x n float32 matmul on torch's threads: the practical peak the step is measured against."""
    x, y = torch.randn(n, n), torch.randn(n, n)
    return max(2 * n ** 3 * timed(lambda: torch.mm(x, y), calls) / 1e9 for _ in range(3))


def lstm_layer_flops(inp, w_ih, w_hh, *_, out_shape=None, **__):
    """One fused LSTM layer's forward (shapes: input (.., d), W_ih (4h, d), W_hh (4h, h)): its two matmuls."""
    return 2 * (math.prod(inp) // inp[-1]) * (w_ih[0] * w_ih[1] + w_hh[0] * w_hh[1])


def lstm_layer_backward_flops(inp, w_ih, w_hh, *_, out_shape=None, **__):
    return 2 * lstm_layer_flops(inp, w_ih, w_hh)


def flop_counter():
    """torch's FlopCounterMode with the fused LSTM layer counted (torch's own table has no entry for it)."""
    from torch.utils.flop_counter import FlopCounterMode
    aten = torch.ops.aten
    return FlopCounterMode(display=False, custom_mapping={aten.mkldnn_rnn_layer: lstm_layer_flops,
                                                          aten.mkldnn_rnn_layer_backward: lstm_layer_backward_flops})


def course_step(dataset, steps):
    """The main command's training step, part by part: {part: ms per step}, GFLOP per step, GFLOP/s, peak."""
    args = T.resolve(T.at_scale("course", task="coffee", policy="pds-l1", dataset=dataset))
    torch.set_num_threads(args.threads or torch.get_num_threads())
    data, stats = T.load_arrays(args)
    valid = T.load_arrays(args, "valid", stats)[0]
    models = T.build_models(args, T.data_dims(data))
    opt = torch.optim.Adam(T.trainable(models), lr=args.lr)
    rng = np.random.default_rng(0)
    starts = np.random.default_rng(1).integers(len(valid["seq"]), size=args.batch) if valid else None
    batch = T.make_batch(data, rng.integers(len(data["seq"]), size=args.batch), "state", "cpu")
    with flop_counter() as count:
        loss = T.joint_loss(models, batch, args.planner.beta, args)[0]
        loss.backward()
    gflop = count.get_total_flops() / 1e9
    aten, per_op = torch.ops.aten, count.get_flop_counts()["Global"]
    lstm = (per_op.get(aten.mkldnn_rnn_layer, 0) + per_op.get(aten.mkldnn_rnn_layer_backward, 0)) / 1e9
    opt.zero_grad()
    ms = {"batch": 0.0, "forward": 0.0, "backward": 0.0, "optimiser": 0.0, "validation (amortised)": 0.0}
    clock = lambda: time.perf_counter() * 1000
    for i in range(steps + 1):                     # the first is a warm-up
        t0 = clock()
        batch = T.make_batch(data, rng.integers(len(data["seq"]), size=args.batch), "state", "cpu")
        t1 = clock()
        loss = T.joint_loss(models, batch, args.planner.beta, args)[0]
        t2 = clock()
        opt.zero_grad()
        loss.backward()
        t3 = clock()
        opt.step()
        t4 = clock()
        if valid:
            T.valid_nll(models, valid, starts, args)
        t5 = clock()
        if i:
            for k, dt in zip(ms, (t1 - t0, t2 - t1, t3 - t2, t4 - t3, (t5 - t4) / args.log_every)):
                ms[k] += dt / steps
    return ms, (gflop, lstm), gflop / (sum(ms.values()) / 1000), matmul_peak(), args


def prepare(dataset):
    if not os.path.exists(dataset):
        tmp = tempfile.mkdtemp()
        dataset = os.path.join(tmp, "coffee.hdf5")
        D.collect(D.Args(task="coffee", n=4, workers=2, out=dataset))
    S.label(dataset, S.Args(), defs=S.parts("pds-l1"))   # what the two policies read (goal reads none)
    return dataset


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--dataset", default="data/coffee.hdf5")
    p.add_argument("--steps", type=int, default=20)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--course", action="store_true", help="the main command's training step: GFLOP, parts, peak")
    a = p.parse_args()
    a.dataset = prepare(a.dataset)
    if a.course:
        ms, (gflop, lstm), rate, peak, args = course_step(a.dataset, a.steps)
        print(f"course pds-l1 step (batch {args.batch}, torch threads {torch.get_num_threads()}): {gflop:.2f} GFLOP "
              f"({lstm:.2f} in the policy's LSTM layers), "
              f"{sum(ms.values()):.1f} ms -> {rate:.1f} GFLOP/s, {rate / peak:.2f} of a 1024^2 matmul's {peak:.1f}")
        for k, v in ms.items():
            print(f"  {k:24s} {v:7.1f} ms  {v / sum(ms.values()):4.0%}")
        return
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
