"""The disentangled (shaped) form of S-GAIL and AIRL: f = g(s, c) + gamma h(s', c) - h(s, c)."""

import dataclasses

import pytest
import torch
from mtirl_plugins.airl import AIRL, AIRLConfig
from mtirl_plugins.sgail import SGAIL, SGAILConfig
from mtirl_tasks.grid2 import Grid2

from mtirl.adversarial_base import ShapedDiscriminator
from mtirl.api import AlgorithmContext
from mtirl.demos import make_demos
from mtirl.testing import check_algorithm


@dataclasses.dataclass(frozen=True)
class ShapedSGAILConfig(SGAILConfig):
    reward_form: str = "shaped"


class ShapedSGAIL(SGAIL):
    Config = ShapedSGAILConfig


@dataclasses.dataclass(frozen=True)
class ShapedAIRLConfig(AIRLConfig):
    reward_form: str = "shaped"


class ShapedAIRL(AIRL):
    Config = ShapedAIRLConfig


@pytest.mark.parametrize("cls", [ShapedSGAIL, ShapedAIRL])
def test_shaped_variants_pass_the_conformance_checks(cls):
    assert all(c.ok for c in check_algorithm(cls, suite="grid2"))


def test_f_is_g_plus_discounted_shaping_and_the_reward_is_g():
    suite = Grid2()
    algo = SGAIL(AlgorithmContext(suite.spec, 0, 5), SGAILConfig(reward_form="shaped"))
    assert isinstance(algo.disc, ShapedDiscriminator)
    steps = make_demos(suite, 3, seed=0, terminal="goal_row").flat()
    gamma = algo.config.generator.gamma
    with torch.no_grad():
        g = algo.disc.g(steps)
        h = algo.disc.h(steps.obs, steps.absorbing, steps.context)
        h_next = algo.disc.h(steps.next_obs, steps.next_absorbing, steps.context)
        f = algo.f(steps)
        r = algo.reward(steps.obs, steps.actions, steps.next_obs, steps.done, steps.context,
                        absorbing=steps.absorbing, next_absorbing=steps.next_absorbing)
    assert steps.done.any()  # goal_row mode: the extra goal rows end their episodes
    want = g + gamma * torch.where(steps.done, 0.0, h_next) - h
    torch.testing.assert_close(f, want)
    torch.testing.assert_close(r, g)  # the test-time reward is g alone
    # g ignores the action and the next state
    moved = dataclasses.replace(steps, actions=(steps.actions + 1) % 4,
                                next_obs=torch.roll(steps.next_obs, 1, 0))
    with torch.no_grad():
        torch.testing.assert_close(algo.disc.g(moved), g)


def test_in_absorbing_mode_the_goal_step_is_shaped_by_the_absorbing_state():
    suite = Grid2()
    algo = SGAIL(AlgorithmContext(suite.spec, 0, 5), SGAILConfig(reward_form="shaped"))
    steps = make_demos(suite, 3, seed=0, terminal="absorbing").flat()
    assert not steps.done.any()  # nothing ends: every step has a successor
    into = steps.next_absorbing & ~steps.absorbing  # the steps that reach the goal
    assert into.sum() == 6
    with torch.no_grad():
        h_abs = algo.disc.h(torch.zeros(1, suite.spec.obs_dim), torch.tensor([True]),
                            steps.context[into][:1])
        sub = steps.take(into)
        f = algo.f(sub)
        g = algo.disc.g(sub)
        h = algo.disc.h(sub.obs, sub.absorbing, sub.context)
    gamma = algo.config.generator.gamma
    torch.testing.assert_close(f[:1], g[:1] + gamma * h_abs - h[:1])


def test_the_state_action_default_is_unchanged():
    suite = Grid2()
    a = SGAIL(AlgorithmContext(suite.spec, 0, 5), SGAILConfig())
    assert not a.shaped and isinstance(a.disc, torch.nn.Sequential)
