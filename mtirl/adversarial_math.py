"""Shared maths of adversarial imitation: the log-space AIRL discriminator and its rewards.

AIRL's discriminator (Fu et al. 2018), conditioned on a context c in S-GAIL:

    D(s,a,c) = exp f(s,a,c) / (exp f(s,a,c) + pi(a|s,c))

Dividing through by pi: D = sigmoid(f - log pi). Hence, never forming exp f,

    log D     = f - logaddexp(f, log pi) = logsigmoid(f - log pi)
    log (1-D) = log pi - logaddexp(f, log pi) = logsigmoid(-(f - log pi))
    log D - log(1-D) = f - log pi.

The generator's pseudo-reward with S-GAIL's entropy-regularisation coefficient beta:

    R = log D - log(1-D) + beta log pi = f - (1 - beta) log pi.
"""

from __future__ import annotations

import torch
from torch.nn import functional as F


def airl_logit(f: torch.Tensor, log_pi: torch.Tensor) -> torch.Tensor:
    """The discriminator's logit f - log pi, so that D = sigmoid(logit)."""
    return f - log_pi


def log_d(f: torch.Tensor, log_pi: torch.Tensor) -> torch.Tensor:
    """log D = f - logaddexp(f, log pi)."""
    return f - torch.logaddexp(f, log_pi)


def log_one_minus_d(f: torch.Tensor, log_pi: torch.Tensor) -> torch.Tensor:
    """log (1 - D) = log pi - logaddexp(f, log pi)."""
    return log_pi - torch.logaddexp(f, log_pi)


def discriminator_loss(expert_logit: torch.Tensor, generated_logit: torch.Tensor) -> torch.Tensor:
    """Binary cross-entropy with expert = 1, generator = 0: the negated objective
    E_expert[log D] + E_generator[log(1 - D)], each expectation a mean over its own samples."""
    return -(F.logsigmoid(expert_logit).mean() + F.logsigmoid(-generated_logit).mean())


def airl_reward(f: torch.Tensor, log_pi: torch.Tensor, beta: float) -> torch.Tensor:
    """R = log D - log(1 - D) + beta log pi = f - (1 - beta) log pi."""
    return f - (1.0 - beta) * log_pi


def linear_schedule(start: float, end: float | None, iteration: int, total: int) -> float:
    """beta_i = beta + i * delta_beta with delta_beta = (end - start) / (total - 1); constant
    when `end` is None. The paper's `beta <- beta + delta_beta` once per iteration."""
    if end is None or total <= 1:
        return start
    frac = min(max(iteration, 0), total - 1) / (total - 1)
    return start + (end - start) * frac


def gail_reward(logit: torch.Tensor) -> torch.Tensor:
    """-log(1 - D) with D = sigmoid(logit), computed as softplus(logit): always positive."""
    return F.softplus(logit)


def categorical_posterior_log_prob(logits: torch.Tensor, codes: torch.Tensor) -> torch.Tensor:
    """log Q(c|s,a) of one-hot `codes` [B, K] under posterior logits [B, K]."""
    return (torch.log_softmax(logits, -1) * codes).sum(-1)
