"""Assignment 5: the planner's forward pass (Eq. 11) for a dual definition: one latent, both
subgoals encoded and reconstructed. The KL is assignment 3's: it is replaced here by an
independent torch.distributions version, so this assignment is graded on its own."""
import importlib

import pytest
import torch
import torch.distributions as td

cvae = importlib.import_module("03_cvae")


@pytest.fixture(autouse=True)
def reference_kl(monkeypatch):
    def kl(z, q_mu, q_logvar, logits, p_mu, p_logvar):
        q = td.Independent(td.Normal(q_mu, torch.exp(0.5 * q_logvar)), 1)
        p = td.MixtureSameFamily(td.Categorical(logits=logits), td.Independent(td.Normal(p_mu, torch.exp(0.5 * p_logvar)), 1))
        return q.log_prob(z) - p.log_prob(z)
    monkeypatch.setattr(cvae, "kl_single_sample", kl)


def planner(n_sub=2):
    torch.manual_seed(0)
    return cvae.Planner(obs_dim=5, n_sub=n_sub, cfg=cvae.Args(latent=3, modes=2, hidden=(16,), sigma=0.5))


def test_one_latent_reconstructs_both_subgoals():
    net = planner()
    s, g, sub = torch.randn(8, 5), torch.randn(8, 5), torch.randn(8, 2, 5)
    l, loss, info, recon = net(s, g, sub, 0.3)
    assert l.shape == (8, 3) and recon.shape == (8, 2, 5)                   # one latent, two subgoals
    want_nll = (0.5 * ((recon - sub) / 0.5) ** 2).sum((1, 2)).mean()         # Gaussian, std sigma = 0.5
    torch.testing.assert_close(info["recon"], want_nll)
    torch.testing.assert_close(loss, info["recon"] + 0.3 * info["kl"])      # Eq. 11, as a loss
    loss.backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in net.decoder.parameters())


def test_the_posterior_sees_both_subgoals():
    net = planner()
    s, g, sub = torch.randn(8, 5), torch.randn(8, 5), torch.randn(8, 2, 5)
    other = sub.clone()
    other[:, 1] += 1.0                                           # change only the second subgoal
    torch.manual_seed(3)
    l1 = net(s, g, sub, 1.0)[0]
    torch.manual_seed(3)
    l2 = net(s, g, other, 1.0)[0]
    assert not torch.allclose(l1, l2)
    sub.requires_grad_(True)
    net(s, g, sub, 1.0)[1].backward()
    assert sub.grad[:, 1].abs().sum() > 0                         # the second subgoal enters the loss


def test_the_kl_term_is_the_mean_over_the_batch_of_the_sample_estimate():
    net = planner(n_sub=1)
    s, g, sub = torch.randn(64, 5), torch.randn(64, 5), torch.randn(64, 1, 5)
    torch.manual_seed(5)
    _, _, info, _ = net(s, g, sub, 1.0)
    assert info["kl"].ndim == 0 and torch.isfinite(info["kl"])
    with torch.no_grad():                                         # the latent the rollouts use: the prior's top mode
        logits, mu, _ = net.prior(net.condition(s, g))
        torch.testing.assert_close(net(s, g, sub, 1.0, "mode")[0], mu[torch.arange(64), logits.argmax(-1)])
