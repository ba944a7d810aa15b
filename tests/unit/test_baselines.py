import math

import numpy as np
import pytest
import torch
from mtirl_plugins.airl import AIRL
from mtirl_plugins.cgail import CGAIL
from mtirl_plugins.gail import GAIL
from mtirl_plugins.infogail import InfoGAIL, mutual_information_bound
from mtirl_plugins.infogail_airl import InfoGAILAIRL
from mtirl_tasks.grid2 import Grid2

from mtirl.adversarial_math import gail_reward
from mtirl.api import AlgorithmContext, steps_of
from mtirl.demos import make_demos
from mtirl.evaluation import evaluate
from mtirl.rollout import collect


@pytest.fixture(scope="module")
def suite():
    return Grid2()


def ctx(suite, cls, seed=0):
    return cls(AlgorithmContext(suite.spec, seed, 10), cls.Config())


def test_mutual_information_bound_by_hand():
    # Q = softmax([log 3, 0]) = (0.75, 0.25); codes 0 and 1
    logits = torch.tensor([[math.log(3.0), 0.0], [math.log(3.0), 0.0]])
    codes = torch.eye(2)
    assert mutual_information_bound(logits, codes).item() == pytest.approx(
        0.5 * (math.log(0.75) + math.log(0.25)))
    # at chance the bound is -log K
    assert mutual_information_bound(torch.zeros(4, 3), torch.eye(3)[[0, 1, 2, 0]]).item() == \
        pytest.approx(-math.log(3))


def test_infogail_reward_terms(suite):
    algo = ctx(suite, InfoGAIL)
    obs = torch.zeros(2, suite.spec.obs_dim)
    steps = steps_of(obs, torch.tensor([0, 1]), obs, torch.zeros(2, dtype=torch.bool), torch.eye(2),
                     absorbing=torch.tensor([False, True]))
    f = torch.tensor([0.0, 2.0])
    log_pi = torch.log(torch.tensor([0.5, 1.0]))
    with torch.no_grad():
        lq = torch.log_softmax(algo.q_logits(steps), -1)
    r = algo.pseudo_reward(f, steps, log_pi)
    # lambda1 = 0, lambda2 = 1: R = softplus(f) + log Q(c|s,a); log Q is 0 when absorbing
    assert r[0].item() == pytest.approx(math.log(2.0) + lq[0, 0].item(), abs=1e-6)
    assert r[1].item() == pytest.approx(math.log(1 + math.e ** 2), abs=1e-6)


def test_infogail_codes_ignore_the_task_labels(suite):
    algo = ctx(suite, InfoGAIL)
    c = algo.context(torch.zeros(4000, dtype=torch.int64))
    assert c.shape == (4000, 2) and (c.sum(-1) == 1).all()
    assert 0.45 < c[:, 0].mean().item() < 0.55


def test_infogail_airl_uses_the_code_marginal_in_d(suite):
    algo = ctx(suite, InfoGAILAIRL)
    obs = torch.as_tensor(suite.make_env(1, 0).reset(seed=1)[0])
    a = torch.tensor([1, 3])
    steps = steps_of(obs, a, obs, torch.zeros(2, dtype=torch.bool), torch.eye(2))
    with torch.no_grad():
        p0 = algo.learner.policy.distribution(obs, torch.eye(2)[[0, 0]]).probs[[0, 1], a]
        p1 = algo.learner.policy.distribution(obs, torch.eye(2)[[1, 1]]).probs[[0, 1], a]
        got = algo.disc_log_pi(steps)
    assert torch.allclose(got, torch.log(0.5 * (p0 + p1)), atol=1e-6)


def test_cgail_reward_is_minus_log_one_minus_d_and_positive():
    # D = sigmoid(logit): logit 0 -> D = 0.5 -> -log(0.5) = log 2
    r = gail_reward(torch.tensor([0.0, -20.0, 3.0]))
    assert r[0].item() == pytest.approx(math.log(2.0))
    assert (r > 0).all()
    assert r[2].item() == pytest.approx(-math.log(1 - 1 / (1 + math.exp(-3.0))), abs=1e-6)
    assert r[2] > r[0] > r[1]  # more expert-like (larger D) pays more


def test_cgail_discriminator_sees_the_task(suite):
    algo = ctx(suite, CGAIL)
    obs = torch.zeros(2, suite.spec.obs_dim)
    a = torch.zeros(2, dtype=torch.int64)
    no = torch.zeros(2, dtype=torch.bool)
    with torch.no_grad():
        f = algo.f(steps_of(obs, a, obs, no, torch.eye(2)))
    assert f[0] != f[1]


@pytest.mark.parametrize("cls", [AIRL, GAIL])
def test_per_task_models_train_on_their_own_task_only(suite, cls, monkeypatch):
    algo = ctx(suite, cls)
    demos = make_demos(suite, 3, seed=0, terminal="absorbing")
    env = suite.make_env(2, 0)
    task = torch.as_tensor(env.task_ids)
    gen = collect(env, algo.policy(), algo.context(task), horizon=25, terminal="absorbing",
                  deterministic=False, generator=torch.Generator().manual_seed(0))
    seen = []
    for i, model in enumerate(algo.models):
        def spy(e, g, model=model, real=model.update, i=i):
            seen.append((i, e, g))
            return real(e, g)
        monkeypatch.setattr(model, "update", spy)
    metrics = algo.update(demos, gen)
    assert [s[0] for s in seen] == [0, 1]
    for i, e, g in seen:
        # model i got exactly task i's episodes: same observations as the task-i slice
        assert torch.equal(e.obs, demos.obs[:, demos.task == i])
        assert torch.equal(g.obs, gen.obs[:, gen.task == i])
        assert (e.task == 0).all() and e.context.shape[1] == 1
    assert "disc/loss/bottom_left" in metrics and "disc/loss/top_right" in metrics
    # acting routes each episode to its task's model
    obs = gen.obs[0]
    ctx_ = algo.context(task)
    want = torch.empty(len(task), dtype=torch.int64)
    for i, model in enumerate(algo.models):
        m = task == i
        want[m] = model.policy().act(obs[m], torch.ones(int(m.sum()), 1), deterministic=True)
    assert torch.equal(algo.policy().act(obs, ctx_, deterministic=True), want)


class CodePolicy:
    """Code 0 always reaches the top-right goal's direction, code 1 the bottom-left: a policy
    whose codes are swapped relative to the task order."""

    def __init__(self):
        self.expert = Grid2().expert()

    def act(self, obs, context, *, deterministic, generator=None):
        code = context.argmax(-1)
        task_ctx = torch.eye(2)[1 - code]
        return self.expert.act(obs, task_ctx, deterministic=True)


def test_best_assignment_evaluation_finds_swapped_codes(suite):
    algo = ctx(suite, InfoGAIL)
    algo.learner.policy = CodePolicy()  # act() is all evaluation needs
    env = suite.make_env(10, 0)
    n, opts = suite.reset_options_all_starts()
    all_env = suite.make_env(n, 0)
    ev = evaluate(suite, algo, env, all_env, opts, "absorbing", torch.Generator(), seed=0)
    assert ev.assignment == [1, 0]
    assert ev.metrics["eval/bottom_left/code"] == 1.0 and ev.metrics["eval/top_right/code"] == 0.0
    assert ev.metrics["eval/bottom_left/success"] == 1.0
    assert ev.metrics["eval/top_right/success_all_starts"] == 1.0
    assert np.all(ev.success)
