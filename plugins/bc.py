"""Behaviour cloning: maximum likelihood of the demonstrations, pi(a|s,c) with c the task one-hot.

    max_theta  E_{(s,a,c) ~ demonstrations}[log pi_theta(a|s,c)]      (Adam)

The floor every inverse-RL method must beat. It needs no rollouts and learns no reward.
"""

from __future__ import annotations

from typing import Any

import torch
from mtirl_plugins.settings import BCConfig

from mtirl.api import Algorithm, AlgorithmContext, Policy, Trajectories
from mtirl.generator import make_policy
from mtirl.optim import Adam


class BC(Algorithm):
    """Behaviour cloning of the task-conditioned policy."""

    Config = BCConfig
    takes_descriptors = True
    uses_rollouts = False
    learns_reward = False

    def __init__(self, setup: AlgorithmContext, config: BCConfig | None = None) -> None:
        super().__init__(setup, config or BCConfig())
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(setup.seed)
            self.pi = make_policy(self.spec, self.spec.context_dim, self.config.hidden)
        self.opt = Adam(self.pi.parameters(), lr=self.config.lr)

    def update(self, expert: Trajectories, generated: Trajectories | None) -> dict[str, float]:
        steps = expert.flat(expert.acted, context=self.context(expert.task))
        for _ in range(self.config.steps_per_iteration):
            loss = -self.pi.log_prob(steps.obs, steps.context, steps.actions).mean()
            self.opt.zero_grad()
            loss.backward()
            self.opt.step()
        with torch.no_grad():
            entropy = self.pi.distribution(steps.obs, steps.context).entropy().mean().item()
        return {"bc/loss": loss.item(), "gen/entropy": entropy}

    def policy(self) -> Policy:
        return self.pi

    def reward(self, obs, actions, next_obs, done, context, *, absorbing=None, next_absorbing=None):
        raise NotImplementedError("bc learns no reward (learns_reward = False)")

    def state_dict(self) -> dict[str, Any]:
        return {"pi": self.pi.state_dict(), "opt": self.opt.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.pi.load_state_dict(state["pi"])
        self.opt.load_state_dict(state["opt"])
