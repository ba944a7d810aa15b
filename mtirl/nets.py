"""Small network builders shared by every algorithm."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from mtirl.api import SuiteSpec


def mlp(in_dim: int, hidden: Sequence[int], out_dim: int, *, slope: float = 0.01) -> nn.Sequential:
    """in -> hidden... -> out with leaky-ReLU between layers (the S-GAIL code's choice)."""
    layers: list[nn.Module] = []
    last = in_dim
    for width in hidden:
        layers += [nn.Linear(last, width), nn.LeakyReLU(slope)]
        last = width
    layers.append(nn.Linear(last, out_dim))
    return nn.Sequential(*layers)


def state_features(obs: torch.Tensor, absorbing: torch.Tensor) -> torch.Tensor:
    """[..., d] observations and [...] absorbing flags -> [..., d + 1] network inputs.

    The absorbing state is the zero observation with the extra flag set, so a reward or value
    network can tell it apart from every real state.
    """
    flag = absorbing.to(obs.dtype).unsqueeze(-1)
    return torch.cat([obs * (1.0 - flag), flag], dim=-1)


def encode_actions(spec: SuiteSpec, actions: torch.Tensor, absorbing: torch.Tensor) -> torch.Tensor:
    """Actions as network inputs: one-hot for discrete spaces, raw for continuous; zero in the
    absorbing state, where the action is meaningless."""
    if spec.discrete:
        enc = nn.functional.one_hot(actions, spec.action_dim).to(torch.float32)
    else:
        enc = actions.reshape(*actions.shape[: absorbing.dim()], -1).to(torch.float32)
    return enc * (~absorbing).to(torch.float32).unsqueeze(-1)
