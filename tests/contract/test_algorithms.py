"""Every registered algorithm on every built-in suite (discrete grid2, continuous reacher2): a few
iterations, finite losses, metric keys, valid actions, and a state_dict round trip that continues
identically."""

import io
import math

import pytest
import torch
from mtirl_tasks.grid2 import Grid2
from mtirl_tasks.reacher2 import Reacher2, Reacher2Config

from mtirl import registry
from mtirl.api import AlgorithmContext, Policy
from mtirl.demos import make_demos
from mtirl.errors import ConfigError
from mtirl.rollout import collect

ALGORITHMS = sorted(registry.entries("algorithm"))


SUITES = {"grid2": lambda: Grid2(), "reacher2": lambda: Reacher2(Reacher2Config(horizon=12))}


@pytest.fixture(scope="module", params=sorted(SUITES))
def suite_demos(request):
    suite = SUITES[request.param]()
    return suite, make_demos(suite, 4, seed=0, terminal="absorbing")


def rollouts(suite, algo, seed):
    if not algo.uses_rollouts:
        return None
    env = suite.make_env(4, seed)
    task = torch.as_tensor(env.task_ids)
    try:
        return collect(env, algo.policy(), algo.context(task), horizon=suite.spec.horizon,
                       terminal="absorbing", deterministic=False,
                       generator=torch.Generator().manual_seed(seed))
    finally:
        env.close()


def build(name, suite, seed=0):
    cls = registry.load_algorithm(name)
    return cls(AlgorithmContext(suite.spec, seed, 5, tabular=suite.tabular()), cls.Config())


@pytest.mark.parametrize("name", ALGORITHMS)
def test_algorithm_contract(name, suite_demos):
    suite, demos = suite_demos
    if registry.load_algorithm(name).requires_tabular and suite.tabular() is None:
        with pytest.raises(ConfigError, match="tabular"):  # refused, with one line
            build(name, suite)
        return
    algo = build(name, suite)
    assert isinstance(algo.policy(), Policy)
    for it in range(3):
        metrics = algo.update(demos, rollouts(suite, algo, it))
        assert metrics, "update returns metrics"
        for key, value in metrics.items():
            assert "/" in key or key == "beta", f"metric {key!r} is not group/name"
            assert math.isfinite(value), f"{key} = {value}"
    losses = [k for k in metrics if k.endswith("loss")]
    assert losses, "at least one loss is reported"
    if algo.uses_rollouts:
        assert {"disc/loss", "gen/kl", "gen/entropy", "gen/value_loss"} <= metrics.keys()

    # acting: valid actions for every task's context
    env = suite.make_env(3, 0)
    obs = torch.as_tensor(env.reset(seed=0)[0])
    env.close()
    task = torch.tensor([0, 0, 0, 1, 1, 1])
    ctx = algo.context(task) if algo.n_codes is None else algo.code_context(task % algo.n_codes)
    acts = algo.policy().act(obs, ctx, deterministic=True)
    if suite.spec.discrete:
        assert acts.shape == (6,) and acts.dtype == torch.int64 and ((acts >= 0) & (acts < 4)).all()
    else:
        assert acts.shape == (6, 2) and acts.dtype == torch.float32 and torch.isfinite(acts).all()
    done = torch.zeros(6, dtype=torch.bool)
    if algo.learns_reward:
        r = algo.reward(obs, acts, obs, done, ctx)
        assert r.shape == (6,) and torch.isfinite(r).all()
    else:
        with pytest.raises(NotImplementedError):
            algo.reward(obs, acts, obs, done, ctx)
    # the declared capabilities hold: a value function exactly where has_value says so
    if algo.has_value:
        v = algo.value(obs, ctx)
        assert v.shape == (6,) and torch.isfinite(v).all()
    else:
        with pytest.raises(NotImplementedError):
            algo.value(obs, ctx)
    # beta is logged by exactly the methods that have one
    assert ("beta" in metrics) == hasattr(algo.config, "beta")

    # state_dict round trip through torch.save / torch.load(weights_only=True)
    batch = rollouts(suite, algo, 7)
    buf = io.BytesIO()
    torch.save(algo.state_dict(), buf)
    buf.seek(0)
    other = build(name, suite, seed=9)
    other.load_state_dict(torch.load(buf, weights_only=True))
    assert algo.update(demos, batch) == other.update(demos, batch)
    assert_same(algo.state_dict(), other.state_dict())


def assert_same(a, b, path="state"):
    if isinstance(a, dict):
        assert a.keys() == b.keys(), path
        for k in a:
            assert_same(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list | tuple):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            assert_same(x, y, f"{path}[{i}]")
    elif isinstance(a, torch.Tensor):
        assert torch.equal(a, b), path
    else:
        assert a == b, path
