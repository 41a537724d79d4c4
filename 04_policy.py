"""04 - The action policy: a GMM-RNN over observation features and the subgoal embedding (Sec. IV-B).

The low-level policy pi_l(a_t | s_t, l_t, history) of Fig. 1 is robomimic's BC-RNN-GMM:
an LSTM (2 layers) reads, at each step, the observation features and the planner's
subgoal embedding l_t; a Gaussian-mixture head turns the LSTM output into an action
distribution,

    pi(a | h) = sum_k w_k N(a; tanh(mu_k), diag(sigma_k^2)),  sigma_k = softplus(.) + 1e-4,

with K = 5 modes, trained by maximum likelihood on length-10 windows. At evaluation the
std is replaced by 1e-4 ("low-noise eval", robomimic): a mode is drawn by its weight and
its mean is (almost) the action. The LSTM state is reset every 10 steps at rollout, as the
training windows are 10 long. The goal-conditioned baseline is the same network fed the
goal's features instead of l_t.

Interface (what 05_train.py and 06_eval.py use):
  forward(batch) -> (loss, info)   batch: obs (B, T, ...), cond (B, T, C), actions, pad_mask
  act(obs, cond) -> action         one step, numpy in and out, LSTM state kept
  reset()                          forget the LSTM state (start of a rollout)

Sections
  1. The GMM head and its log-likelihood
  2. Observation encoders: the normalised state vector, or two camera encoders + proprio
  3. The policy
  4. `python 04_policy.py DATASET`: behaviour cloning of the goal-conditioned baseline

Run
  python 04_policy.py data/coffee.hdf5 --steps 300   # ~1 min: the action NLL falls

Imports 01_data.py and 02_subgoals.py (the FrameEncoder of encoders/vip.py); imported by 05_train.py.
"""
import importlib
from dataclasses import dataclass, field
from typing import Annotated

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
import tyro
from tqdm import tqdm

from common import cli, scales

data = importlib.import_module("01_data")
subgoals = importlib.import_module("02_subgoals")

PROPRIO_KEYS = ["robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos"]


@dataclass
class Args:
    """The action policy's architecture, each robomimic's BC-RNN-GMM default (the paper's
    policy), once. 05_train.py nests this as `--policy-net.*`."""
    hidden: cli.Count = scales.PAPER["policy_net.hidden"]
    """LSTM hidden size, state observations (robomimic BC-RNN: 400; the course's: common/scales.py)"""
    image_hidden: cli.Count = scales.PAPER["policy_net.image_hidden"]
    """LSTM hidden size, image observations (robomimic BC-RNN: 1000)"""
    layers: cli.Count = 2
    """LSTM layers (robomimic BC-RNN)"""
    modes: cli.Count = 5
    """GMM modes (robomimic BC-RNN-GMM)"""
    seq_len: cli.Count = 10
    """training window length; the LSTM state is reset this often at rollout (robomimic)"""
    min_std: cli.NonNegative = 1e-4
    """floor added to each softplus std of the GMM (robomimic's min_std)"""
    eval_std: cli.NonNegative = 1e-4
    """std of the chosen mode at rollout (robomimic's low-noise evaluation)"""
    image_feat: cli.Count = 64
    """features per camera from each frame encoder (image observations)"""


@dataclass
class Run:
    """Behaviour cloning of the goal-conditioned baseline on a dataset: a short demonstration run."""
    dataset: cli.DatasetPath
    """dataset to clone (state observations)"""
    policy_net: Annotated[Args, tyro.conf.OmitArgPrefixes] = field(default_factory=Args)
    steps: cli.Count = 300
    """gradient steps"""
    batch: cli.Count = 64
    """windows per step (05_train.py trains with robomimic's 100)"""
    lr: cli.Positive = 1e-3
    """Adam learning rate (higher than robomimic's 1e-4, so a short run shows the fall)"""
    seed: cli.Natural = 0
    """seed"""
    device: str = "cpu"
    """cpu | cuda"""


# ============================================================================ 1. GMM head
class GMMHead(nn.Module):
    """h (..., H) -> logits (..., K), means (..., K, A) tanh-squashed, stds (..., K, A)."""

    def __init__(self, hidden, act_dim, modes, min_std):
        super().__init__()
        self.K, self.A, self.min_std = modes, act_dim, min_std
        self.out = nn.Linear(hidden, modes * (1 + 2 * act_dim))

    def forward(self, h):
        o = self.out(h)
        logits = o[..., :self.K]
        mu, s = o[..., self.K:].unflatten(-1, (self.K, 2, self.A)).unbind(-2)
        return logits, torch.tanh(mu), F.softplus(s) + self.min_std


def gmm_log_prob(a, logits, mu, std):
    """log sum_k w_k prod_j N(a_j; mu_kj, std_kj); a (..., A), logits (..., K), mu/std (..., K, A)."""
    # BEGIN SOLUTION (assignment 4)
    z = (a.unsqueeze(-2) - mu) / std                                         # (..., K, A)
    log_n = (-0.5 * z ** 2 - torch.log(std) - 0.5 * np.log(2 * np.pi)).sum(-1)   # (..., K)
    return torch.logsumexp(F.log_softmax(logits, -1) + log_n, -1)            # (...,)
    # END SOLUTION


# ============================================================================ 2. Observation encoders
class ObsEncoder(nn.Module):
    """state: the normalised low-dim vector as it is (B, T, D) -> (B, T, D).
    image: per camera a FrameEncoder (encoders/vip.py) -> 64 features, concatenated with the
    normalised proprio vector (robomimic uses ResNet-18 + spatial softmax; DEVIATION: a
    4-layer conv keeps CPU training possible)."""

    def __init__(self, obs_dim, image, feat, cameras=("agentview_image", "robot0_eye_in_hand_image")):
        super().__init__()
        self.image, self.cameras = image, list(cameras)
        if image:
            self.convs = nn.ModuleDict({c: subgoals.FrameEncoder(feat) for c in self.cameras})
            self.dim = feat * len(self.cameras) + obs_dim
        else:
            self.dim = obs_dim

    def forward(self, obs):
        if not self.image:
            return obs
        x = obs["proprio"]                                                   # (B, T, P)
        lead = x.shape[:-1]
        feats = [self.convs[c](obs[c].flatten(0, 1)).view(*lead, -1) for c in self.cameras]
        return torch.cat(feats + [x], -1)                                    # (B, T, 2F + P)


class NoGoal(nn.Module):
    """BC-RNN's "goal encoder": the goal removed, an empty cond (B, 0), so the LSTM reads the observation only."""

    def forward(self, g):
        return g.new_zeros(len(g), 0)


# ============================================================================ 3. Policy
class Policy(nn.Module):
    """LSTM over [observation features, cond] -> GMM over actions. cond is the planner's
    l_t (subgoal-conditioned) or the goal's features (goal-conditioned baseline)."""

    def __init__(self, obs_dim, cond_dim, cfg, image=False, act_dim=7, wide=None):
        """cfg: this chapter's Args. The LSTM is cfg.image_hidden wide for image observations (wide,
        default `image`: also when the frames come in as frozen features, 05's course image mode)."""
        super().__init__()
        hidden = cfg.image_hidden if (image if wide is None else wide) else cfg.hidden
        self.encoder = ObsEncoder(obs_dim, image, cfg.image_feat)
        self.rnn = nn.LSTM(self.encoder.dim + cond_dim, hidden, cfg.layers, batch_first=True)
        self.head = GMMHead(hidden, act_dim, cfg.modes, cfg.min_std)
        self.seq_len, self.eval_std = cfg.seq_len, cfg.eval_std
        self.reset()

    def distribution(self, obs, cond, state=None):
        """GMM parameters for every step of a (B, T) sequence and the LSTM state after it."""
        x = torch.cat([self.encoder(obs), cond], -1)                         # (B, T, F + C)
        h, state = self.rnn(x, state)                                        # (B, T, H)
        return self.head(h), state

    def forward(self, batch):
        """Negative log-likelihood of the demonstrated actions over valid (unpadded) steps.
        DEVIATION: robomimic also scores the padded repeats at episode ends; we mask them."""
        (logits, mu, std), _ = self.distribution(batch["obs"], batch["cond"])
        log_p = gmm_log_prob(batch["actions"], logits, mu, std)             # (B, T)
        m = batch["pad_mask"].float()
        loss = -(log_p * m).sum() / m.sum()
        return loss, {"policy_nll": loss.detach()}

    def reset(self):
        self._state, self._t = None, 0

    @torch.inference_mode()
    def act(self, obs, cond):
        """One action for one step (obs as the encoder takes it, without the (B, T) axes).
        Low-noise eval: every std is eval_std (1e-4), a mode is drawn by its weight."""
        if self._t % self.seq_len == 0:
            self._state = None                      # docs/models.md: reset every 10 steps, as trained
        self._t += 1
        add_bt = (lambda v: v[None, None]) if not isinstance(obs, dict) else (lambda v: {k: x[None, None] for k, x in v.items()})
        x = torch.cat([self.encoder(add_bt(obs))[0], cond[None]], -1)      # (1, F + C)
        h, self._state = lstm_step(self.rnn, x, self._state)                # (1, H)
        logits, mu, _ = self.head(h[0])
        k = torch.multinomial(torch.softmax(logits, -1), 1)[0]              # a mode, by its weight
        a = mu[k] + self.eval_std * torch.randn_like(mu[k])
        return a.clamp(-1, 1).cpu().numpy()


def lstm_step(rnn, x, state=None):
    """One time step of a multi-layer nn.LSTM written out (PyTorch's gate order i, f, g, o):
        [i, f, g, o] = W_ih x + b_ih + W_hh h + b_hh;  c' = s(f) c + s(i) tanh(g);  h' = s(o) tanh(c')
    the same numbers as rnn(x[:, None], state), about 4x faster for one step on a CPU, where
    the policy must keep up with the simulator (bench/eval_speed.py). x (B, F) -> h' (B, H)."""
    # BEGIN SOLUTION (assignment 4)
    L, H = rnn.num_layers, rnn.hidden_size
    if state is None:
        state = (x.new_zeros(L, len(x), H), x.new_zeros(L, len(x), H))
    hs, cs = [], []
    for k in range(L):
        w_ih, w_hh = getattr(rnn, f"weight_ih_l{k}"), getattr(rnn, f"weight_hh_l{k}")
        gates = torch.addmm(getattr(rnn, f"bias_ih_l{k}") + getattr(rnn, f"bias_hh_l{k}"), x, w_ih.t())
        i, f, g, o = gates.addmm_(state[0][k], w_hh.t()).chunk(4, 1)
        c = torch.sigmoid(f) * state[1][k] + torch.sigmoid(i) * torch.tanh(g)
        x = torch.sigmoid(o) * torch.tanh(c)
        hs.append(x)
        cs.append(c)
    return x, (torch.stack(hs), torch.stack(cs))
    # END SOLUTION


# ============================================================================ 4. Standalone
def main(args):
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    keys = data.LOW_DIM_KEYS
    demos = data.load_demos(args.dataset, keys, "all")
    stats = data.normalization_stats(demos, keys)
    seq = data.SequenceDataset(demos, keys, args.policy_net.seq_len)
    x = torch.as_tensor(data.obs_vector(seq.arrays, stats, keys))           # (N, D)
    acts = torch.as_tensor(seq.arrays["actions"])
    goal_row = torch.as_tensor(seq.demo_end[seq.index_demo])                 # (N,)
    net = Policy(x.shape[1], x.shape[1], args.policy_net).to(args.device)
    opt = torch.optim.Adam(net.parameters(), lr=args.lr)
    first = None
    for step in (bar := tqdm(range(args.steps), desc="policy", unit="step")):
        rows, mask = seq.rows(rng.integers(len(seq), size=args.batch))
        rows = torch.as_tensor(rows)
        batch = {"obs": x[rows], "cond": x[goal_row[rows]], "actions": acts[rows],
                 "pad_mask": torch.as_tensor(mask)}
        loss, _ = net({k: v.to(args.device) for k, v in batch.items()})
        opt.zero_grad()
        loss.backward()
        opt.step()
        first = loss.item() if first is None else first
        bar.set_postfix(nll=f"{loss.item():.2f}")
    print(f"goal-conditioned BC: action NLL {first:.2f} -> {loss.item():.2f} after {args.steps} steps")
    return first, loss.item()


if __name__ == "__main__":
    cli.run(main, Run)
