"""The config dataclasses of the built-in algorithms, one per algorithm, side by side.

Each algorithm's file (``sgail.py``, ``airl.py`` ...) holds its equations and names its config
here (``Config = SGAILConfig``); this module imports neither torch nor numpy, so ``mtirl
describe`` shows a config without building the algorithm's networks. The shared groups
(:class:`~mtirl.settings.AdversarialConfig`, :class:`~mtirl.settings.GeneratorConfig`) are in
:mod:`mtirl.settings`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from mtirl.config import param
from mtirl.settings import AdversarialConfig


@dataclass(frozen=True)
class SGAILConfig(AdversarialConfig):
    """Settings of S-GAIL."""

    beta: float = param(0.9, "entropy-regularisation coefficient beta at the first iteration",
                        ge=0.0, le=1.0)
    beta_end: float | None = param(
        None, "beta at the last iteration, reached linearly (none = constant beta)", ge=0.0, le=1.0)
    reward_form: Literal["state_action", "shaped"] = param(
        "state_action", "f(s, a, c) (state_action, the paper's) or the disentangled "
        "g(s, c) + gamma h(s', c) - h(s, c) of Fu et al. 2018 (shaped; the recovered reward is g)")


@dataclass(frozen=True)
class AIRLConfig(AdversarialConfig):
    """Settings of each single-task AIRL model."""

    beta: float = param(0.0, "ERC coefficient beta (0 = plain AIRL)", ge=0.0, le=1.0)
    beta_end: float | None = param(None, "beta at the last iteration (none = constant)",
                                   ge=0.0, le=1.0)
    reward_form: Literal["state_action", "shaped"] = param(
        "state_action", "each task's model's f(s, a) (state_action, the paper's) or the "
        "disentangled g(s) + gamma h(s') - h(s) of Fu et al. 2018 (shaped; the recovered reward "
        "is g); one model per task, so nothing sees c")


@dataclass(frozen=True)
class GAILConfig(AdversarialConfig):
    """Settings of each single-task GAIL model."""

    entropy_weight: float = param(0.0, "lambda_H, the causal-entropy weight", ge=0.0)


@dataclass(frozen=True)
class CGAILConfig(AdversarialConfig):
    """Settings of conditional GAIL."""

    entropy_weight: float = param(0.0, "lambda_H, the causal-entropy weight", ge=0.0)


@dataclass(frozen=True)
class InfoGAILConfig(AdversarialConfig):
    """Settings of InfoGAIL."""

    codes: int = param(0, "number of latent codes K (0 = the suite's number of tasks)", ge=0)
    lambda1: float = param(0.0, "entropy weight lambda1", ge=0.0)
    lambda2: float = param(1.0, "mutual-information weight lambda2", ge=0.0)
    posterior_hidden: tuple[int, ...] = param((128, 128), "hidden widths of Q(c|s,a)")


@dataclass(frozen=True)
class InfoGAILAIRLConfig(InfoGAILConfig):
    """Settings of InfoGAIL+AIRL."""

    beta: float = param(0.0, "ERC coefficient beta (0 = no ERC)", ge=0.0, le=1.0)
    beta_end: float | None = param(None, "beta at the last iteration (none = constant)",
                                   ge=0.0, le=1.0)


@dataclass(frozen=True)
class BCConfig:
    """Settings of behaviour cloning."""

    lr: float = param(1e-3, "Adam learning rate", gt=0.0)
    steps_per_iteration: int = param(10, "full-batch Adam steps per iteration", ge=1)
    hidden: tuple[int, ...] = param((128, 128), "policy hidden layer widths")


@dataclass(frozen=True)
class MCEIRLConfig:
    """Settings of tabular maximum-causal-entropy IRL."""

    gamma: float = param(0.95, "discount of the soft value iteration and of the visitations "
                         "(1 = the undiscounted log-likelihood)", gt=0.0, le=1.0)
    lr: float = param(0.1, "learning rate of the reward parameters theta", gt=0.0)
    steps_per_iteration: int = param(20, "full-batch gradient steps per iteration", ge=1)
    optimizer: Literal["adam", "sgd"] = param(
        "adam", "adam, or sgd = plain gradient ascent", choices=("adam", "sgd"))
    l2: float = param(1e-3, "lambda, L2 penalty on theta (keeps never-visited states' "
                      "rewards finite)", ge=0.0)
    features: Literal["state", "state_action"] = param(
        "state_action", "reward features: state_action (default) = one-hot phi(s, a), "
        "r_k(s, a) (the absorbing state keeps one feature for all its actions); state = "
        "one-hot phi(s), r_k(s), the earlier default. A "
        "state reward of the step's own state cannot tell which goal a step enters from a cell "
        "next to both goals, nor pay the step into the goal more than the step beside it",
        choices=("state", "state_action"))
