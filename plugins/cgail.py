"""Conditional GAIL (after Merel et al. 2017): one model for all tasks, conditioned on c.

    D(s,a,c) = sigmoid(logit(s,a,c))       unstructured discriminator, expert = 1
    pi(a|s,c)
    R        = -log(1 - D) - lambda_H log pi(a|s,c)

No official code exists; this follows the S-GAIL paper's description of the baseline.
"""

from __future__ import annotations

from mtirl_plugins.settings import CGAILConfig

from mtirl.adversarial_base import AdversarialImitation
from mtirl.adversarial_math import gail_reward
from mtirl.api import AlgorithmContext


class CGAIL(AdversarialImitation):
    """Conditional GAIL: task-conditioned unstructured discriminator and policy."""

    Config = CGAILConfig
    takes_descriptors = True
    disc_uses_context = True

    def __init__(self, setup: AlgorithmContext, config: CGAILConfig | None = None) -> None:
        super().__init__(setup, config or CGAILConfig(), context_dim=setup.spec.context_dim)

    def logit(self, f, steps, log_pi):
        return f

    def pseudo_reward(self, f, steps, log_pi):
        return gail_reward(f) - self.config.entropy_weight * log_pi  # -log(1 - D) + lambda_H H
