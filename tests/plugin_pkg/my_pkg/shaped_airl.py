# my_pkg/shaped_airl.py
import torch
from torch import nn

from mtirl.plugin import (
    AdversarialConfig,
    AdversarialImitation,
    airl_logit,
    airl_reward,
    mlp,
    state_features,
)

MTIRL_API = "0.2"  # the plugin API this module is built for: the registry checks it


class ShapedAIRL(AdversarialImitation):
    """AIRL with f(s, a, s', c) = g(s, c) + gamma h(s', c) - h(s, c); the reward is g(s, c)."""

    Config = AdversarialConfig  # a dataclass of your own (subclassing it) adds fields

    def __init__(self, setup, config=None):
        super().__init__(setup, config or AdversarialConfig(), context_dim=setup.spec.n_tasks)

    def build_discriminator(self) -> None:
        width = self.spec.obs_dim + 1 + self.context_dim  # features(s) and c
        hidden, rows = self.config.disc_hidden, self.spec.finite_states
        self.disc = nn.ModuleDict({"g": mlp(width, hidden, 1, unique_rows=rows),
                                   "h": mlp(width, hidden, 1, unique_rows=rows)})

    def head(self, name, obs, absorbing, context):
        return self.disc[name](torch.cat([state_features(obs, absorbing), context], -1)).squeeze(-1)

    def f(self, steps):
        # f = g(s, c) + gamma h(s', c) - h(s, c); h(s') is dropped where nothing follows (done)
        h_next = self.head("h", steps.next_obs, steps.next_absorbing, steps.context)
        h_next = torch.where(steps.done, torch.zeros_like(h_next), h_next)
        return (self.recovered_reward(steps) + self.config.generator.gamma * h_next
                - self.head("h", steps.obs, steps.absorbing, steps.context))

    def recovered_reward(self, steps):  # reward(): g(s, c), without the shaping
        return self.head("g", steps.obs, steps.absorbing, steps.context)

    def logit(self, f, steps, log_pi):  # log D - log(1 - D) = f - log pi
        return airl_logit(f, log_pi)

    def pseudo_reward(self, f, steps, log_pi):  # R = f - log pi (AIRL: beta = 0)
        return airl_reward(f, log_pi, 0.0)
