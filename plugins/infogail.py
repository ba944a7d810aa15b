"""InfoGAIL: Interpretable Imitation Learning from Visual Demonstrations (Li, Song and Ermon 2017).

Demonstrations are used without their task labels. A latent code c ~ Uniform{1..K} (K = number
of tasks by default) is fed to the policy only; the discriminator ignores it (GAIL form); a
posterior Q(c|s,a), trained on generated samples, bounds the mutual information I(c; tau):

    D(s,a) = sigmoid(logit(s,a))                              expert = 1
    max_Q  E_{c, pi}[log Q(c|s,a)]                            (the lower bound L_I, Adam)
    min_pi E[log(1 - D)] - lambda1 H(pi) - lambda2 E[log Q(c|s,a)]
    i.e.   R = -log(1 - D) - lambda1 log pi(a|s,c) + lambda2 log Q(c|s,a)

Codes are unsupervised, so evaluation runs every code on every task and reports success under the
best one-to-one code-to-task assignment (recorded as ``eval/<task>/code``). lambda2 defaults to
1, InfoGAN's weight for discrete codes; the S-GAIL paper gives no value.
"""

from __future__ import annotations

from typing import Any

import torch
from mtirl_plugins.settings import InfoGAILConfig
from torch.nn import functional as F

from mtirl.adversarial_base import AdversarialImitation, Steps
from mtirl.adversarial_math import categorical_posterior_log_prob, gail_reward
from mtirl.api import AlgorithmContext, Trajectories
from mtirl.nets import encode_actions, forward_from, mlp, state_features
from mtirl.optim import Adam


def mutual_information_bound(q_logits: torch.Tensor, codes: torch.Tensor) -> torch.Tensor:
    """L_I = E[log Q(c|s,a)] over a batch (its maximum is 0; at chance it is -log K)."""
    return categorical_posterior_log_prob(q_logits, codes).mean()


class InfoGAIL(AdversarialImitation):
    """InfoGAIL: unsupervised latent codes, GAIL discriminator, mutual-information posterior."""

    Config = InfoGAILConfig
    disc_uses_context = False
    # a suite's warm-start default clones the demonstrations under their task's context; here no
    # demonstration is labelled (its codes are drawn), so InfoGAIL starts cold unless told
    declines_suite_defaults = frozenset({"generator.init"})

    def __init__(self, setup: AlgorithmContext, config: InfoGAILConfig | None = None) -> None:
        config = config or InfoGAILConfig()
        self.n_codes = config.codes or setup.spec.n_tasks
        super().__init__(setup, config, context_dim=self.n_codes)
        self.q_opt = Adam(self.q.parameters(), lr=config.disc_lr)
        self.code_rng = torch.Generator().manual_seed(setup.seed + 15485863)

    def build_extra(self) -> None:
        spec = self.spec
        self.q = mlp(spec.obs_dim + 1 + spec.action_dim, self.config.posterior_hidden, self.n_codes,
                     unique_rows=spec.finite_states)

    def context(self, task: torch.Tensor) -> torch.Tensor:
        """c ~ Uniform{1..K}, whatever the task: the codes carry no labels."""
        codes = torch.randint(self.n_codes, (task.shape[0],), generator=self.code_rng)
        return self.code_context(codes)

    def code_context(self, code: torch.Tensor) -> torch.Tensor:
        return F.one_hot(code, self.n_codes).to(torch.float32)

    def expert_context(self, expert: Trajectories) -> torch.Tensor:
        return self.context(expert.task)  # unused by D; drawn so that no label leaks

    def q_logits(self, steps: Steps) -> torch.Tensor:
        return forward_from(self.q, self._q_input, steps.obs, steps.absorbing, steps.actions)

    def _q_input(self, obs: torch.Tensor, absorbing: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """The posterior's input rows: features(s), action encoding."""
        return torch.cat([state_features(obs, absorbing), encode_actions(self.spec, actions, absorbing)], -1)

    def logit(self, f, steps, log_pi):
        return f

    def info_term(self, steps: Steps) -> torch.Tensor:
        """log Q(c|s,a) per step, 0 in the absorbing state (nothing is chosen there)."""
        lq = categorical_posterior_log_prob(self.q_logits(steps), steps.context)
        return torch.where(steps.absorbing, torch.zeros_like(lq), lq)

    def pseudo_reward(self, f, steps, log_pi):
        cfg = self.config
        # R = -log(1 - D) - lambda1 log pi + lambda2 log Q(c|s,a)
        return gail_reward(f) - cfg.lambda1 * log_pi + cfg.lambda2 * self.info_term(steps)

    def extra_update(self, generated: Steps) -> dict[str, float]:
        """Maximise L_I on the generated, non-absorbing steps."""
        real = generated.take(~generated.absorbing)
        for _ in range(self.config.disc_steps):
            bound = mutual_information_bound(self.q_logits(real), real.context)
            self.q_opt.zero_grad()
            (-bound).backward()
            self.q_opt.step()
        return {"info/mi_bound": bound.item()}

    def extra_state(self) -> dict[str, Any]:
        return {"q": self.q.state_dict(), "q_opt": self.q_opt.state_dict(),
                "code_rng": self.code_rng.get_state()}

    def load_extra_state(self, state: dict[str, Any]) -> None:
        self.q.load_state_dict(state["q"])
        self.q_opt.load_state_dict(state["q_opt"])
        self.code_rng.set_state(state["code_rng"])
