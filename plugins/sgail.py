"""S-GAIL: Situated Generative Adversarial Imitation Learning (the seed paper of mtirl).

Multitask imitation with a task variable c (one-hot, known for every demonstration):

    D_w(s,a,c) = exp f_w(s,a,c) / (exp f_w(s,a,c) + pi_theta(a|s,c))          (AIRL form)
    max_w  E_{c, pi_E}[log D_w] + E_{c, pi_theta}[log(1 - D_w)]                 (BCE, Adam)
    R      = log D - log(1 - D) + beta log pi = f_w - (1 - beta) log pi_theta  (generator reward)
    min_phi E[(R_target - V_phi(s,c))^2],   A = R + gamma V_phi(s',c) - V_phi(s,c)  (GAE)
    theta  <- TRPO step on A;               beta <- beta + delta_beta          (ERC schedule)

Sign conventions: f is a reward (higher = more expert-like); log pi <= 0 for discrete actions, so
-(1 - beta) log pi is an entropy bonus that beta = 1 removes. beta = 0 is AIRL's pseudo-reward
("S-GAIL without the ERC"). In the absorbing state log pi is 0 (no choice is made there).

Recovered reward (:meth:`reward`): f(s, a, c). With ``--set reward_form=shaped`` the
discriminator takes Fu et al.'s (2018) disentangled form, conditioned on c,

    f(s, a, s', c) = g(s, c) + gamma h(s', c) - h(s, c),     recovered reward g(s, c)

(:class:`mtirl.adversarial_base.ShapedDiscriminator`; the paper itself uses f(s, a, c)).

Choices where the paper is silent or disagrees with the authors' code (each a config field):
the discriminator's Adam rate is the paper's 1e-3 (the code used 1e-4); V_phi regresses on the
lambda-return (the algorithm box writes R); terminals default to an absorbing state, see
:class:`mtirl.api.Trajectories`.
"""

from __future__ import annotations

import torch
from mtirl_plugins.settings import SGAILConfig

from mtirl.adversarial_base import (
    AdversarialImitation,
    EntropyCoefficient,
    Steps,
)
from mtirl.adversarial_math import airl_logit, airl_reward
from mtirl.api import AlgorithmContext


class SGAIL(EntropyCoefficient, AdversarialImitation):
    """S-GAIL: task-conditioned AIRL discriminator with the entropy-regularisation coefficient."""

    Config = SGAILConfig
    takes_descriptors = True
    disc_uses_context = True

    def __init__(self, setup: AlgorithmContext, config: SGAILConfig | None = None) -> None:
        super().__init__(setup, config or SGAILConfig(), context_dim=setup.spec.context_dim)

    def logit(self, f: torch.Tensor, steps: Steps, log_pi: torch.Tensor) -> torch.Tensor:
        # log D - log(1 - D) = f - log pi
        return airl_logit(f, log_pi)

    def pseudo_reward(self, f: torch.Tensor, steps: Steps, log_pi: torch.Tensor) -> torch.Tensor:
        # R = f - (1 - beta) log pi
        return airl_reward(f, log_pi, self.beta)
