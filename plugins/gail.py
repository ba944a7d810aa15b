"""GAIL: Generative Adversarial Imitation Learning (Ho and Ermon 2016), single task.

One independent model per task, each trained only on its own task's demonstrations.

    D(s,a) = sigmoid(logit(s,a))          unstructured discriminator, expert = 1
    R      = -log(1 - D) - lambda_H log pi(a|s)

-log(1 - D) is always positive, so without an absorbing terminal state it pays the agent to
avoid a terminating goal (the default absorbing state removes that bias). lambda_H weighs the
causal-entropy bonus, written per step as -log pi.
"""

from __future__ import annotations

from mtirl_plugins.settings import GAILConfig

from mtirl.adversarial_base import AdversarialImitation, PerTask
from mtirl.adversarial_math import gail_reward
from mtirl.api import AlgorithmContext


class SingleTaskGAIL(AdversarialImitation):
    """One GAIL model for a one-task suite."""

    Config = GAILConfig
    disc_uses_context = False

    def __init__(self, setup: AlgorithmContext, config: GAILConfig | None = None) -> None:
        super().__init__(setup, config or GAILConfig(), context_dim=1)

    def logit(self, f, steps, log_pi):
        return f

    def pseudo_reward(self, f, steps, log_pi):
        return gail_reward(f) - self.config.entropy_weight * log_pi  # -log(1 - D) + lambda_H H


class GAIL(PerTask):
    """GAIL, one independent single-task model per task."""

    Config = GAILConfig
    Model = SingleTaskGAIL
