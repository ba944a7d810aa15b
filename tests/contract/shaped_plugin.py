"""A test plugin: S-GAIL with the shaped discriminator f(s, a, s') = g(s, c) + gamma h(s', c) -
h(s, c) (the disentangled form of Fu et al. 2018). It overrides the two discriminator hooks of
the adversarial base and nothing else, which is what the hooks promise a plugin author."""

from __future__ import annotations

import torch
from mtirl_plugins.sgail import SGAIL
from torch import nn

from mtirl.plugin import mlp, state_features


class ShapedSGAIL(SGAIL):
    """S-GAIL whose f is g(s, c) + gamma h(s', c) - h(s, c); h(s') is dropped where done."""

    def build_discriminator(self) -> None:
        width = self.spec.obs_dim + 1 + self.context_dim
        hidden = self.config.disc_hidden
        self.disc = nn.ModuleDict({"g": mlp(width, hidden, 1), "h": mlp(width, hidden, 1)})

    def f(self, steps):
        def head(name, obs, absorbing):
            return self.disc[name](torch.cat([state_features(obs, absorbing), steps.context],
                                             -1)).squeeze(-1)

        gamma = self.config.generator.gamma
        h_next = torch.where(steps.done, 0.0, head("h", steps.next_obs, steps.next_absorbing))
        return head("g", steps.obs, steps.absorbing) + gamma * h_next - head("h", steps.obs,
                                                                             steps.absorbing)
