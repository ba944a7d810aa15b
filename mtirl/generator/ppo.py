"""Proximal policy optimisation (Schulman et al. 2017), the clipped surrogate.

maximise E[ min(rho A, clip(rho, 1 - eps, 1 + eps) A) ] + c_H H(pi),  rho = pi / pi_old,
over a few epochs of minibatches of one batch.
"""

from __future__ import annotations

import torch

from mtirl.generator.policies import ConditionedPolicy
from mtirl.optim import Adam


def ppo_update(policy: ConditionedPolicy, optimizer: Adam, obs: torch.Tensor,
               context: torch.Tensor, actions: torch.Tensor, advantages: torch.Tensor, *,
               clip: float, epochs: int, minibatch: int, entropy_coef: float,
               generator: torch.Generator, max_grad_norm: float = 0.5) -> dict[str, float]:
    with torch.no_grad():
        old_dist = policy.distribution(obs, context)
        old_logp = old_dist.log_prob(actions)
    n = obs.shape[0]
    mb = n if minibatch <= 0 else min(minibatch, n)
    clipped = 0.0
    count = 0
    for _ in range(epochs):
        perm = torch.randperm(n, generator=generator)
        for start in range(0, n, mb):
            idx = perm[start:start + mb]
            dist = policy.distribution(obs[idx], context[idx])
            ratio = torch.exp(dist.log_prob(actions[idx]) - old_logp[idx])
            adv = advantages[idx]
            surr = torch.min(ratio * adv, ratio.clamp(1 - clip, 1 + clip) * adv).mean()
            loss = -surr - entropy_coef * dist.entropy().mean()
            optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(policy.parameters(), max_grad_norm)
            optimizer.step()
            clipped += ((ratio - 1).abs() > clip).float().mean().item()
            count += 1
    with torch.no_grad():
        kl = torch.distributions.kl_divergence(old_dist, policy.distribution(obs, context)).mean()
    return {"gen/kl": kl.item(), "gen/clip_fraction": clipped / max(count, 1)}
