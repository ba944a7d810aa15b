"""Generalised advantage estimation over time-major, padded batches."""

from __future__ import annotations

import torch


def gae(rewards: torch.Tensor, values: torch.Tensor, done: torch.Tensor, valid: torch.Tensor,
        gamma: float, lam: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Advantages and lambda-returns.

    Args:
        rewards: [T, N] reward of step t.
        values: [T+1, N] V(s_t); ``values[T]`` bootstraps episodes still running at T.
        done: [T, N] the episode ends after step t with V(s_{t+1}) = 0.
        valid: [T, N] step t is data; invalid steps get zero advantage.

    delta_t = r_t + gamma (1 - done_t) V(s_{t+1}) - V(s_t)
    A_t     = delta_t + gamma lambda (1 - done_t) A_{t+1}
    returns_t = A_t + V(s_t)
    """
    T = rewards.shape[0]
    notdone = (~done).to(rewards.dtype)
    validf = valid.to(rewards.dtype)
    deltas = (rewards + gamma * notdone * values[1:] - values[:-1]) * validf
    adv = torch.zeros_like(rewards)
    running = torch.zeros_like(rewards[0])
    coef = gamma * lam * notdone
    for t in range(T - 1, -1, -1):
        running = deltas[t] + coef[t] * running
        adv[t] = running
    adv = adv * validf
    return adv, (adv + values[:-1]) * validf
