"""UniqueRowsMLP: each distinct input row evaluated once, same function and gradients."""

from __future__ import annotations

import pytest
import torch

from mtirl import nets, registry
from mtirl.api import AlgorithmContext
from mtirl.nets import MIN_ROWS, UniqueRowsMLP, forward_from, mlp, unique_row_groups
from mtirl.runner import RunConfig, RunSpec, algorithm_context


def _one_hot_rows(n: int, cells: int, seed: int = 0) -> torch.Tensor:
    gen = torch.Generator().manual_seed(seed)
    x = torch.zeros(n, cells + 2)
    x[torch.arange(n), torch.randint(cells, (n,), generator=gen)] = 1.0
    x[torch.arange(n), cells + torch.randint(2, (n,), generator=gen)] = 1.0
    return x


def _pair(in_dim: int, out_dim: int, dtype: torch.dtype = torch.float32
          ) -> tuple[torch.nn.Sequential, torch.nn.Sequential]:
    """A plain and a distinct-row MLP with the same parameters. The gradient tests run in
    float64, so that the two summation orders agree far below their tolerances (in float32 a sum
    over 800 rows already differs by about 1e-6 between orders)."""
    torch.manual_seed(3)
    plain = mlp(in_dim, (32, 32), out_dim).to(dtype)
    unique = mlp(in_dim, (32, 32), out_dim, unique_rows=True).to(dtype)
    unique.load_state_dict(plain.state_dict())
    return plain, unique


def test_groups_are_exact_and_cover_every_row():
    x = _one_hot_rows(800, 20)
    first, inverse = unique_row_groups(x)
    assert torch.equal(x[first][inverse], x)
    assert len(first) == len(torch.unique(x, dim=0))


def test_groups_refused_when_rows_do_not_repeat_or_are_few():
    assert unique_row_groups(torch.randn(3000, 7)) is None
    few = _one_hot_rows(MIN_ROWS - 1, 5)
    assert unique_row_groups(few) is None
    assert unique_row_groups(few, min_rows=0) is not None


def _halves(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    return torch.cat([a, b], -1)


def test_forward_from_remembers_the_grouping_for_the_same_unchanged_sources():
    x = _one_hot_rows(800, 30)
    a, b = x[:, :16].clone(), x[:, 16:].clone()
    plain, unique = _pair(x.shape[1], 3)
    calls = []

    def build(u: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
        calls.append(1)
        return _halves(u, v)

    first = forward_from(unique, build, a, b)
    again = forward_from(unique, build, a, b)
    assert len(calls) == 1  # built and grouped once
    assert torch.equal(first, again) and torch.equal(first, unique(x))
    torch.testing.assert_close(first, plain(x), rtol=1e-5, atol=1e-6)
    # a trained network on the remembered rows: the new parameters' outputs, not the old ones
    with torch.no_grad():
        for p in unique.parameters():
            p.mul_(1.5)
    assert torch.equal(forward_from(unique, build, a, b), unique(x)) and len(calls) == 1
    # a source changed in place is built again
    b[:5] = 0.0
    changed = forward_from(unique, build, a, b)
    assert len(calls) == 2 and torch.equal(changed, unique(_halves(a, b)))
    # other tensors with the same values are other sources; a dead source's entry is dropped
    before = len(nets._MEMO)
    c = b.clone()
    forward_from(unique, build, a, c)
    assert len(calls) == 3 and len(nets._MEMO) == before + 1
    del c
    assert len(nets._MEMO) == before


def test_forward_from_keeps_gradients_and_the_plain_paths():
    x = _one_hot_rows(800, 30).double()
    a, b = x[:, :10].clone(), x[:, 10:].clone()
    weights = torch.randn(800, 2, generator=torch.Generator().manual_seed(5), dtype=torch.float64)
    plain, unique = _pair(x.shape[1], 2, torch.float64)
    for _ in range(2):  # the second pass reads the remembered rows
        for p in (*plain.parameters(), *unique.parameters()):
            p.grad = None
        (plain(x) * weights).sum().backward()
        (forward_from(unique, _halves, a, b) * weights).sum().backward()
        for p, u in zip(plain.parameters(), unique.parameters()):
            torch.testing.assert_close(u.grad, p.grad, rtol=1e-5, atol=1e-6)
    # a plain network, inference-mode tensors and a source that needs its gradient are called
    # directly
    assert torch.equal(forward_from(plain, _halves, a, b), plain(x))
    with torch.inference_mode():
        ai, bi = a.clone(), b.clone()
        assert torch.equal(forward_from(unique, _halves, ai, bi), unique(x))
    a.requires_grad_(True)
    y = forward_from(unique, _halves, a, b)
    (y * weights).sum().backward()
    assert a.grad is not None and a.grad.abs().sum() > 0


def test_same_outputs_and_gradients_as_the_plain_mlp():
    x = _one_hot_rows(800, 30).double()
    weights = torch.randn(800, 4, generator=torch.Generator().manual_seed(4), dtype=torch.float64)
    plain, unique = _pair(x.shape[1], 4, torch.float64)
    assert isinstance(unique, UniqueRowsMLP) and not isinstance(plain, UniqueRowsMLP)
    y_plain, y_unique = plain(x), unique(x)
    torch.testing.assert_close(y_unique, y_plain, rtol=1e-6, atol=1e-7)
    (y_plain * weights).sum().backward()
    (y_unique * weights).sum().backward()
    for p, u in zip(plain.parameters(), unique.parameters()):
        torch.testing.assert_close(u.grad, p.grad, rtol=1e-5, atol=1e-6)


def test_second_order_gradients_match():
    """TRPO's Fisher-vector product differentiates through a gradient."""
    x = _one_hot_rows(600, 25, seed=1).double()
    plain, unique = _pair(x.shape[1], 3, torch.float64)

    def hvp(net):
        logp = torch.log_softmax(net(x), -1)
        kl = (logp.exp().detach() * (logp.detach() - logp)).sum(-1).mean()
        params = list(net.parameters())
        grads = torch.autograd.grad(kl, params, create_graph=True)
        v = [torch.ones_like(g) for g in grads]
        return torch.autograd.grad(sum((g * vi).sum() for g, vi in zip(grads, v)), params)

    for a, b in zip(hvp(plain), hvp(unique)):
        torch.testing.assert_close(b, a, rtol=1e-4, atol=1e-6)


def test_input_that_needs_its_gradient_takes_the_plain_pass():
    x = _one_hot_rows(800, 10).requires_grad_(True)
    assert unique_row_groups(x.detach()) is not None
    plain, unique = _pair(x.shape[1], 1)
    unique(x).sum().backward()
    g_unique = x.grad.clone()
    x.grad = None
    plain(x).sum().backward()
    assert torch.equal(g_unique, x.grad)  # every row its own input gradient, duplicates too


def test_batched_leading_dimensions_and_checkpoints():
    x = _one_hot_rows(800, 12).reshape(20, 40, -1)
    assert unique_row_groups(x) is not None
    plain, unique = _pair(x.shape[-1], 2)
    torch.testing.assert_close(unique(x), plain(x), rtol=1e-6, atol=1e-7)
    assert list(unique.state_dict()) == list(plain.state_dict())


def test_grid2_networks_use_it_and_the_run_setting_turns_it_off():
    suite = registry.load_suite("grid2")()
    assert suite.spec.finite_states
    spec = RunSpec("sgail", "grid2", 0, RunConfig(), registry.load_algorithm("sgail").Config(),
                   suite.config)
    algo = registry.load_algorithm("sgail")(algorithm_context(spec, suite), spec.algo_config)
    assert isinstance(algo.learner.policy.net, UniqueRowsMLP)
    assert isinstance(algo.learner.value.net, UniqueRowsMLP)
    off = RunSpec("sgail", "grid2", 0, RunConfig(unique_rows=False), spec.algo_config, suite.config)
    algo = registry.load_algorithm("sgail")(algorithm_context(off, suite), spec.algo_config)
    assert not isinstance(algo.learner.policy.net, UniqueRowsMLP)
    assert not any(isinstance(m, UniqueRowsMLP) for m in algo.disc.modules())


def test_continuous_suites_keep_the_plain_mlp():
    suite = registry.load_suite("reacher2")()
    assert not suite.spec.finite_states
    algo = registry.load_algorithm("sgail")(AlgorithmContext(suite.spec, 0, 10),
                                            registry.load_algorithm("sgail").Config())
    assert not isinstance(algo.learner.policy.net, UniqueRowsMLP)


def test_value_regression_on_distinct_rows_matches_the_plain_one():
    """The learner's value regression reads each minibatch from the distinct rows: same
    parameters after the regression as the plain per-row regression, up to summation order."""
    import dataclasses

    import numpy as np

    from mtirl.generator import GeneratorConfig, PolicyGradientLearner
    from mtirl.rollout import collect

    suite = registry.load_suite("grid2")()
    env = suite.make_env(32, 0)
    task = torch.as_tensor(np.asarray(env.task_ids))
    context = torch.nn.functional.one_hot(task, 2).float()
    learners = []
    for finite in (True, False):
        torch.manual_seed(0)
        spec = dataclasses.replace(suite.spec, finite_states=finite)
        learners.append(PolicyGradientLearner(spec, GeneratorConfig(value_minibatch=256), 2, seed=0))
    unique, plain = learners
    assert isinstance(unique.value.net, UniqueRowsMLP)
    plain.value.load_state_dict(unique.value.state_dict())
    batch = collect(env, plain.policy, context, horizon=suite.spec.horizon, terminal="absorbing",
                    deterministic=False, generator=torch.Generator().manual_seed(1), seed=1)
    targets = torch.randn(batch.valid.shape, generator=torch.Generator().manual_seed(2))
    m_unique = unique._update_value(batch, targets)
    m_plain = plain._update_value(batch, targets)
    assert m_unique["gen/value_loss"] == pytest.approx(m_plain["gen/value_loss"], rel=1e-4)
    for a, b in zip(unique.value.parameters(), plain.value.parameters()):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5)


def test_an_update_reuses_the_demonstrations_steps_and_their_groupings(monkeypatch):
    """The same demonstrations with the same contexts give the same flat Steps every update;
    other contexts give new ones. Within an update each batch's network inputs are grouped
    once, not once per pass (5 discriminator steps, TRPO's line search, ...)."""
    import numpy as np

    from mtirl.demos import get_demos
    from mtirl.rollout import collect

    suite = registry.load_suite("grid2")()
    spec = RunSpec("sgail", "grid2", 0, RunConfig(), registry.load_algorithm("sgail").Config(),
                   suite.config)
    algo = registry.load_algorithm("sgail")(algorithm_context(spec, suite), spec.algo_config)
    demos, _ = get_demos(suite, 30, 0, "absorbing")
    ctx = algo.expert_context(demos)
    first = algo.expert_steps(demos, ctx)
    assert algo.expert_steps(demos, ctx.clone()) is first
    assert algo.expert_steps(demos, 1.0 - ctx) is not first
    env = suite.make_env(64, 0)
    task = torch.as_tensor(np.asarray(env.task_ids))
    groupings = []
    original = nets.unique_row_groups
    monkeypatch.setattr(nets, "unique_row_groups", lambda x, *a: groupings.append(x.shape) or original(x, *a))
    for it in range(2):
        batch = collect(env, algo.policy(), algo.context(task), horizon=suite.spec.horizon,
                        terminal="absorbing", deterministic=False,
                        generator=torch.Generator().manual_seed(it), seed=it)
        groupings.clear()
        algo.update(demos, batch)
        # disc(e), disc(g), policy(e), policy(g), value(every step), policy(acting steps),
        # TRPO's Fisher sample (the value regression groups its batch itself); the
        # demonstrations' two only in the first update. Grouping at every pass made it 24.
        assert len(groupings) <= (7 if it == 0 else 5), groupings
    # what is remembered keeps neither the algorithm nor its batches alive
    import gc
    import weakref

    gone = weakref.ref(algo)
    del algo, batch, first
    gc.collect()
    assert gone() is None
