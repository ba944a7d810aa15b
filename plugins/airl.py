"""AIRL: Adversarial Inverse Reinforcement Learning (Fu, Luo and Levine 2018), single task.

One independent model per task, each trained only on its own task's demonstrations (the S-GAIL
paper's "two AIRL models learning the two tasks separately"); the run reports success per task.

    D(s,a) = exp f(s,a) / (exp f(s,a) + pi(a|s)),   logit = f - log pi
    R      = log D - log(1 - D) + beta log pi = f - (1 - beta) log pi

beta = 0 (default) is plain AIRL; beta > 0 is "AIRL with the ERC" (S-GAIL's coefficient).
The default f(s, a) has no shaping term: the S-GAIL paper's comparison uses the state-action
form. ``--set reward_form=shaped`` gives Fu et al.'s disentangled form

    f(s, a, s') = g(s) + gamma h(s') - h(s),    recovered reward g(s)

(:class:`mtirl.adversarial_base.ShapedDiscriminator`, which says how terminals are handled).
"""

from __future__ import annotations

from mtirl_plugins.settings import AIRLConfig

from mtirl.adversarial_base import (
    AdversarialImitation,
    EntropyCoefficient,
    PerTask,
)
from mtirl.adversarial_math import airl_logit, airl_reward
from mtirl.api import AlgorithmContext


class SingleTaskAIRL(EntropyCoefficient, AdversarialImitation):
    """One AIRL model for a one-task suite (its context is the constant 1)."""

    Config = AIRLConfig
    disc_uses_context = False

    def __init__(self, setup: AlgorithmContext, config: AIRLConfig | None = None) -> None:
        super().__init__(setup, config or AIRLConfig(), context_dim=1)

    def logit(self, f, steps, log_pi):
        return airl_logit(f, log_pi)  # f - log pi

    def pseudo_reward(self, f, steps, log_pi):
        return airl_reward(f, log_pi, self.beta)  # f - (1 - beta) log pi


class AIRL(PerTask):
    """AIRL, one independent single-task model per task."""

    Config = AIRLConfig
    Model = SingleTaskAIRL
