"""03 - The subgoal planner: a cVAE with a learned Gaussian-mixture prior (paper Sec. IV-B, Eq. 11).

The planner pi_h sees the current observation s_t and the final goal g and produces a
subgoal embedding l_t (Fig. 1). In training it is a conditional VAE over the labelled
subgoal g(s_t) of 02_subgoals.py:

    posterior  q_phi(l_t | g(s_t), s_t, g)      an MLP on [subgoal, s_t, g] -> Gaussian
    decoder    p_theta(g(s_t) | l_t, s_t, g)    an MLP (or a deconv net for images)
    prior      p_theta(l_t | s_t, g)            a learned, conditioned Gaussian mixture

    Eq. (11):  L_pi_h = E_q[log p(g(s_t) | l_t, s_t, g)] - beta KL(q || p_GMM)

(maximised; the code minimises its negative). The KL to a mixture has no closed form, so
it is estimated from the one posterior sample the decoder also uses. beta follows a
cyclical annealing schedule (Fu et al. 2019). For the dual definitions (PDS) one latent
reconstructs both subgoals. At rollout the latent comes from the prior: the mean of its
most probable mode (or a sample), re-planned at every step.

Sections
  1. Gaussian and mixture log-densities, the single-sample KL, the cyclical beta
  2. Networks: the GMM prior; the image encoder (shared by s_t, subgoal and goal) and decoder;
     a patch-GAN discriminator
  3. Planner: the cVAE and its loss (Eq. 11); planning at rollout
  4. `python 03_cvae.py DATASET`: the planner alone on a labelled dataset

Run
  python 03_cvae.py data/coffee.hdf5 --defs pds-l1 --steps 500   # ~1 min on 2 cores
  prints the reconstruction error of the subgoal decoded from the prior, against the
  error of guessing "the subgoal is the current state".

Imports 01_data.py and 02_subgoals.py; imported by 05_train.py (04_policy.py is independent).
"""
import importlib
import math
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


@dataclass
class Args:
    """The planner's architecture and loss, each the paper's (or robomimic's) default, once.
    05_train.py nests this as `--planner.*`."""
    latent: cli.Count = 64
    """latent size of l_t (Sec. IV-B: 64 in all methods)"""
    modes: cli.Count = 10
    """GMM prior modes (robomimic's default, learned weights)"""
    hidden: cli.Sizes = scales.PAPER["planner.hidden"]
    """MLP layer sizes of posterior, prior and decoder (robomimic's VAE defaults: 300, 400; the course's: common/scales.py)"""
    beta: cli.NonNegative = 1.0
    """maximum KL weight reached in each annealing cycle (Eq. 11)"""
    cycles: cli.Count = 4
    """cyclical annealing: number of cycles M (Fu et al. 2019)"""
    ratio: cli.Positive = 0.5
    """cyclical annealing: fraction R of each cycle spent ramping beta up (Fu et al. 2019)"""
    sigma: cli.Positive = 0.1
    """decoder standard deviation of the Gaussian likelihood (normalised units or pixels in [0, 1]); a
    DEVIATION: the paper does not give the decoder's likelihood, so it is a Gaussian of fixed std, not learnt"""
    gan_weight: cli.NonNegative = scales.PAPER["planner.gan_weight"]
    """patch-GAN weight on the decoded subgoal frames (image obs, Sec. IV-B: "a GAN is incorporated"; the
    paper gives no weight, 1 is pix2pix's; 0 turns it off, as the course scale does)"""
    vip_weight: cli.NonNegative = 1.0
    """VIP loss weight on the planner's frame embedding, for the time-I policy (image obs, Sec. IV-B)"""


@dataclass
class Run:
    """The planner alone on a labelled dataset (state observations): a short demonstration run."""
    dataset: cli.DatasetPath
    """labelled dataset (02_subgoals.py label writes the labels)"""
    defs: str = "pds-l1"
    """policy whose subgoals the planner learns (a dual one trains the shared-latent planner)"""
    planner: Annotated[Args, tyro.conf.OmitArgPrefixes] = field(default_factory=Args)
    steps: cli.Count = 500
    """gradient steps"""
    batch: cli.Count = 256
    """samples per step"""
    lr: cli.Positive = 1e-3
    """Adam learning rate"""
    seed: cli.Natural = 0
    """seed for initialisation and batches"""
    device: str = "cpu"
    """cpu | cuda"""


# DEVIATION (not in the paper): every log-variance, the posterior's and each prior mode's, is clamped to
# [-8, 4]. The paper gives no bound; without one a mode's variance can collapse and the single-sample KL
# estimate (Eq. 11, second term) runs to infinity.
LOGVAR_MIN, LOGVAR_MAX = -8.0, 4.0


# ============================================================================ 1. Densities
def gaussian_log_prob(z, mu, logvar):
    """log N(z; mu, diag exp(logvar)), summed over the last dimension."""
    # BEGIN SOLUTION (assignment 3)
    return -0.5 * (((z - mu) ** 2) * torch.exp(-logvar) + logvar + math.log(2 * math.pi)).sum(-1)
    # END SOLUTION


def gmm_log_prob(z, logits, mu, logvar):
    """log sum_k w_k N(z; mu_k, Sigma_k); z (B, Z), logits (B, K), mu/logvar (B, K, Z)."""
    # BEGIN SOLUTION (assignment 3)
    log_w = F.log_softmax(logits, -1)                                        # (B, K)
    return torch.logsumexp(log_w + gaussian_log_prob(z[:, None], mu, logvar), -1)   # (B,)
    # END SOLUTION


def kl_single_sample(z, q_mu, q_logvar, logits, p_mu, p_logvar):
    # Eq. (11): KL(q || p_GMM) ~ log q(l_t | g(s_t), s_t, g) - log p(l_t | s_t, g),  l_t ~ q
    # BEGIN SOLUTION (assignment 3)
    return gaussian_log_prob(z, q_mu, q_logvar) - gmm_log_prob(z, logits, p_mu, p_logvar)   # (B,)
    # END SOLUTION


def cyclical_beta(step, total, cycles, ratio, beta_max):
    """Fu et al. (2019): tau = (t mod ceil(T / M)) / (T / M); beta = tau / R while tau <= R, else 1."""
    # BEGIN SOLUTION (assignment 3)
    period = total / cycles
    tau = (step % math.ceil(period)) / period
    return beta_max * min(1.0, tau / ratio)
    # END SOLUTION


# ============================================================================ 2. Networks
def mlp(sizes, out):
    layers = []
    for a, b in zip(sizes[:-1], sizes[1:]):
        layers += [nn.Linear(a, b), nn.ReLU()]
    return nn.Sequential(*layers, nn.Linear(sizes[-1], out))


class GMMPrior(nn.Module):
    """p_theta(l | s_t, g): K modes with learned, condition-dependent weights, means and
    log-variances (robomimic's learned GMM prior)."""

    def __init__(self, cond_dim, hidden, latent, modes):
        super().__init__()
        self.K, self.Z = modes, latent
        self.net = mlp([cond_dim, *hidden], modes * (1 + 2 * latent))

    def forward(self, c):
        out = self.net(c)                                                    # (B, K (1 + 2Z))
        logits = out[:, :self.K]                                             # (B, K)
        mu, logvar = out[:, self.K:].view(-1, self.K, 2, self.Z).unbind(2)   # (B, K, Z) each
        return logits, mu, logvar.clamp(LOGVAR_MIN, LOGVAR_MAX)


class CameraEncoder(nn.Module):
    """Sec. IV-B's shared encoder over the image observation (Sec. III: the agent-view and the
    robot-hand-view image): (B, C, 84, 84, 3) uint8 -> (B, C dim), one FrameEncoder (encoders/vip.py)
    applied to each camera's frame."""

    def __init__(self, dim):
        super().__init__()
        self.frame = subgoals.FrameEncoder(dim)

    def forward(self, x):
        return self.frame(x.flatten(0, 1)).view(len(x), -1)                  # (B, C dim)


class ImageDecoder(nn.Module):
    """[l_t, condition] -> n subgoal frames, (B, n, 84, 84, 3) in [0, 1]: a linear layer to
    (64, 6, 6) and four stride-2 transposed convs (6 -> 11 -> 21 -> 42 -> 84), mirroring the
    FrameEncoder of encoders/vip.py."""

    def __init__(self, in_dim, n=1):
        super().__init__()
        self.n = n
        self.fc = nn.Linear(in_dim, 64 * 6 * 6)
        self.net = nn.Sequential(
            nn.ReLU(), nn.ConvTranspose2d(64, 64, 3, 2, 1), nn.ReLU(),                 # (B, 64, 11, 11)
            nn.ConvTranspose2d(64, 64, 3, 2, 1), nn.ReLU(),                            # (B, 64, 21, 21)
            nn.ConvTranspose2d(64, 32, 3, 2, 1, output_padding=1), nn.ReLU(),          # (B, 32, 42, 42)
            nn.ConvTranspose2d(32, 3 * n, 5, 2, 2, output_padding=1), nn.Sigmoid())    # (B, 3n, 84, 84)

    def forward(self, x):
        y = self.net(self.fc(x).view(-1, 64, 6, 6))                          # (B, 3n, 84, 84)
        return y.view(-1, self.n, 3, 84, 84).permute(0, 1, 3, 4, 2)          # (B, n, 84, 84, 3)


class PatchDiscriminator(nn.Module):
    """Patch GAN (Isola et al. 2017): (B, 84, 84, 3) in [0, 1] -> (B, 10, 10) real/fake logits."""

    def __init__(self):
        super().__init__()
        self.net = nn.Sequential(
            nn.Conv2d(3, 32, 4, 2, 1), nn.LeakyReLU(0.2),                  # (B, 32, 42, 42)
            nn.Conv2d(32, 64, 4, 2, 1), nn.LeakyReLU(0.2),                 # (B, 64, 21, 21)
            nn.Conv2d(64, 64, 4, 2, 1), nn.LeakyReLU(0.2),                 # (B, 64, 10, 10)
            nn.Conv2d(64, 1, 3, 1, 1))                                     # (B, 1, 10, 10)

    def forward(self, x):
        return self.net(x.permute(0, 3, 1, 2) - 0.5)[:, 0]


# ============================================================================ 3. Planner
class Planner(nn.Module):
    """The cVAE of Fig. 1. Inputs are normalised state vectors (B, D) for `state`, or both
    cameras' frames (B, C, 84, 84, 3) uint8 for `image`, for s_t, g and each of the n_sub
    subgoals (n_sub = 2 for a dual definition: one latent, both reconstructed)."""

    def __init__(self, obs_dim, n_sub, cfg, image=False, embed_dim=0):
        """cfg: this chapter's Args; embed_dim: the image encoder's size (02's VIP size)."""
        super().__init__()
        latent, hidden = cfg.latent, tuple(cfg.hidden)
        self.image, self.n_sub, self.sigma, self.latent = image, n_sub, cfg.sigma, latent
        self.cams = len(data.IMAGE_KEYS) if image else 1
        if image:
            # Sec. IV-B: one encoder shared by the observation, subgoal and goal images (each camera's)
            self.encoder = CameraEncoder(embed_dim)
            feat = self.cams * embed_dim
        else:
            self.encoder = nn.Identity()
            feat = obs_dim
        cond = 2 * feat                                                      # [s_t, g]
        self.posterior = mlp([n_sub * feat + cond, *hidden], 2 * latent)
        self.prior = GMMPrior(cond, hidden, latent, cfg.modes)
        if image:
            self.decoder = nn.Sequential(mlp([latent + cond, *hidden], hidden[-1]), ImageDecoder(hidden[-1], n_sub * self.cams))
        else:
            self.decoder = mlp([latent + cond, *hidden[::-1]], n_sub * obs_dim)

    def condition(self, s, g):
        return torch.cat([self.encoder(s), self.encoder(g)], -1)            # (B, 2F)

    def decode(self, l, c):
        """Predicted subgoal(s): (B, n_sub, D) states, or (B, n_sub, C, 84, 84, 3) frames in [0, 1]."""
        out = self.decoder(torch.cat([l, c], -1))
        return out.reshape(len(l), self.n_sub, self.cams, 84, 84, 3) if self.image else out.view(len(l), self.n_sub, -1)

    def forward(self, s, g, sub, beta, policy_latent="posterior"):
        """s, g: (B, ...); sub: (B, n_sub, ...). Returns the latent the policy reads in
        training, the loss, its terms and the reconstruction. policy_latent (05's
        --train-latent, docs/models.md): posterior (l_t ~ q, the policy's gradient reaching
        q), detached (l_t ~ q, no gradient), prior (l_t ~ p(l | s_t, g), a sample) or mode
        (the prior's top-mode mean, what a rollout uses; for validation)."""
        # BEGIN SOLUTION (assignment 5)
        c = self.condition(s, g)                                             # (B, 2F)
        B = len(c)
        e_sub = self.encoder(sub.flatten(0, 1)).view(B, -1)                  # (B, n_sub C F) images, (B, n_sub D) states
        q_mu, q_logvar = self.posterior(torch.cat([e_sub, c], -1)).chunk(2, -1)
        q_logvar = q_logvar.clamp(LOGVAR_MIN, LOGVAR_MAX)
        # reparameterisation: l_t = mu + sigma * eps
        l = q_mu + torch.exp(0.5 * q_logvar) * torch.randn_like(q_mu)        # (B, Z)
        recon = self.decode(l, c)
        target = sub.float() / 255.0 if self.image else sub
        # Eq. (11), first term: -log p(g(s_t) | l_t, s_t, g), Gaussian with std sigma (up to a constant)
        nll = 0.5 * (((recon - target) / self.sigma) ** 2).flatten(1).sum(-1).mean()
        # Eq. (11), second term: beta KL(q || p_GMM), single-sample estimate
        prior = self.prior(c)
        kl = kl_single_sample(l, q_mu, q_logvar, *prior).mean()
        info = {"recon": nll, "kl": kl, "mse": ((recon - target) ** 2).mean()}
        # END SOLUTION
        if policy_latent not in LATENTS:
            raise ValueError(f"policy_latent {policy_latent!r} is not one of {LATENTS}")
        l_pol = (l if policy_latent == "posterior" else l.detach() if policy_latent == "detached"
                 else prior_latent(*prior, sample=policy_latent == "prior"))
        return l_pol, nll + beta * kl, info, recon

    @torch.inference_mode()
    def plan(self, s, g, sample=False, decode=True):
        """l_t from the prior p(l | s_t, g): the mean of the most probable mode, or a sample
        (mode by its weight, then the Gaussian). Returns (l_t (B, Z), decoded subgoals or None)."""
        c = self.condition(s, g)
        l = prior_latent(*self.prior(c), sample=sample)
        return l, (self.decode(l, c) if decode else None)


LATENTS = ("posterior", "detached", "prior", "mode")   # what Planner.forward can hand the policy


def prior_latent(logits, mu, logvar, sample):
    """A latent from the GMM prior: the mean of its most probable mode, or a sample (a mode
    by its weight, then its Gaussian, reparameterised: a gradient reaches that mode's mu, sigma)."""
    pick = torch.arange(len(mu))
    if not sample:
        return mu[pick, logits.argmax(-1)]                                   # (B, Z)
    k = torch.distributions.Categorical(logits=logits).sample()              # (B,)
    return mu[pick, k] + torch.exp(0.5 * logvar[pick, k]) * torch.randn_like(mu[pick, k])


def discriminator_losses(disc, fake, real):
    """Patch-GAN terms (non-saturating): the generator's loss on `fake` and the discriminator's
    loss on detached fake vs real frames; both (B, 84, 84, 3) in [0, 1]."""
    bce = F.binary_cross_entropy_with_logits
    out_fake = disc(fake)
    g_loss = bce(out_fake, torch.ones_like(out_fake))
    d_fake, d_real = disc(fake.detach()), disc(real)
    d_loss = bce(d_fake, torch.zeros_like(d_fake)) + bce(d_real, torch.ones_like(d_real))
    return g_loss, d_loss


# ============================================================================ 4. Standalone
def subgoal_arrays(demos, labels, stats, keys):
    """Flat arrays over all steps: x (N, D) normalised state, sub_rows (N, n_sub) and
    goal_row (N,) global row indices of each step's subgoal(s) and its demo's final step."""
    x, sub_rows, goal_row, start = [], [], [], 0
    for n, d in demos.items():
        T = len(d["actions"])
        x.append(data.obs_vector(d["obs"], stats, keys))
        idx = labels[n]                                                      # (T, n_sub)
        sub_rows.append(start + idx)
        goal_row.append(np.full(T, start + T - 1))
        start += T
    return np.concatenate(x), np.concatenate(sub_rows), np.concatenate(goal_row)


def main(args):
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    name = subgoals.canonical(args.defs)
    if not subgoals.parts(name):
        raise data.UserError("the goal-conditioned policy has no planner; pass --defs with a subgoal definition.")
    keys = data.LOW_DIM_KEYS
    labels = subgoals.load_labels(args.dataset, subgoals.parts(name))
    demos = data.load_demos(args.dataset, keys, "all")
    stats = data.normalization_stats(demos, keys)
    x, sub_rows, goal_row = subgoal_arrays(demos, labels, stats, keys)
    cfg = args.planner
    net = Planner(x.shape[1], sub_rows.shape[1], cfg).to(args.device)
    opt = torch.optim.Adam(net.parameters(), lr=args.lr)
    X = torch.as_tensor(x, device=args.device)
    for step in (bar := tqdm(range(args.steps), desc="planner", unit="step")):
        r = torch.as_tensor(rng.integers(len(x), size=args.batch), device=args.device)
        beta = cyclical_beta(step, args.steps, cfg.cycles, cfg.ratio, cfg.beta)
        _, loss, info, _ = net(X[r], X[goal_row[r.cpu()]], X[sub_rows[r.cpu()]], beta)
        opt.zero_grad()
        loss.backward()
        opt.step()
        bar.set_postfix(recon=f"{info['recon'].item():.1f}", kl=f"{info['kl'].item():.2f}", beta=f"{beta:.2f}")
    net.eval()
    r = rng.integers(len(x), size=min(2048, len(x)))
    _, pred = net.plan(X[r], X[goal_row[r]])
    target = X[sub_rows[r]]
    err = ((pred - target) ** 2).mean().item()
    copy = ((X[r][:, None] - target) ** 2).mean().item()
    print(f"{name}: subgoal MSE (normalised units) from the prior's top mode {err:.3f}; "
          f"'subgoal = current state' {copy:.3f}")
    return err, copy


if __name__ == "__main__":
    cli.run(main, Run)
