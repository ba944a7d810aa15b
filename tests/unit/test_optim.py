"""mtirl.optim.Adam against torch.optim.Adam: the same parameters, bit for bit."""

from __future__ import annotations

import copy

import torch

from mtirl.nets import mlp
from mtirl.optim import Adam


def _pair(seed: int = 0, dtype: torch.dtype = torch.float32):
    torch.manual_seed(seed)
    net = mlp(7, (32, 16), 3).to(dtype)
    return net, copy.deepcopy(net)


def _train(net, opt, steps: int, seed: int, dtype=torch.float32) -> None:
    gen = torch.Generator().manual_seed(seed)
    for _ in range(steps):
        x = torch.randn(64, 7, generator=gen, dtype=dtype)
        y = torch.randn(64, 3, generator=gen, dtype=dtype)
        loss = ((net(x) - y) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()


def test_matches_torch_adam_bit_for_bit() -> None:
    for dtype, lr in ((torch.float32, 1e-3), (torch.float64, 3e-2)):
        ours_net, torch_net = _pair(dtype=dtype)
        _train(ours_net, Adam(ours_net.parameters(), lr=lr), 60, seed=1, dtype=dtype)
        _train(torch_net, torch.optim.Adam(torch_net.parameters(), lr=lr), 60, seed=1, dtype=dtype)
        for a, b in zip(ours_net.parameters(), torch_net.parameters()):
            assert torch.equal(a, b)
        # the parameters moved (a no-op optimiser would also "match" an untrained copy)
        assert not torch.equal(next(ours_net.parameters()), next(_pair(dtype=dtype)[0].parameters()))


def test_state_dict_is_torch_layout_both_ways() -> None:
    ours_net, torch_net = _pair()
    ours, theirs = Adam(ours_net.parameters(), lr=1e-3), torch.optim.Adam(torch_net.parameters(), lr=1e-3)
    _train(ours_net, ours, 10, seed=2)
    _train(torch_net, theirs, 10, seed=2)
    # torch's saved state continues in ours, and ours in torch's, with identical results
    a_net, b_net = copy.deepcopy(torch_net), copy.deepcopy(ours_net)
    a = Adam(a_net.parameters(), lr=1e-3)
    a.load_state_dict(copy.deepcopy(theirs.state_dict()))
    b = torch.optim.Adam(b_net.parameters(), lr=1e-3)
    b.load_state_dict(copy.deepcopy(ours.state_dict()))
    _train(a_net, a, 10, seed=3)
    _train(b_net, b, 10, seed=3)
    for p, q in zip(a_net.parameters(), b_net.parameters()):
        assert torch.equal(p, q)
    assert float(ours.state_dict()["state"][0]["step"]) == 10.0


def test_skips_parameters_without_gradient_and_refuses_foreign_state() -> None:
    net, _ = _pair()
    opt = Adam(net.parameters())
    frozen = list(net.parameters())[0].detach().clone()
    loss = net[-1](torch.randn(4, 16)).sum()  # only the last layer gets gradients
    loss.backward()
    opt.step()
    assert torch.equal(list(net.parameters())[0], frozen)
    assert set(opt.state) == {len(opt.params) - 2, len(opt.params) - 1}
    other = Adam(mlp(2, (4,), 1).parameters())
    try:
        other.load_state_dict(opt.state_dict())
    except ValueError as exc:
        assert "parameters" in str(exc)
    else:
        raise AssertionError("a state for another network was accepted")


def test_tensors_with_different_step_counts_match_torch_adam() -> None:
    """After some tensors missed a step (no gradient), each keeps its own count, as in torch."""
    ours_net, torch_net = _pair(seed=4)
    ours, theirs = Adam(ours_net.parameters(), lr=1e-2), torch.optim.Adam(torch_net.parameters(), lr=1e-2)
    gen = torch.Generator().manual_seed(6)
    for step in range(12):
        x = torch.randn(32, 7, generator=gen)
        for net, opt in ((ours_net, ours), (torch_net, theirs)):
            opt.zero_grad()
            # the first three steps train only the last layer
            out = net[-1](net[:-1](x).detach()) if step < 3 else net(x)
            out.square().mean().backward()
            opt.step()
    for a, b in zip(ours_net.parameters(), torch_net.parameters()):
        assert torch.equal(a, b)
    assert {s["step"] for s in ours.state.values()} == {9.0, 12.0}
