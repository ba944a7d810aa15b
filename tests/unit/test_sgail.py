import io

import pytest
import torch
from mtirl_plugins.sgail import SGAIL, SGAILConfig
from mtirl_tasks.grid2 import Grid2

from mtirl.adversarial_math import airl_reward
from mtirl.api import AlgorithmContext
from mtirl.demos import make_demos
from mtirl.rollout import collect


@pytest.fixture(scope="module")
def setup():
    suite = Grid2()
    demos = make_demos(suite, 5, seed=0, terminal="absorbing")
    return suite, demos


def make(suite, cfg=None, seed=0, total=10):
    return SGAIL(AlgorithmContext(suite.spec, seed, total), cfg or SGAILConfig())


def batch_for(suite, algo, seed=0):
    env = suite.make_env(8, seed)
    task = torch.as_tensor(env.task_ids)
    return collect(env, algo.policy(), algo.context(task), horizon=25, terminal="absorbing",
                   deterministic=False, generator=torch.Generator().manual_seed(seed))


def test_generator_reward_is_f_minus_one_minus_beta_log_pi(setup, monkeypatch):
    suite, demos = setup
    algo = make(suite, SGAILConfig(beta=0.7))
    gen = batch_for(suite, algo)
    seen = {}

    def capture(batch, rewards, **_):
        seen["r"] = rewards
        return {}

    monkeypatch.setattr(algo.learner, "update", capture)
    algo.update(demos, gen)
    st = gen.flat()
    obs, act, ctx, absb = st.obs, st.actions, st.context, st.absorbing
    with torch.no_grad():
        # f after the discriminator step (w_{i+1})
        f = algo.reward(obs, act, st.next_obs, st.done, ctx, absorbing=absb,
                        next_absorbing=st.next_absorbing)
        logp = algo.learner.log_prob(obs, ctx, act, absb)
    # log pi was computed before the update; the policy has not moved (learner.update patched)
    expected = airl_reward(f, logp, 0.7)
    assert torch.allclose(seen["r"][gen.valid], expected, atol=1e-6)
    assert (seen["r"][~gen.valid] == 0).all()
    # log pi is 0 in the absorbing state, so the reward there is f alone
    assert torch.allclose(seen["r"][gen.valid][absb], f[absb], atol=1e-6)


def test_beta_follows_its_schedule(setup):
    suite, demos = setup
    algo = make(suite, SGAILConfig(beta=0.9, beta_end=0.6), total=4)
    betas = []
    for _ in range(4):
        betas.append(algo.update(demos, batch_for(suite, algo))["beta"])
    assert betas == pytest.approx([0.9, 0.8, 0.7, 0.6])


def test_state_dict_round_trip_continues_identically(setup):
    suite, demos = setup
    a = make(suite)
    a.update(demos, batch_for(suite, a, 1))
    buf = io.BytesIO()
    torch.save(a.state_dict(), buf)
    buf.seek(0)
    b = make(suite, seed=5)
    b.load_state_dict(torch.load(buf, weights_only=True))
    gen = batch_for(suite, a, 2)
    ma, mb = a.update(demos, gen), b.update(demos, gen)
    assert ma == mb
    for pa, pb in zip(a.learner.policy.parameters(), b.learner.policy.parameters()):
        assert torch.equal(pa, pb)


def test_construction_is_seeded_without_touching_the_global_rng(setup):
    suite, _ = setup
    torch.manual_seed(123)
    before = torch.rand(1)
    torch.manual_seed(123)
    a, b = make(suite, seed=3), make(suite, seed=3)
    after = torch.rand(1)
    assert torch.equal(before, after)
    assert all(torch.equal(x, y) for x, y in zip(a.disc.parameters(), b.disc.parameters()))
    c = make(suite, seed=4)
    assert not all(torch.equal(x, y) for x, y in zip(a.disc.parameters(), c.disc.parameters()))
