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

Imports 01_data.py and 02_subgoals.py (its FrameEncoder); imported by 05_train.py.
"""
import importlib
import sys
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
from tqdm import tqdm

D = importlib.import_module("01_data")
S = importlib.import_module("02_subgoals")

PROPRIO_KEYS = ["robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos"]


@dataclass
class Args:
    dataset: str = ""
    """dataset to clone (state observations)"""
    hidden: int = 400
    """LSTM hidden size (robomimic BC-RNN: 400 for state, 1000 for images)"""
    layers: int = 2
    """LSTM layers (robomimic BC-RNN)"""
    modes: int = 5
    """GMM modes (robomimic BC-RNN-GMM)"""
    seq_len: int = 10
    """training window length (robomimic)"""
    steps: int = 300
    """gradient steps"""
    batch: int = 100
    """windows per step (robomimic)"""
    lr: float = 1e-4
    """Adam learning rate (robomimic)"""
    seed: int = 0
    """seed"""
    device: str = "cpu"
    """cpu | cuda"""


MIN_STD = 1e-4          # robomimic's min_std
LOW_NOISE_STD = 1e-4    # robomimic's low-noise evaluation


# ============================================================================ 1. GMM head
class GMMHead(nn.Module):
    """h (..., H) -> logits (..., K), means (..., K, A) tanh-squashed, stds (..., K, A)."""

    def __init__(self, hidden, act_dim=7, modes=5):
        super().__init__()
        self.K, self.A = modes, act_dim
        self.out = nn.Linear(hidden, modes * (1 + 2 * act_dim))

    def forward(self, h):
        o = self.out(h)
        logits = o[..., :self.K]
        mu, s = o[..., self.K:].unflatten(-1, (self.K, 2, self.A)).unbind(-2)
        return logits, torch.tanh(mu), F.softplus(s) + MIN_STD


def gmm_log_prob(a, logits, mu, std):
    """log sum_k w_k prod_j N(a_j; mu_kj, std_kj); a (..., A), logits (..., K), mu/std (..., K, A)."""
    z = (a.unsqueeze(-2) - mu) / std                                         # (..., K, A)
    log_n = (-0.5 * z ** 2 - torch.log(std) - 0.5 * np.log(2 * np.pi)).sum(-1)   # (..., K)
    return torch.logsumexp(F.log_softmax(logits, -1) + log_n, -1)            # (...,)


# ============================================================================ 2. Observation encoders
class ObsEncoder(nn.Module):
    """state: the normalised low-dim vector as it is (B, T, D) -> (B, T, D).
    image: per camera a FrameEncoder (02_subgoals.py) -> 64 features, concatenated with the
    normalised proprio vector (robomimic uses ResNet-18 + spatial softmax; DEVIATION: a
    4-layer conv keeps CPU training possible)."""

    def __init__(self, obs_dim, image=False, cameras=("agentview_image", "robot0_eye_in_hand_image"), feat=64):
        super().__init__()
        self.image, self.cameras = image, list(cameras)
        if image:
            self.convs = nn.ModuleDict({c: S.FrameEncoder(feat) for c in self.cameras})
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


# ============================================================================ 3. Policy
class Policy(nn.Module):
    """LSTM over [observation features, cond] -> GMM over actions. cond is the planner's
    l_t (subgoal-conditioned) or the goal's features (goal-conditioned baseline)."""

    def __init__(self, obs_dim, cond_dim, act_dim=7, hidden=400, layers=2, modes=5, image=False, seq_len=10):
        super().__init__()
        self.encoder = ObsEncoder(obs_dim, image)
        self.rnn = nn.LSTM(self.encoder.dim + cond_dim, hidden, layers, batch_first=True)
        self.head = GMMHead(hidden, act_dim, modes)
        self.seq_len = seq_len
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
        Low-noise eval: every std is 1e-4, a mode is drawn by its weight."""
        if self._t % self.seq_len == 0:
            self._state = None                      # DESIGN.md 5: reset every 10 steps, as trained
        self._t += 1
        add_bt = (lambda v: v[None, None]) if not isinstance(obs, dict) else (lambda v: {k: x[None, None] for k, x in v.items()})
        x = torch.cat([self.encoder(add_bt(obs))[0], cond[None]], -1)      # (1, F + C)
        h, self._state = lstm_step(self.rnn, x, self._state)                # (1, H)
        logits, mu, _ = self.head(h[0])
        k = torch.multinomial(torch.softmax(logits, -1), 1)[0]              # a mode, by its weight
        a = mu[k] + LOW_NOISE_STD * torch.randn_like(mu[k])
        return a.clamp(-1, 1).cpu().numpy()


def lstm_step(rnn, x, state=None):
    """One time step of a multi-layer nn.LSTM written out (PyTorch's gate order i, f, g, o):
        [i, f, g, o] = W_ih x + b_ih + W_hh h + b_hh;  c' = s(f) c + s(i) tanh(g);  h' = s(o) tanh(c')
    the same numbers as rnn(x[:, None], state), about 4x faster for one step on a CPU, where
    the policy must keep up with the simulator (bench/eval_speed.py). x (B, F) -> h' (B, H)."""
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


# ============================================================================ 4. Standalone
def main(args):
    if not args.dataset:
        raise D.DataError("give a dataset, e.g. `python 04_policy.py data/coffee.hdf5`.")
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    keys = D.LOW_DIM_KEYS
    demos = D.load_demos(args.dataset, keys, "all")
    stats = D.normalization_stats(demos, keys)
    data = D.SequenceDataset(demos, keys, args.seq_len)
    x = torch.as_tensor(D.obs_vector(data.arrays, stats, keys))              # (N, D)
    acts = torch.as_tensor(data.arrays["actions"])
    goal_row = torch.as_tensor(data.demo_end[data.index_demo])               # (N,)
    net = Policy(x.shape[1], x.shape[1], hidden=args.hidden, layers=args.layers,
                 modes=args.modes, seq_len=args.seq_len).to(args.device)
    opt = torch.optim.Adam(net.parameters(), lr=args.lr)
    first = None
    for step in (bar := tqdm(range(args.steps), desc="policy", unit="step")):
        rows, mask = data.rows(rng.integers(len(data), size=args.batch))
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
    try:
        main(Args(**vars(D.build_parser(Args, __doc__.split("\n")[0], None, "dataset").parse_args())))
    except (D.DataError, KeyError) as e:
        print(f"error: {e.args[0] if e.args else e}", file=sys.stderr)
        sys.exit(2)
