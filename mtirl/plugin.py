"""The public API for plugin authors: everything a third-party algorithm or suite may import.

    from mtirl.plugin import Algorithm, Suite, SuiteSpec, TaskSpec, Trajectories, param, ...

Names not listed in ``__all__`` here (and modules other than this one, :mod:`mtirl.plugin_config`
and :mod:`mtirl.testing`) are private and may change without notice. Declare the plugin API your
module is built for, and the registry refuses it in one line on an incompatible mtirl (while the
major is 0 every minor version breaks; see :func:`api_compatible`):

    MTIRL_API = "0.2"
"""

from mtirl import api_compatible
from mtirl.adversarial_base import AdversarialConfig, AdversarialImitation, PerTask
from mtirl.adversarial_math import (
    airl_logit,
    airl_reward,
    discriminator_loss,
    gail_reward,
    linear_schedule,
    log_d,
    log_one_minus_d,
)
from mtirl.api import (
    API_VERSION,
    Algorithm,
    AlgorithmContext,
    Policy,
    Scene,
    Steps,
    Suite,
    SuiteSpec,
    TabularMDP,
    TaskSpec,
    Trajectories,
    ValueMapSpec,
    register_task_envs,
    steps_of,
)
from mtirl.config import param
from mtirl.eval_setup import EvalSetup, Evaluator, task_context
from mtirl.generator import (
    CategoricalPolicy,
    ConditionedPolicy,
    GaussianPolicy,
    GeneratorConfig,
    PolicyGradientLearner,
    make_policy,
)
from mtirl.nets import encode_actions, mlp, state_features
from mtirl.sinks import Sink, SinkSetup
from mtirl.state import LoopState

__all__ = [
    "API_VERSION", "api_compatible",
    # contracts and batch types
    "Algorithm", "AlgorithmContext", "Policy", "Scene", "Suite", "SuiteSpec", "TaskSpec",
    "Trajectories", "ValueMapSpec", "Steps", "steps_of", "register_task_envs", "TabularMDP",
    # evaluators and sinks: what runs after each update, where the output goes
    "Evaluator", "EvalSetup", "LoopState", "task_context", "Sink", "SinkSetup",
    # configs
    "param", "AdversarialConfig", "GeneratorConfig",
    # the shared generator and the adversarial base
    "AdversarialImitation", "PerTask", "PolicyGradientLearner", "ConditionedPolicy",
    "CategoricalPolicy", "GaussianPolicy", "make_policy",
    # network builders and the adversarial maths
    "mlp", "state_features", "encode_actions", "airl_logit", "airl_reward", "gail_reward",
    "discriminator_loss", "log_d", "log_one_minus_d", "linear_schedule",
]
