"""InfoGAIL+AIRL: InfoGAIL with AIRL's discriminator (the S-GAIL paper's second baseline).

    D(s,a) = exp f(s,a) / (exp f(s,a) + pi(a|s)),   pi(a|s) = (1/K) sum_c pi(a|s,c)
    R      = f(s,a) - (1 - beta) log pi(a|s,c) + lambda2 log Q(c|s,a)

f has no c. Expert steps carry no code, so inside D the policy is the code marginal pi(a|s), for
expert and generated steps alike, which keeps D a function of (s, a) only; the reward uses the
generated step's own pi(a|s,c). beta = 0 is "InfoGAIL+AIRL"; beta > 0 is "with the ERC".
"""

from __future__ import annotations

import math

import torch
from mtirl_plugins.infogail import InfoGAIL
from mtirl_plugins.settings import InfoGAILAIRLConfig

from mtirl.adversarial_base import EntropyCoefficient, Steps
from mtirl.adversarial_math import airl_logit, airl_reward


class InfoGAILAIRL(EntropyCoefficient, InfoGAIL):
    """InfoGAIL with the AIRL discriminator and S-GAIL's ERC."""

    Config = InfoGAILAIRLConfig

    def disc_log_pi(self, steps: Steps) -> torch.Tensor:
        """log pi(a|s) = logsumexp_c log pi(a|s,c) - log K; 0 in the absorbing state."""
        per_code = [self.learner.log_prob(steps.obs, self.code_context(
            torch.full((len(steps),), k)), steps.actions, steps.absorbing)
            for k in range(self.n_codes)]
        return torch.logsumexp(torch.stack(per_code), 0) - math.log(self.n_codes) * (~steps.absorbing)

    def logit(self, f, steps, log_pi):
        return airl_logit(f, log_pi)  # f - log pi(a|s)

    def pseudo_reward(self, f, steps, log_pi):
        # R = f - (1 - beta) log pi(a|s,c) + lambda2 log Q(c|s,a)
        return airl_reward(f, log_pi, self.beta) + self.config.lambda2 * self.info_term(steps)
