"""Assignment 3: the log-densities, the single-sample KL to a Gaussian mixture (Eq. 11) and the
cyclical KL weight, against torch.distributions and hand-worked numbers."""
import importlib

import numpy as np
import torch
import torch.distributions as td

cvae = importlib.import_module("03_cvae")


def mixture(logits, mu, logvar):
    return td.MixtureSameFamily(td.Categorical(logits=logits), td.Independent(td.Normal(mu, torch.exp(0.5 * logvar)), 1))


def test_log_densities_match_torch_distributions():
    torch.manual_seed(0)
    z, mu, logvar = torch.randn(6, 4), torch.randn(6, 4), torch.randn(6, 4)
    want = td.Independent(td.Normal(mu, torch.exp(0.5 * logvar)), 1).log_prob(z)
    torch.testing.assert_close(cvae.gaussian_log_prob(z, mu, logvar), want)
    logits, pm, pl = torch.randn(6, 3), torch.randn(6, 3, 4), torch.randn(6, 3, 4)
    torch.testing.assert_close(cvae.gmm_log_prob(z, logits, pm, pl), mixture(logits, pm, pl).log_prob(z))


def test_single_sample_kl_per_sample_and_in_expectation():
    torch.manual_seed(1)
    B, Z, K = 3, 2, 4
    q_mu, q_logvar = torch.randn(B, Z), torch.randn(B, Z) * 0.3
    logits, p_mu, p_logvar = torch.randn(B, K), torch.randn(B, K, Z), torch.randn(B, K, Z) * 0.3
    q = td.Independent(td.Normal(q_mu, torch.exp(0.5 * q_logvar)), 1)
    p = mixture(logits, p_mu, p_logvar)
    z = q.sample()
    torch.testing.assert_close(cvae.kl_single_sample(z, q_mu, q_logvar, logits, p_mu, p_logvar), q.log_prob(z) - p.log_prob(z))
    n = 40000                                                     # the estimator's mean is KL(q || p)
    zs = q.sample((n,))                                           # (n, B, Z)
    est = cvae.kl_single_sample(zs.flatten(0, 1), q_mu.repeat(n, 1), q_logvar.repeat(n, 1), logits.repeat(n, 1),
                                p_mu.repeat(n, 1, 1), p_logvar.repeat(n, 1, 1)).view(n, B).mean(0)
    other = q.sample((n,))                                        # an independent Monte Carlo estimate
    mc = (q.log_prob(other) - p.log_prob(other)).mean(0)
    torch.testing.assert_close(est, mc, atol=0.05, rtol=0)
    assert (est > 0).all()


def test_cyclical_beta_by_hand():
    # 100 steps, 4 cycles: a period of 25; R = 0.5 ramps beta over 12.5 steps, then it stays at its maximum
    got = [cvae.cyclical_beta(s, 100, 4, 0.5, 2.0) for s in (0, 6, 12, 13, 24, 25, 30, 99)]
    np.testing.assert_allclose(got, [0.0, 2 * 6 / 12.5, 2 * 12 / 12.5, 2.0, 2.0, 0.0, 2 * 5 / 12.5, 2.0])
    assert cvae.cyclical_beta(0, 10, 1, 1.0, 1.0) == 0.0 and cvae.cyclical_beta(5, 10, 1, 1.0, 1.0) == 0.5
