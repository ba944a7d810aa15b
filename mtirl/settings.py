"""The framework's config dataclasses: the run, the policy-gradient learner and what every
adversarial learner shares.

They live in a module that imports neither torch nor numpy, so that ``mtirl describe`` can show
them (and a plugin's own config built on them) without importing the networks that use them;
:mod:`mtirl.runner`, :mod:`mtirl.generator` and :mod:`mtirl.adversarial_base` re-export them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from mtirl.config import param


@dataclass(frozen=True)
class GeneratorConfig:
    """Settings of the policy-gradient learner shared by the adversarial algorithms."""

    learner: Literal["trpo", "ppo"] = param("trpo", "policy update: trpo (the paper's) or ppo")
    hidden: tuple[int, ...] = param((128, 128), "policy hidden layer widths")
    value_hidden: tuple[int, ...] = param((128, 32), "value-function hidden layer widths")
    gamma: float = param(0.95, "discount factor", ge=0.0, le=1.0)
    gae_lambda: float = param(0.97, "GAE lambda (1 = Monte-Carlo, 0 = one-step TD)", ge=0.0, le=1.0)
    value_target: Literal["return", "reward"] = param(
        "return", "what V_phi regresses on: the lambda-return (default) or the one-step pseudo-"
        "reward, the paper's algorithm box read literally")
    value_lr: float = param(1e-3, "Adam learning rate of V_phi (the paper's alpha_phi)", gt=0.0)
    value_epochs: int = param(5, "passes over the batch per value update", ge=1)
    value_minibatch: int = param(1024, "value minibatch size (0 = full batch)", ge=0)
    normalize_advantages: bool = param(True, "standardise advantages per batch")
    max_kl: float = param(0.01, "TRPO trust region: largest mean KL per step", gt=0.0)
    cg_damping: float = param(0.1, "TRPO conjugate-gradient damping", ge=0.0)
    cg_iters: int = param(10, "TRPO conjugate-gradient iterations", ge=1)
    backtrack_steps: int = param(10, "TRPO line-search halvings", ge=1)
    fvp_samples: int = param(2048, "samples per Fisher-vector product (0 = whole batch)", ge=0)
    fvp: Literal["auto", "autograd", "analytic"] = param(
        "auto", "how TRPO's Fisher-vector products are computed: analytic (J^T M J v through the "
        "policy's layers: the same matrix to rounding, fewer matrix products), autograd (the "
        "KL's Hessian by double backward; the results of releases before auto, bit for bit), or "
        "auto: analytic for the built-in MLP policies, autograd for any other",
        choices=("auto", "autograd", "analytic"))
    init: Literal["none", "bc"] = param(
        "none", "the generator's start: none (the papers' cold start; bc_init_steps > 0 still "
        "clones the policy inside the first update, after the first collection) or bc, a warm "
        "start from the demonstrations: behaviour cloning (bc_init_steps) before the first "
        "collection, so that the first batch is the cloned policy's own; then, in the first "
        "update, the discriminator warmed (init_disc_steps) and V fitted to the demonstrations' "
        "and the first batch's returns under the warmed reward (init_value_steps) before the "
        "first policy step", choices=("none", "bc"))
    bc_init_steps: int = param(
        0, "full-batch Adam steps of behaviour cloning on the demonstrations (0 = none, the "
        "papers' setting; under init=bc 0 means 1000)", ge=0)
    bc_init_lr: float = param(1e-3, "Adam learning rate of the behaviour-cloning warm start", gt=0.0)
    init_disc_steps: int = param(
        100, "init=bc: discriminator Adam steps in the first update (instead of disc_steps), "
        "against the cloned policy's first batch", ge=1)
    init_value_steps: int = param(
        500, "init=bc: Adam steps (minibatches of value_minibatch) of V's regression on the "
        "demonstrations' and the first batch's discounted returns under the warmed reward, "
        "before the first advantages", ge=1)
    absorbing_log_pi: Literal["zero", "entropy"] = param(
        "zero", "log pi in the absorbing state, where no choice is made: zero (default) or minus "
        "the policy's entropy there, the expected log pi of a step. With continuous actions log pi "
        "is a density, positive for a narrow policy, and reward terms in log pi (S-GAIL's beta "
        "log pi, AIRL's) then pay every step before the goal more than a step in the absorbing "
        "state: entropy gives the absorbing state the same expected term")
    ppo_lr: float = param(3e-4, "PPO Adam learning rate", gt=0.0)
    ppo_clip: float = param(0.2, "PPO ratio clip", gt=0.0)
    ppo_epochs: int = param(4, "PPO epochs per batch", ge=1)
    ppo_minibatch: int = param(1024, "PPO minibatch size (0 = full batch)", ge=0)
    ppo_entropy: float = param(0.0, "PPO entropy bonus (the ERC already prices entropy)", ge=0.0)


@dataclass(frozen=True)
class AdversarialConfig:
    """Settings every adversarial learner shares (embedded in each algorithm's config)."""

    disc_lr: float = param(1e-3, "discriminator Adam learning rate alpha_w (paper: 1e-3)", gt=0.0)
    disc_steps: int = param(5, "discriminator Adam steps per iteration (the authors' code: 1, "
                            "over 100x more iterations)", ge=1)
    disc_minibatch: int = param(0, "samples per discriminator step from each side (0 = all)", ge=0)
    disc_hidden: tuple[int, ...] = param((128, 128), "hidden widths of the discriminator network")
    generator: GeneratorConfig = param(factory=GeneratorConfig, doc="the policy-gradient learner")


@dataclass(frozen=True)
class RunConfig:
    """Settings of the training loop (``--set run.<key>=...``)."""

    iterations: int = param(150, "training iterations (collect, update)", ge=1)
    envs_per_task: int = param(64, "generator episodes per task per iteration", ge=1)
    demos: int = param(30, "expert demonstrations per task (the paper's text: 30)", ge=1)
    demo_seed: int = param(0, "seed of the demonstration set (fixed across run seeds)", ge=0)
    demo_file: str = param("", "a demonstration .npz to use instead of the suite's expert "
                           "(as `mtirl demos` writes), or minari:<dataset id> for a local Minari "
                           "dataset; empty = generate and cache")
    demo_tasks: str = param("", "the task of each episode of a Minari dataset: '' = its 'task' "
                            "info, task=<name> = all one task, goal[:<radius>] = the task whose "
                            "goal is within radius of its desired_goal")
    terminal: Literal["absorbing", "goal_row", "none"] = param(
        "absorbing", "terminal handling: absorbing state (default; no reward stops at the goal),"
        " goal_row (the authors' extra goal row), none (the episode just ends)")
    eval_every: int = param(10, "evaluate every K iterations (and at the end)", ge=1)
    eval_trials: int = param(40, "evaluation episodes per task from random starts", ge=1)
    eval_all_starts: bool = param(True, "also evaluate from every start state when finite")
    value_map_every: int = param(50, "log V(s, c) images every K iterations", ge=1)
    reward_every: int = param(50, "measure the learned reward against the true one every K "
                              "iterations (and at the end), on suites with a tabular MDP", ge=1)
    render_every: int = param(50, "record a rendered greedy episode per task every K iterations "
                              "(and at the end), where the suite can render", ge=1)
    success_bar: float = param(0.975, "success fraction per task that counts as solved (39/40)",
                               ge=0.0, le=1.0)
    bar_hold: int = param(3, "consecutive evaluations at the bar that count as holding it", ge=1)
    checkpoint_every: int = param(10, "write checkpoint.pt every N iterations (and at the end)", ge=1)
    threads: int = param(1, "torch intra-op threads while collecting and evaluating (1 is fastest "
                         "for these small batches)", ge=1)
    update_threads: int = param(
        1, "torch intra-op threads during the algorithm's update (0 = the cores the run may use: "
        "$MTIRL_CORES or the CPU affinity). 0 made the update 1.2-1.45x faster on 2 cores, but "
        "torch splits sums across threads, so the last bits of results and with them the path "
        "of training differ from 1 thread's (1 keeps results identical to earlier versions)",
        ge=0)
    unique_rows: bool = param(
        True, "on suites whose observations come from a small finite set (grid2), networks "
        "evaluate each distinct input row once per pass: the same function and gradients, "
        "summed in another order, so the last bits of results differ from false's (false "
        "reproduces results of versions before it)")
    thin_input_grad: bool = param(
        True, "networks' first layers with fewer than 16 inputs take their weight gradient as "
        "(x^T g)^T, a product the BLAS runs several times faster than autograd's g^T x: the same "
        "function, its sums in another order, so the last bits of results differ from false's "
        "(false reproduces results of versions before it)")
    sinks: tuple[str, ...] = param(("rerun",), "output sinks besides metrics.jsonl, by name in the "
                                   "entry-point group mtirl.sinks (rerun = recording.rrd)")
