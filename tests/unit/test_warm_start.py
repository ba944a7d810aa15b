"""``generator.init = bc``: behaviour cloning before the first collection, then the
discriminator and V warmed in the first update; the cold start untouched."""

import dataclasses

import pytest
import torch
from mtirl_plugins.airl import AIRL
from mtirl_plugins.settings import AIRLConfig, SGAILConfig
from mtirl_plugins.sgail import SGAIL
from mtirl_tasks.grid2 import Grid2

from mtirl.api import AlgorithmContext
from mtirl.demos import make_demos
from mtirl.generator.learner import WARM_BC_STEPS
from mtirl.rollout import collect
from mtirl.settings import GeneratorConfig


@pytest.fixture(scope="module")
def setup():
    suite = Grid2()
    return suite, make_demos(suite, 10, seed=0, terminal="absorbing")


def sgail(suite, **generator):
    cfg = SGAILConfig(generator=GeneratorConfig(**generator))
    return SGAIL(AlgorithmContext(suite.spec, 0, 10), cfg)


def demo_nll(algo, demos):
    steps = demos.flat(demos.acted, context=algo.context(demos.task))
    with torch.no_grad():
        return -algo.learner.policy.log_prob(steps.obs, steps.context, steps.actions).mean().item()


def batch_for(suite, algo, seed=0):
    env = suite.make_env(8, seed)
    task = torch.as_tensor(env.task_ids)
    return collect(env, algo.policy(), algo.context(task), horizon=suite.spec.horizon,
                   terminal="absorbing", deterministic=False,
                   generator=torch.Generator().manual_seed(seed))


def test_cold_start_warm_start_does_nothing(setup):
    suite, demos = setup
    algo = sgail(suite)
    before = {k: v.clone() for k, v in algo.learner.policy.state_dict().items()}
    assert algo.warm_start(demos) == {}
    after = algo.learner.policy.state_dict()
    assert all(torch.equal(before[k], after[k]) for k in before)


def test_bc_init_clones_the_demonstrations_before_the_first_batch(setup):
    suite, demos = setup
    cold, warm = sgail(suite), sgail(suite, init="bc")
    assert warm.learner.bc_steps == WARM_BC_STEPS  # bc_init_steps left at 0
    metrics = warm.warm_start(demos)
    assert set(metrics) == {"gen/bc_init_loss"}
    # a uniform policy over grid2's 4 actions has NLL log 4 = 1.39; the clone far below it
    assert demo_nll(cold, demos) > 1.3 and demo_nll(warm, demos) < 0.5
    # the first batch is the clone's own: its episodes reach the goal as the expert's do
    assert batch_for(suite, warm).success.float().mean() > 0.8 > batch_for(suite, cold).success.float().mean()


def test_first_warm_update_warms_the_discriminator_and_fits_v(setup, monkeypatch):
    suite, demos = setup
    algo = sgail(suite, init="bc", init_disc_steps=7, init_value_steps=3)
    algo.warm_start(demos)
    gen = batch_for(suite, algo)
    calls = []
    step = algo.discriminator_step
    monkeypatch.setattr(algo, "discriminator_step", lambda *a: calls.append(1) or step(*a))
    fits = []
    fit = algo.learner.fit_value
    monkeypatch.setattr(algo.learner, "fit_value", lambda parts, steps: fits.append(
        (len(parts), steps)) or fit(parts, steps))
    m = algo.update(demos, gen)
    assert len(calls) == 7 and fits == [(2, 3)]
    assert {"init/value_loss", "init/return_mean", "init/expert_reward_mean"} <= set(m)
    assert "gen/bc_init_loss" not in m  # cloned once, in warm_start, not again
    calls.clear()
    algo.update(demos, batch_for(suite, algo, seed=1))
    assert len(calls) == algo.config.disc_steps and len(fits) == 1  # later updates as usual


def test_value_fit_regresses_on_discounted_returns(setup):
    suite, demos = setup
    algo = sgail(suite, init="bc")
    rewards = torch.zeros_like(demos.reward)
    rewards[demos.valid] = 1.0  # G_t = sum_k gamma^k over the rest of each padded episode
    with_ctx = demos.with_context(algo.context(demos.task))
    before = algo.learner.fit_value([(with_ctx, rewards)], 1)["init/value_loss"]
    after = algo.learner.fit_value([(with_ctx, rewards)], 500)["init/value_loss"]
    gamma, T = algo.config.generator.gamma, demos.horizon
    # absorbing mode: every step is valid to T, so G_0 = (1 - gamma^T) / (1 - gamma) for all
    first = algo.learner.value(with_ctx.obs[0], with_ctx.absorbing[0], with_ctx.context)
    # (the absorbing state's target depends on the steps left, which V cannot see: no zero loss)
    assert after < before / 5
    assert first.mean().item() == pytest.approx((1 - gamma ** T) / (1 - gamma), rel=0.1)


def test_per_task_models_each_warm_start(setup):
    suite, demos = setup
    cfg = AIRLConfig(generator=GeneratorConfig(init="bc", bc_init_steps=50))
    algo = AIRL(AlgorithmContext(suite.spec, 0, 10), cfg)
    m = algo.warm_start(demos)
    assert set(m) == {"gen/bc_init_loss"} | {f"gen/bc_init_loss/{t.name}" for t in suite.spec.tasks}
    cold = AIRL(AlgorithmContext(suite.spec, 0, 10), dataclasses.replace(
        cfg, generator=GeneratorConfig()))
    for w, c in zip(algo.models, cold.models):
        assert not all(torch.equal(a, b) for a, b in zip(w.learner.policy.parameters(),
                                                          c.learner.policy.parameters()))


def test_the_meta_world_and_maze_suites_start_warm_and_the_paper_suites_cold():
    """generator.init=bc is the Meta-World and PointMaze suites' default (their algo_defaults),
    for every method with a generator except InfoGAIL, which declines it (no task labels);
    grid2 and reacher2 keep the paper's cold start; --set still decides."""
    from mtirl.runner import resolve

    def init(algo, suite, sets=None):
        return resolve(algo, suite, 0, sets or {}).algo_config.generator.init

    for suite in ("mw-reach2", "mw-push2", "mw-mt10", "maze2", "maze4"):
        assert init("sgail", suite) == "bc" and init("airl", suite) == "bc"
        assert init("infogail", suite) == "none" and init("infogail-airl", suite) == "none"
    assert init("infogail", "maze2", {"generator.init": "bc"}) == "bc"
    assert init("sgail", "mw-push2", {"generator.init": "none"}) == "none"
    for suite in ("grid2", "reacher2"):
        assert init("sgail", suite) == "none" and init("airl", suite) == "none"
