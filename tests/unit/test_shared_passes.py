"""The update's fewer policy passes give the numbers of separate passes, bit for bit."""

import copy

import pytest
import torch

from mtirl.generator.policies import CategoricalPolicy, ConditionedPolicy, GaussianPolicy
from mtirl.generator.trpo import trpo_step


def _batch(n=256, d=3, k=2, seed=0):
    torch.manual_seed(seed)
    return torch.randn(n, d), torch.eye(k)[torch.randint(k, (n,))]


@pytest.mark.parametrize("continuous", [False, True])
def test_distribution_and_fixed_is_distribution_twice(continuous):
    obs, ctx = _batch()
    pol = GaussianPolicy(3, 2, 2, (16,)) if continuous else CategoricalPolicy(3, 2, 4, (16,))
    live, fixed = pol.distribution_and_fixed(obs, ctx)
    with torch.no_grad():
        ref = pol.distribution(obs, ctx)
    actions = ref.sample()
    for dist in (live, fixed):
        assert torch.equal(dist.log_prob(actions), ref.log_prob(actions))
        assert torch.equal(dist.entropy(), ref.entropy())
    assert live.log_prob(actions).requires_grad
    assert not fixed.log_prob(actions).requires_grad and not fixed.entropy().requires_grad
    # the fixed one stays pi_old when the parameters move
    before = fixed.log_prob(actions).clone()
    with torch.no_grad():
        for p in pol.parameters():
            p.add_(0.1)
    assert torch.equal(fixed.log_prob(actions), before)


class OwnLogProb(GaussianPolicy):
    """A policy whose log_prob is not its distribution's: TRPO must call it."""

    calls = 0

    def log_prob(self, obs, context, actions):
        OwnLogProb.calls += 1
        return super().log_prob(obs, context, actions)


def _step(policy, obs, ctx, actions, adv):
    return trpo_step(policy, obs, ctx, actions, adv, max_kl=0.01, damping=0.1, cg_iters=10,
                     backtrack_steps=10)


@pytest.mark.parametrize("continuous", [False, True])
def test_trpo_reports_the_entropy_of_the_policy_it_leaves(continuous):
    obs, ctx = _batch(512)
    pol = GaussianPolicy(3, 2, 2, (32,)) if continuous else CategoricalPolicy(3, 2, 4, (32,))
    actions = pol.act(obs, ctx, deterministic=False)
    out = _step(pol, obs, ctx, actions, torch.randn(512))
    assert out["gen/step_accepted"] == 1.0
    with torch.no_grad():
        assert out["gen/entropy"] == pol.distribution(obs, ctx).entropy().mean().item()
    # a rejected step (a trust region too small for any of the line search's steps) leaves
    # pi_old, and its entropy is pi_old's
    start = copy.deepcopy(pol)
    rejected = trpo_step(pol, obs, ctx, actions, torch.randn(512), max_kl=1e-30, damping=0.1,
                         cg_iters=10, backtrack_steps=2)
    assert rejected["gen/step_accepted"] == 0.0
    assert all(torch.equal(a, b) for a, b in zip(pol.parameters(), start.parameters()))
    with torch.no_grad():
        assert rejected["gen/entropy"] == pol.distribution(obs, ctx).entropy().mean().item()


def test_trpo_calls_a_policys_own_log_prob_and_leaves_the_entropy_to_the_learner():
    obs, ctx = _batch(512)
    torch.manual_seed(3)
    plain, own = GaussianPolicy(3, 2, 2, (32,)), OwnLogProb(3, 2, 2, (32,))
    own.load_state_dict(plain.state_dict())
    actions, adv = torch.randn(512, 2), torch.randn(512)
    a, b = _step(plain, obs, ctx, actions, adv), _step(own, obs, ctx, actions, adv)
    assert OwnLogProb.calls >= 2  # the surrogate's gradient and the line search
    assert "gen/entropy" in a and "gen/entropy" not in b
    assert {k: v for k, v in a.items() if k != "gen/entropy"} == b
    assert all(torch.equal(p, q) for p, q in zip(plain.parameters(), own.parameters()))
    assert type(own).log_prob is not ConditionedPolicy.log_prob


def _sgail_on_grid2():
    import numpy as np

    from mtirl import registry
    from mtirl.demos import get_demos
    from mtirl.rollout import collect
    from mtirl.runner import RunConfig, RunSpec, algorithm_context

    suite = registry.load_suite("grid2")()
    spec = RunSpec("sgail", "grid2", 0, RunConfig(), registry.load_algorithm("sgail").Config(),
                   suite.config)
    algo = registry.load_algorithm("sgail")(algorithm_context(spec, suite), spec.algo_config)
    demos, _ = get_demos(suite, 30, 0, "absorbing")
    env = suite.make_env(16, 0)
    task = torch.as_tensor(np.asarray(env.task_ids))
    batch = collect(env, algo.policy(), algo.context(task), horizon=suite.spec.horizon,
                    terminal="absorbing", deterministic=False,
                    generator=torch.Generator().manual_seed(0), seed=0)
    return algo, demos, batch


def _counting_log_prob(monkeypatch, algo):
    calls = []
    original = algo.learner.log_prob
    monkeypatch.setattr(algo.learner, "log_prob",
                        lambda *a, **k: calls.append(a[0].shape[0]) or original(*a, **k))
    return calls


def test_the_reward_pass_reuses_log_pi_only_while_the_policy_is_unchanged(monkeypatch):
    """The pseudo-reward's log pi(a|s,c) of the generated steps is the discriminator's, taken at
    the start of the update (S-GAIL's default disc_log_pi), unless the policy moved since."""
    algo, demos, batch = _sgail_on_grid2()
    calls = _counting_log_prob(monkeypatch, algo)
    algo.update(demos, batch)
    assert len(calls) == 2  # the demonstrations' and the batch's, once each
    assert algo._log_pi_generated is None  # nothing of the batch is kept after the update

    moved, demos, batch = _sgail_on_grid2()
    calls = _counting_log_prob(monkeypatch, moved)
    seen = {}

    def extra_update(g):  # a method whose extra step moves the policy (in place)
        with torch.no_grad():
            for p in moved.learner.policy.parameters():
                p.add_(0.01)
        seen["g"] = g
        return {}

    monkeypatch.setattr(moved, "extra_update", extra_update)
    real = moved.generator_rewards
    rewards = {}

    def generator_rewards(generated, e, g, *args):
        out = real(generated, e, g, *args)
        with torch.no_grad():  # by hand, with the moved policy
            log_pi = moved.learner.log_prob(g.obs, g.context, g.actions, g.absorbing)
            rewards["by_hand"] = moved.pseudo_reward(moved.f(g), g, log_pi)
        rewards["run"] = out[0][generated.valid]
        return out

    monkeypatch.setattr(moved, "generator_rewards", generator_rewards)
    moved.update(demos, batch)
    assert len(calls) == 4  # e, g, g again after the move, and the check by hand
    assert torch.equal(rewards["run"], rewards["by_hand"])
