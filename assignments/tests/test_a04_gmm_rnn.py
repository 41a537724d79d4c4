"""Assignment 4: the GMM-RNN policy's action log-likelihood and the one-step LSTM, against
torch.distributions and nn.LSTM."""
import importlib

import torch
import torch.distributions as td
import torch.nn as nn

gmm_rnn = importlib.import_module("04_policy")


def test_action_log_likelihood_matches_torch_distributions():
    torch.manual_seed(0)
    B, T, K, A = 3, 4, 5, 7
    a = torch.rand(B, T, A) * 2 - 1
    logits, mu, std = torch.randn(B, T, K), torch.tanh(torch.randn(B, T, K, A)), torch.rand(B, T, K, A) + 0.05
    want = td.MixtureSameFamily(td.Categorical(logits=logits), td.Independent(td.Normal(mu, std), 1)).log_prob(a)
    torch.testing.assert_close(gmm_rnn.gmm_log_prob(a, logits, mu, std), want)


def test_lstm_step_equals_nn_lstm_over_several_steps():
    torch.manual_seed(1)
    rnn = nn.LSTM(6, 8, num_layers=2, batch_first=True)
    x = torch.randn(3, 5, 6)
    want, (h, c) = rnn(x)
    state = None
    for t in range(5):
        out, state = gmm_rnn.lstm_step(rnn, x[:, t], state)
        torch.testing.assert_close(out, want[:, t], atol=1e-6, rtol=1e-5)
    torch.testing.assert_close(state[0], h, atol=1e-6, rtol=1e-5)
    torch.testing.assert_close(state[1], c, atol=1e-6, rtol=1e-5)
