"""mlp's leaky ReLUs run in place: the same outputs, gradients and second-order gradients as
out-of-place activations, bit for bit (the backward reads the sign from the output, which for a
positive slope is the input's)."""

from __future__ import annotations

import copy

import pytest
import torch
from torch import nn

from mtirl.nets import mlp


def _pair(in_dim: int) -> tuple[nn.Sequential, nn.Sequential]:
    torch.manual_seed(3)
    net = mlp(in_dim, (64, 64), 2)
    out_of_place = copy.deepcopy(net)
    for m in out_of_place:
        if isinstance(m, nn.LeakyReLU):
            m.inplace = False
    return net, out_of_place


def test_activations_are_in_place():
    acts = [m for m in mlp(20, (32, 32), 1) if isinstance(m, nn.LeakyReLU)]
    assert len(acts) == 2 and all(m.inplace and m.negative_slope == 0.01 for m in acts)


@pytest.mark.parametrize("in_dim", [8, 20])  # a thin first layer and a plain one
def test_gradients_equal_out_of_place_bit_for_bit(in_dim):
    net, ref = _pair(in_dim)
    x = torch.randn(300, in_dim)
    x[:5] = 0.0  # rows whose pre-activations sit at the bias alone
    outs = []
    for m in (net, ref):
        y = m(x)
        loss = (y ** 2).sum()
        grads = torch.autograd.grad(loss, list(m.parameters()), create_graph=True)
        flat = torch.cat([g.reshape(-1) for g in grads])
        v = torch.linspace(-1, 1, flat.numel())
        hvp = torch.autograd.grad(flat @ v, list(m.parameters()))  # a double backward
        outs.append((y, flat, torch.cat([h.reshape(-1) for h in hvp])))
    for a, b in zip(*outs, strict=True):
        assert torch.equal(a, b)


def test_a_thin_first_layer_hands_its_product_on_not_a_view():
    # an in-place activation on a view would make autograd copy its gradient into a zeroed
    # buffer (CopySlices) at every backward
    net = mlp(8, (32,), 1)
    assert net[0](torch.randn(10, 8))._base is None
