"""Context-conditioned stochastic policies pi_theta(a | s, c) with exact log-probabilities."""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn
from torch.distributions import Categorical, Distribution, Independent, Normal

from mtirl.api import SuiteSpec
from mtirl.nets import forward_from, mlp


def policy_input(obs: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
    """The policy network's input rows: concat(s, c)."""
    return torch.cat([obs, context], dim=-1)


class ConditionedPolicy(nn.Module):
    """Base: a network on concat(s, c); subclasses turn its output into a distribution."""

    def distribution(self, obs: torch.Tensor, context: torch.Tensor) -> Distribution:
        raise NotImplementedError

    def log_prob(self, obs: torch.Tensor, context: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        return self.distribution(obs, context).log_prob(actions)

    def distribution_and_fixed(self, obs: torch.Tensor, context: torch.Tensor
                               ) -> tuple[Distribution, Distribution]:
        """:meth:`distribution` twice: as a function of the parameters, and fixed (the same
        numbers, made without a graph, as under ``torch.no_grad``), e.g. TRPO's pi_theta and
        pi_old at the start of a step. This default runs the network twice; the built-in
        policies make both from one pass."""
        with torch.no_grad():
            fixed = self.distribution(obs, context)
        return self.distribution(obs, context), fixed

    @torch.no_grad()
    def act(self, obs: torch.Tensor, context: torch.Tensor, *, deterministic: bool,
            generator: torch.Generator | None = None) -> torch.Tensor:
        raise NotImplementedError


class CategoricalPolicy(ConditionedPolicy):
    """concat(s, c) -> hidden -> softmax over the discrete actions."""

    def __init__(self, obs_dim: int, context_dim: int, n_actions: int, hidden: Sequence[int], *,
                 unique_rows: bool = False) -> None:
        super().__init__()
        self.net = mlp(obs_dim + context_dim, hidden, n_actions, unique_rows=unique_rows)

    def logits(self, obs: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        return forward_from(self.net, policy_input, obs, context)

    def distribution(self, obs: torch.Tensor, context: torch.Tensor) -> Categorical:
        return Categorical(logits=self.logits(obs, context))

    def distribution_and_fixed(self, obs, context):
        logits = self.logits(obs, context)
        with torch.no_grad():
            fixed = Categorical(logits=logits.detach())
        return Categorical(logits=logits), fixed

    @torch.no_grad()
    def act(self, obs, context, *, deterministic, generator=None):
        logits = self.net(policy_input(obs, context))
        if deterministic:
            return logits.argmax(-1)
        probs = torch.softmax(logits, -1)
        return torch.multinomial(probs, 1, generator=generator).squeeze(-1)


class GaussianPolicy(ConditionedPolicy):
    """concat(s, c) -> hidden -> mean; a state-independent log standard deviation per dimension.

    log pi(a|s,c) = sum_i [ -(a_i - mu_i)^2 / (2 sigma_i^2) - log sigma_i - log(2 pi) / 2 ],
    exact (no squashing), so the AIRL-form discriminator sees the true density.
    """

    def __init__(self, obs_dim: int, context_dim: int, action_dim: int, hidden: Sequence[int],
                 init_log_std: float = -0.5, *, unique_rows: bool = False) -> None:
        super().__init__()
        self.net = mlp(obs_dim + context_dim, hidden, action_dim, unique_rows=unique_rows)
        self.log_std = nn.Parameter(torch.full((action_dim,), float(init_log_std)))

    def distribution(self, obs: torch.Tensor, context: torch.Tensor) -> Independent:
        return self._of(forward_from(self.net, policy_input, obs, context))

    def _of(self, mean: torch.Tensor) -> Independent:
        return Independent(Normal(mean, self.log_std.exp().expand_as(mean)), 1)

    def distribution_and_fixed(self, obs, context):
        mean = forward_from(self.net, policy_input, obs, context)
        with torch.no_grad():
            fixed = self._of(mean.detach())
        return self._of(mean), fixed

    @torch.no_grad()
    def act(self, obs, context, *, deterministic, generator=None):
        mean = self.net(policy_input(obs, context))
        if deterministic:
            return mean
        noise = torch.randn(mean.shape, generator=generator)
        return mean + noise * self.log_std.exp()


def gaussian_log_prob(mean: torch.Tensor, log_std: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    """Diagonal Gaussian log density summed over the last dimension (written out for testing)."""
    var = torch.exp(2 * log_std)
    return (-(actions - mean) ** 2 / (2 * var) - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)


def make_policy(spec: SuiteSpec, context_dim: int, hidden: Sequence[int]) -> ConditionedPolicy:
    """A categorical policy for discrete suites, a Gaussian one for continuous suites."""
    if spec.discrete:
        return CategoricalPolicy(spec.obs_dim, context_dim, spec.action_dim, hidden,
                                 unique_rows=spec.finite_states)
    return GaussianPolicy(spec.obs_dim, context_dim, spec.action_dim, hidden,
                          unique_rows=spec.finite_states)
