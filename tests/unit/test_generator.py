import copy
import math

import numpy as np
import pytest
import torch
from torch.distributions import Independent, Normal, kl_divergence

from mtirl.generator.fisher import AnalyticFisher, UnsupportedPolicy
from mtirl.generator.gae import gae
from mtirl.generator.policies import CategoricalPolicy, GaussianPolicy, gaussian_log_prob
from mtirl.generator.trpo import trpo_step


def test_gae_matches_hand_computation():
    # one episode of 3 steps, the last ending with no bootstrap; gamma 0.5, lambda 0.5
    r = torch.tensor([[1.0], [2.0], [3.0]])
    v = torch.tensor([[0.5], [1.0], [1.5], [9.0]])
    done = torch.tensor([[False], [False], [True]])
    valid = torch.ones(3, 1, dtype=torch.bool)
    adv, ret = gae(r, v, done, valid, gamma=0.5, lam=0.5)
    d2 = 3.0 - 1.5                      # 1.5 (V(s3) ignored: done)
    d1 = 2.0 + 0.5 * 1.5 - 1.0          # 1.75
    d0 = 1.0 + 0.5 * 1.0 - 0.5          # 1.0
    a2 = d2
    a1 = d1 + 0.25 * a2                 # 2.125
    a0 = d0 + 0.25 * a1                 # 1.53125
    assert adv.squeeze(1).tolist() == pytest.approx([a0, a1, a2])
    assert ret.squeeze(1).tolist() == pytest.approx([a0 + 0.5, a1 + 1.0, a2 + 1.5])


def test_gae_bootstraps_at_truncation_and_ignores_invalid_steps():
    r = torch.tensor([[1.0], [0.0]])
    v = torch.tensor([[0.0], [2.0], [7.0]])
    done = torch.zeros(2, 1, dtype=torch.bool)
    valid = torch.tensor([[True], [False]])
    adv, _ = gae(r, v, done, valid, gamma=0.9, lam=1.0)
    # step 0 bootstraps from V(s1) = 2; the invalid step adds nothing
    assert adv[0, 0].item() == pytest.approx(1.0 + 0.9 * 2.0 - 0.0)
    assert adv[1, 0].item() == 0.0


def test_gaussian_log_prob_matches_torch_distributions():
    mean = torch.tensor([[0.1, -0.3]])
    log_std = torch.tensor([-0.5, 0.2])
    a = torch.tensor([[0.4, 0.0]])
    ref = Independent(Normal(mean, log_std.exp()), 1).log_prob(a)
    # by hand, dimension 1: -(0.3^2)/(2 e^-1) + 0.5 - 0.9189385
    hand = (-(0.09) / (2 * math.exp(-1.0)) + 0.5 - 0.9189385
            - (0.09) / (2 * math.exp(0.4)) - 0.2 - 0.9189385)
    assert gaussian_log_prob(mean, log_std, a).item() == pytest.approx(ref.item(), abs=1e-5)
    assert ref.item() == pytest.approx(hand, abs=1e-5)
    pol = GaussianPolicy(3, 2, 2, (8,))
    obs, ctx = torch.randn(5, 3), torch.eye(2)[[0, 1, 0, 1, 0]]
    acts = torch.randn(5, 2)
    mu = pol.net(torch.cat([obs, ctx], -1))
    assert torch.allclose(pol.log_prob(obs, ctx, acts), gaussian_log_prob(mu, pol.log_std, acts))


@pytest.mark.parametrize("continuous", [False, True])
def test_trpo_step_keeps_kl_within_max_kl_and_improves(continuous):
    torch.manual_seed(0)
    n, d, k = 512, 3, 2
    pol = GaussianPolicy(d, k, 2, (32,)) if continuous else CategoricalPolicy(d, k, 4, (32,))
    obs, ctx = torch.randn(n, d), torch.eye(k)[torch.randint(k, (n,))]
    actions = pol.act(obs, ctx, deterministic=False)
    adv = torch.randn(n)
    with torch.no_grad():
        old = pol.distribution(obs, ctx)
        old_logp = old.log_prob(actions)
    out = trpo_step(pol, obs, ctx, actions, adv, max_kl=0.01, damping=0.1, cg_iters=10,
                    backtrack_steps=10)
    with torch.no_grad():
        new = pol.distribution(obs, ctx)
        kl = kl_divergence(old, new).mean().item()
        gain = (torch.exp(new.log_prob(actions) - old_logp) * adv).mean().item() - adv.mean().item()
    assert out["gen/step_accepted"] == 1.0
    assert 0 < kl <= 0.01
    assert kl == pytest.approx(out["gen/kl"], rel=1e-4)
    assert gain > 0


@pytest.mark.parametrize("continuous", [False, True])
def test_absorbing_log_pi_is_zero_or_minus_the_entropy(continuous):
    import gymnasium as gym

    from mtirl.api import SuiteSpec, TaskSpec
    from mtirl.generator import GeneratorConfig, PolicyGradientLearner

    space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32) if continuous else gym.spaces.Discrete(3)
    spec = SuiteSpec("toy", (TaskSpec("a", 0, (0, 0, 0)),),
                     gym.spaces.Box(-1.0, 1.0, (4,), np.float32), space, horizon=5)
    obs, ctx = torch.randn(6, 4), torch.ones(6, 1)
    actions = torch.randn(6, 2) if continuous else torch.randint(3, (6,))
    absorbing = torch.tensor([False, True, False, True, False, False])
    zero = PolicyGradientLearner(spec, GeneratorConfig(), 1, seed=0)
    ent = PolicyGradientLearner(spec, GeneratorConfig(absorbing_log_pi="entropy"), 1, seed=0)
    ent.policy.load_state_dict(zero.policy.state_dict())
    lz, le = zero.log_prob(obs, ctx, actions, absorbing), ent.log_prob(obs, ctx, actions, absorbing)
    assert torch.equal(lz[absorbing], torch.zeros(2))
    expected = -zero.policy.distribution(obs, ctx).entropy()
    torch.testing.assert_close(le[absorbing], expected[absorbing])
    torch.testing.assert_close(le[~absorbing], lz[~absorbing])


def autograd_fvp(policy, obs, ctx, v):
    """F v as the KL's Hessian by double backward (trpo_step's autograd path, damping 0)."""
    params = [p for p in policy.parameters() if p.requires_grad]
    with torch.no_grad():
        old = policy.distribution(obs, ctx)
    kl = kl_divergence(old, policy.distribution(obs, ctx)).mean()
    grad = torch.cat([g.reshape(-1) for g in torch.autograd.grad(kl, params, create_graph=True)])
    return torch.cat([h.reshape(-1) for h in torch.autograd.grad(grad.dot(v), params)])


@pytest.mark.parametrize("kind", ["gaussian", "categorical", "categorical-unique-rows"])
def test_the_analytic_fisher_is_the_kls_hessian(kind):
    torch.manual_seed(0)
    if kind == "gaussian":
        policy = GaussianPolicy(5, 3, 2, (16, 16))
        obs = torch.randn(700, 5)
    else:
        policy = CategoricalPolicy(5, 3, 4, (16, 16), unique_rows=kind.endswith("rows"))
        obs = torch.randn(40, 5).repeat(20, 1)  # 40 distinct rows, each 20 times
    ctx = torch.nn.functional.one_hot(torch.arange(obs.shape[0]) % 3, 3).float()
    params = [p for p in policy.parameters() if p.requires_grad]
    fisher = AnalyticFisher(policy, obs, ctx, params)
    if kind.endswith("rows"):
        assert fisher.inputs[0].shape[0] == 120  # each distinct (s, c) once
    for _ in range(3):
        v = torch.randn(sum(p.numel() for p in params))
        expected = autograd_fvp(policy, obs, ctx, v)
        got = fisher(v)
        torch.testing.assert_close(got, expected, rtol=1e-4, atol=1e-6 * expected.abs().max())
        # and it is the symmetric positive semi-definite matrix a Fisher is
        u = torch.randn_like(v)
        assert torch.isclose(u.dot(fisher(v)), v.dot(fisher(u)), rtol=1e-4)
        assert v.dot(got) >= 0


def test_trpo_steps_agree_with_either_fisher_vector_product():
    torch.manual_seed(1)
    policy = GaussianPolicy(5, 3, 2, (16, 16))
    obs, ctx = torch.randn(512, 5), torch.eye(3)[torch.arange(512) % 3]
    actions, adv = torch.randn(512, 2), torch.randn(512)
    steps = {}
    for fvp in ("autograd", "analytic"):
        p = copy.deepcopy(policy)
        info = trpo_step(p, obs, ctx, actions, adv, max_kl=0.01, damping=0.1, cg_iters=10,
                         backtrack_steps=10, fvp=fvp)
        assert info["gen/step_accepted"] == 1.0
        steps[fvp] = torch.cat([q.detach().reshape(-1) for q in p.parameters()])
    before = torch.cat([q.detach().reshape(-1) for q in policy.parameters()])
    # float32 conjugate gradient carries the products' rounding into its later iterations: at
    # 10 iterations the steps differ by about 1e-3 of their length (2e-7 at 3)
    a, b = steps["analytic"] - before, steps["autograd"] - before
    assert (a - b).norm() < 1e-2 * b.norm()
    with pytest.raises(ValueError, match="auto, autograd or analytic"):
        trpo_step(policy, obs, ctx, actions, adv, max_kl=0.01, damping=0.1, cg_iters=2,
                  backtrack_steps=2, fvp="exact")


def stepped(policy, fvp, obs, ctx, actions, adv):
    p = copy.deepcopy(policy)
    trpo_step(p, obs, ctx, actions, adv, max_kl=0.01, damping=0.1, cg_iters=10,
              backtrack_steps=10, fvp=fvp)
    return torch.cat([q.detach().reshape(-1) for q in p.parameters()])


def test_auto_takes_the_analytic_fisher_where_it_can_and_autograd_where_it_cannot():
    torch.manual_seed(2)
    obs, ctx = torch.randn(256, 5), torch.eye(3)[torch.arange(256) % 3]
    actions, adv = torch.randn(256, 2), torch.randn(256)
    known = GaussianPolicy(5, 3, 2, (16, 16))
    auto = stepped(known, "auto", obs, ctx, actions, adv)
    assert torch.equal(auto, stepped(known, "analytic", obs, ctx, actions, adv))
    assert not torch.equal(auto, stepped(known, "autograd", obs, ctx, actions, adv))
    other = GaussianPolicy(5, 3, 2, (16, 16))
    other.net[1] = torch.nn.Tanh()  # layers the analytic Fisher does not write out
    assert torch.equal(stepped(other, "auto", obs, ctx, actions, adv),
                       stepped(other, "autograd", obs, ctx, actions, adv))
    with pytest.raises(UnsupportedPolicy, match="leaky ReLU"):
        stepped(other, "analytic", obs, ctx, actions, adv)
