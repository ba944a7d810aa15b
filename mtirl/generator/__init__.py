"""The shared policy-gradient learner (TRPO, PPO, GAE) and context-conditioned policies."""

from mtirl.generator.gae import gae
from mtirl.generator.learner import GeneratorConfig, PolicyGradientLearner, ValueFunction
from mtirl.generator.policies import (
    CategoricalPolicy,
    ConditionedPolicy,
    GaussianPolicy,
    make_policy,
)
from mtirl.generator.trpo import trpo_step

__all__ = ["CategoricalPolicy", "ConditionedPolicy", "GaussianPolicy", "GeneratorConfig",
           "PolicyGradientLearner", "ValueFunction", "gae", "make_policy", "trpo_step"]
