"""bench/train_speed.py's FLOP count against counts written out by hand: torch's FlopCounterMode counts
nothing for the CPU's fused LSTM layer, so the bench adds it; a wrong formula would misstate the share of
peak docs/timings.md reports."""
import importlib.util
import os

import torch

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
spec = importlib.util.spec_from_file_location("train_speed", os.path.join(ROOT, "bench", "train_speed.py"))
train_speed = importlib.util.module_from_spec(spec)
spec.loader.exec_module(train_speed)


def lstm_by_hand(B, L, d, h, layers):
    """Per time step and layer, the gates are W_ih x (4h x d) and W_hh h (4h x h): 2 FLOP per multiply-add."""
    per_token = sum(2 * 4 * h * ((d if i == 0 else h) + h) for i in range(layers))
    return B * L * per_token


def test_lstm_flops_forward_and_backward():
    torch.manual_seed(0)
    B, L, d, h, layers = 3, 5, 7, 16, 2
    m = torch.nn.LSTM(d, h, layers, batch_first=True)
    x = torch.randn(B, L, d)
    with train_speed.flop_counter() as count:
        y = m(x)[0].sum()
        forward = count.get_total_flops()
        y.backward()
    assert forward == lstm_by_hand(B, L, d, h, layers)
    assert count.get_total_flops() == 3 * lstm_by_hand(B, L, d, h, layers)


def test_linear_flops_unchanged():
    """The added entries leave torch's own table alone: a linear layer is 2 x B x in x out forward."""
    lin = torch.nn.Linear(11, 13)
    with train_speed.flop_counter() as count:
        lin(torch.randn(4, 11))
    assert count.get_total_flops() == 2 * 4 * 11 * 13
