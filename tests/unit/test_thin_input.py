"""ThinInputLinear: a first layer with few inputs, the same function and gradients as nn.Linear
(its weight's gradient summed in another order)."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from mtirl import registry
from mtirl.nets import THIN_INPUTS, ThinInputLinear, layer_options, mlp
from mtirl.runner import RunConfig, RunSpec, build_algorithm


def _pair(in_dim: int, dtype: torch.dtype = torch.float64) -> tuple[nn.Sequential, nn.Sequential]:
    torch.manual_seed(5)
    thin = mlp(in_dim, (64, 64), 2).to(dtype)
    with layer_options(thin_input_grad=False):
        plain = mlp(in_dim, (64, 64), 2).to(dtype)
    plain.load_state_dict(thin.state_dict())  # the same keys either way
    return thin, plain


def test_thin_first_layers_only_and_the_option_turns_them_off():
    assert isinstance(mlp(THIN_INPUTS - 1, (32,), 1)[0], ThinInputLinear)
    assert type(mlp(THIN_INPUTS, (32,), 1)[0]) is nn.Linear
    assert [type(m) for m in mlp(8, (32, 32), 1) if isinstance(m, nn.Linear)] == [
        ThinInputLinear, nn.Linear, nn.Linear]
    assert type(mlp(8, (), 1)[0]) is ThinInputLinear  # a single layer is the first layer
    with layer_options(thin_input_grad=False):
        assert not any(isinstance(m, ThinInputLinear) for m in mlp(8, (32, 32), 1))
    assert isinstance(mlp(8, (32,), 1)[0], ThinInputLinear)  # the option ends with its block


def test_the_same_initial_parameters_as_nn_linear():
    torch.manual_seed(9)
    thin = mlp(8, (32, 32), 1)
    torch.manual_seed(9)
    with layer_options(thin_input_grad=False):
        plain = mlp(8, (32, 32), 1)
    for a, b in zip(thin.state_dict().values(), plain.state_dict().values(), strict=True):
        assert torch.equal(a, b)


@pytest.mark.parametrize("shape", [(640, 11), (5, 7, 8), (3, 4)])
def test_same_outputs_and_gradients_as_nn_linear(shape):
    thin, plain = _pair(shape[-1])
    gen = torch.Generator().manual_seed(1)
    x = torch.randn(*shape, generator=gen, dtype=torch.float64, requires_grad=True)
    y_thin, y_plain = thin(x), plain(x)
    torch.testing.assert_close(y_thin, y_plain, rtol=1e-12, atol=1e-12)
    g = torch.randn(y_thin.shape, generator=gen, dtype=torch.float64)
    dx_thin, *dp_thin = torch.autograd.grad(y_thin, [x, *thin.parameters()], g)
    dx_plain, *dp_plain = torch.autograd.grad(y_plain, [x, *plain.parameters()], g)
    torch.testing.assert_close(dx_thin, dx_plain, rtol=1e-12, atol=1e-12)
    for a, b in zip(dp_thin, dp_plain, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-12, atol=1e-12)
        assert a.is_contiguous()  # in the parameter's layout: flattening with view works


def test_second_order_gradients_match():
    """TRPO's Fisher-vector products with generator.fvp=autograd differentiate the gradient."""
    thin, plain = _pair(10)
    x = torch.randn(200, 10, dtype=torch.float64, generator=torch.Generator().manual_seed(2))
    v = [torch.randn_like(p) for p in thin.parameters()]
    hv = []
    for net in (thin, plain):
        params = list(net.parameters())
        grads = torch.autograd.grad(net(x).pow(2).sum(), params, create_graph=True)
        dot = sum((g * u).sum() for g, u in zip(grads, v, strict=True))
        hv.append(torch.autograd.grad(dot, params))
    for a, b in zip(*hv, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-10)


def test_the_run_setting_reaches_every_network_of_an_algorithm():
    suite = registry.load_suite("reacher2")()
    algo_cls = registry.load_algorithm("sgail")
    on = RunSpec("sgail", "reacher2", 0, RunConfig(), algo_cls.Config(), suite.config)
    algo = build_algorithm(algo_cls, on, suite)
    for net in (algo.learner.policy.net, algo.learner.value.net, algo.disc):
        assert any(isinstance(m, ThinInputLinear) for m in net.modules())
    off = RunSpec("sgail", "reacher2", 0, RunConfig(thin_input_grad=False), on.algo_config,
                  suite.config)
    algo = build_algorithm(algo_cls, off, suite)
    for net in (algo.learner.policy.net, algo.learner.value.net, algo.disc):
        assert not any(isinstance(m, ThinInputLinear) for m in net.modules())
