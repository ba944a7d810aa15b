"""Retrain: freeze a finished run's learned reward and train a fresh generator on it alone.

Does the reward an imitation learner recovered make a new policy solve the tasks, with no
demonstrations and no discriminator updates? :class:`Retrain` is an ordinary
:class:`~mtirl.api.Algorithm` whose reward is the source run's, frozen, and whose generator is a
new :class:`~mtirl.generator.PolicyGradientLearner` (the source's generator settings, or the
defaults for methods that have none). Each generated step is paid

    r_t = r_source(s_t, a_t, s_{t+1}, done_t, c)        (the source algorithm's ``reward``)

on the flat transitions of the batch (absorbing rows included, as in the source's training),
with c the task one-hot or, for latent-code methods, the code the source run assigned to the
task; for a suite that describes its tasks by descriptors (a family), the task's descriptor, so
that the retrain may train on tasks the source never saw (reacher-ring's held-out angles:
``--set suite.angles=11.25 --set suite.held_out=0``). It runs through the runner's loop, so
evaluation (true success per task), metrics.jsonl, the recording and summary.json are those of
any run. ``--suite`` / ``--set suite.key=value`` retrain on another suite with the same tasks
and spaces, e.g. grid2's ``layout=shifted``: does the reward transfer to dynamics the
demonstrator never saw?

Controls (``--set reward=...``), so that a retrained success says how much of it the learned
reward earned: ``constant`` pays 0 on every step, absorbing rows included (no signal at all: what
the fresh generator reaches by itself); ``true`` pays the suite's own reward of each step (the
environment's, 0 after the episode ended), the ceiling for this generator and budget. ``learned``
(default) is the source's reward. The source run is loaded for every choice (its tasks, contexts
and generator settings).

The result is written to ``RUN_DIR/retrain/<suite>/seed<k>/`` (``<suite>`` followed by
``-key=value`` for each ``suite.*`` override, and ``-reward=<control>`` for a control) unless
another folder is given.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import torch

from mtirl import registry
from mtirl.api import Algorithm, AlgorithmContext, Policy, Suite, SuiteSpec, Trajectories
from mtirl.config import apply_overrides, build_config, param
from mtirl.errors import ConfigError, MtirlError
from mtirl.generator import GeneratorConfig, PolicyGradientLearner
from mtirl.lock import RunLock
from mtirl.rewards import LoadedRun, load_run, reward_context
from mtirl.runner import (
    MAX_SEED,
    ProgressFn,
    RunSpec,
    Training,
    build_algorithm,
    check_memory,
    open_folder,
)


@dataclass(frozen=True)
class RetrainConfig:
    """Settings of a retrain."""

    source: str = param("", "the run folder whose learned reward is frozen")
    reward: Literal["learned", "constant", "true"] = param(
        "learned", "what each generated step is paid: learned (the source's frozen reward), "
        "constant (0 everywhere: the no-signal control) or true (the suite's own reward: the "
        "ceiling control)", choices=("learned", "constant", "true"))
    generator: GeneratorConfig = param(
        factory=GeneratorConfig, doc="the fresh policy-gradient learner (default: the source "
        "run's own settings with no warm start, init none and bc_init_steps 0: there are no "
        "demonstrations)")


class Retrain(Algorithm):
    """A fresh generator trained on a frozen learned reward (see the module docstring).

    ``Retrain(setup, config, source)``: `setup` describes the suite it trains on (the source's,
    or one with the same tasks and spaces), `source` the :class:`~mtirl.rewards.LoadedRun` whose
    reward it uses (loaded from ``config.source`` when omitted).
    """

    Config = RetrainConfig
    uses_rollouts = True
    learns_reward = True  # the frozen reward: `reward` is the source's
    has_value = True

    def __init__(self, setup: AlgorithmContext, config: RetrainConfig,
                 source: LoadedRun | None = None) -> None:
        super().__init__(setup, config)
        self.source = source if source is not None else load_run(config.source)
        check_compatible(self.source.suite.spec, setup.spec)
        if setup.spec.has_descriptors:  # a family: each task is its own descriptor, new ones too
            self.task_contexts = setup.spec.contexts(torch.arange(setup.spec.n_tasks))
        else:  # c of each task: what the source's reward was trained with for it
            self.task_contexts = torch.cat([reward_context(self.source, t.index, 1)
                                            for t in setup.spec.tasks])
        self.context_dim = self.task_contexts.shape[1]
        with torch.random.fork_rng(devices=[]):  # seeded initialisation, no global side effect
            torch.manual_seed(setup.seed)
            self.learner = PolicyGradientLearner(setup.spec, config.generator, self.context_dim,
                                                 setup.seed)
        self.iteration = 0

    def context(self, task: torch.Tensor) -> torch.Tensor:
        return self.task_contexts[task]

    def update(self, expert: Trajectories, generated: Trajectories | None) -> dict[str, float]:
        """One policy-gradient step on the frozen reward of every generated step (`expert` is not
        used)."""
        if generated is None:
            raise MtirlError("retrain needs generated rollouts")
        steps = generated.flat()
        if self.config.reward == "true":
            r = generated.reward[generated.valid]
        elif self.config.reward == "constant":
            r = torch.zeros(int(generated.valid.sum()))
        else:
            r = self.reward(steps.obs, steps.actions, steps.next_obs, steps.done, steps.context,
                            absorbing=steps.absorbing, next_absorbing=steps.next_absorbing)
        rewards = torch.zeros_like(generated.reward)
        rewards[generated.valid] = r
        metrics = {"reward/mean": r.mean().item(), "reward/std": r.std().item() if len(r) > 1 else 0.0}
        metrics |= self.learner.update(generated, rewards)
        self.iteration += 1
        return metrics

    def policy(self) -> Policy:
        return self.learner.policy

    @torch.no_grad()
    def reward(self, obs, actions, next_obs, done, context, *, absorbing=None,
               next_absorbing=None) -> torch.Tensor:
        """The source algorithm's reward, frozen."""
        return self.source.algo.reward(obs, actions, next_obs, done, context, absorbing=absorbing,
                                       next_absorbing=next_absorbing)

    @torch.no_grad()
    def value(self, obs, context) -> torch.Tensor:
        return self.learner.value(obs, torch.zeros(obs.shape[0], dtype=torch.bool), context)

    def state_dict(self) -> dict[str, Any]:
        # the frozen reward is the source's checkpoint; only the new generator is trained here
        return {"learner": self.learner.state_dict(), "iteration": self.iteration}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.learner.load_state_dict(state["learner"])
        self.iteration = int(state["iteration"])


def check_compatible(source: SuiteSpec, target: SuiteSpec) -> None:
    """Refuse, with one line, a suite whose tasks or spaces differ from the source run's. Tasks
    described by descriptors (a family) may differ, tasks never trained on included, when the
    descriptors are of one length: the reward is asked about the task its c describes."""
    src_tasks, tgt_tasks = [t.name for t in source.tasks], [t.name for t in target.tasks]
    if source.has_descriptors or target.has_descriptors:
        if source.has_descriptors != target.has_descriptors or \
                source.context_dim != target.context_dim:
            def what(spec: SuiteSpec) -> str:
                return (f"descriptors of length {spec.context_dim}" if spec.has_descriptors
                        else "one-hot contexts")
            raise MtirlError(f"suite {target.name!r} describes its tasks by {what(target)}, but "
                             f"the reward was learned on {source.name!r} with {what(source)}")
    elif src_tasks != tgt_tasks:
        raise MtirlError(f"suite {target.name!r} has tasks {', '.join(tgt_tasks)}, but the reward "
                         f"was learned on {source.name!r} with tasks {', '.join(src_tasks)}")
    if source.observation_space != target.observation_space:
        raise MtirlError(f"suite {target.name!r} observes {target.observation_space}, but the reward "
                         f"was learned on {source.observation_space} ({source.name!r})")
    if source.action_space != target.action_space:
        raise MtirlError(f"suite {target.name!r} acts in {target.action_space}, but the reward "
                         f"was learned with {source.action_space} ({source.name!r})")


# -- one retrain run --------------------------------------------------------------------------

@dataclass(frozen=True)
class RetrainSpec:
    """Everything a retrain needs, resolved and checked before anything is written."""

    source: LoadedRun
    run_spec: RunSpec
    """``algo`` is ``retrain``; its ``algo_config`` a :class:`RetrainConfig`."""
    suite: Suite
    path: Path
    """The output folder."""


def _split(overrides: Mapping[str, str]) -> tuple[dict[str, str], dict[str, str], dict[str, str]]:
    run, suite, algo = {}, {}, {}
    for key, value in overrides.items():
        head, _, rest = key.partition(".")
        if head == "run" and rest:
            run[rest] = value
        elif head == "suite" and rest:
            suite[rest] = value
        else:
            algo[key] = value
    return run, suite, algo


def resolve_retrain(run_dir: Path | str, *, suite: str | None = None,
                    overrides: Mapping[str, str] | None = None, iterations: int | None = None,
                    seed: int = 0, out: Path | None = None) -> RetrainSpec:
    """Load the source run and resolve the retrain's configs.

    `overrides` are ``--set`` pairs: ``run.*`` (on top of the source's run settings, so that its
    terminal mode is kept), ``suite.*`` (on top of the source's suite config when `suite` is the
    source's suite or None, else on the named suite's defaults) and ``generator.*``. `out` is the
    output folder (default ``RUN_DIR/retrain/<suite>/seed<seed>``)."""
    if not 0 <= seed <= MAX_SEED:
        raise ConfigError(f"seed must be in 0..{MAX_SEED}, got {seed}")
    source = load_run(run_dir)
    src = source.run_spec
    run_over, suite_over, algo_over = _split(overrides or {})
    name = suite or src.suite
    suite_cls = registry.load_suite(name)
    if name == src.suite:
        suite_cfg = apply_overrides(src.suite_config, suite_over, what=f"suite {name!r}",
                                    prefix="suite.")
    else:
        suite_cfg = build_config(suite_cls.Config, suite_over, what=f"suite {name!r}",
                                 prefix="suite.")
    target = suite_cls(suite_cfg)
    check_compatible(source.suite.spec, target.spec)
    if iterations is not None:
        run_over["iterations"] = str(iterations)
    run_cfg = apply_overrides(src.run, run_over, what="run", prefix="run.")
    for sink in run_cfg.sinks:
        registry.load_sink(sink)  # unknown or broken sinks are refused now, not mid-run
    generator = getattr(src.algo_config, "generator", None)
    if not isinstance(generator, GeneratorConfig):
        generator = GeneratorConfig()
    base = RetrainConfig(source=str(source.path),
                         generator=dataclasses.replace(generator, init="none",
                                                                   bc_init_steps=0))
    if "source" in algo_over:
        raise ConfigError("the source is the RUN_DIR argument, not a --set key")
    algo_cfg = apply_overrides(base, algo_over, what="retrain")
    run_spec = RunSpec("retrain", name, seed, run_cfg, algo_cfg, suite_cfg,
                       label=f"retrain-{src.name}")
    tag = name + "".join(f"-{k}={v}" for k, v in sorted(suite_over.items()))
    if algo_cfg.reward != "learned":
        tag += f"-reward={algo_cfg.reward}"
    path = out if out is not None else source.path / "retrain" / tag / f"seed{seed}"
    return RetrainSpec(source, run_spec, target, path)


def _no_demos(spec: SuiteSpec) -> Trajectories:
    """An empty demonstration batch: a retrain imitates nothing."""
    return Trajectories.zeros(spec.horizon, 0, spec.obs_dim,
                              None if spec.discrete else spec.action_dim, spec.context_dim)


class _RetrainTraining(Training):
    """The runner's loop around a prebuilt :class:`Retrain` instead of a registered algorithm.

    ``retrain`` is not a registered name, so the algorithm is passed in; everything else is the
    runner's own.
    """

    def __init__(self, algo: Retrain, run_spec: RunSpec, suite: Suite, path: Path) -> None:
        super().__init__(run_spec, suite, _no_demos(suite.spec), Path(), path, None, algo=algo)

    def summary(self, status: str) -> dict[str, Any]:
        source: LoadedRun = self.algo.source  # type: ignore[attr-defined]
        return super().summary(status) | {
            "demos": "", "source": str(source.path), "source_algo": source.run_spec.algo,
            "source_suite": source.run_spec.suite, "source_iteration": source.iteration}


def execute_retrain(spec: RetrainSpec, *, force: bool = False,
                    progress: ProgressFn | None = None) -> dict[str, Any]:
    """Train the fresh generator of `spec` to the end, writing its folder; returns the summary
    (the runner's, plus ``source``, ``source_algo``, ``source_suite`` and ``source_iteration``).
    A folder that holds a run already is refused unless `force`."""
    run_spec, suite, path = spec.run_spec, spec.suite, spec.path
    check_memory(suite.spec, run_spec.run)
    algo = build_algorithm(Retrain, run_spec, suite, spec.source)
    with RunLock(path):
        open_folder(path, run_spec, force=force)
        return _RetrainTraining(algo, run_spec, suite, path).run(progress)


def retrain(run_dir: Path | str, *, suite: str | None = None,
            overrides: Mapping[str, str] | None = None, iterations: int | None = None,
            seed: int = 0, out: Path | None = None, force: bool = False,
            progress: ProgressFn | None = None) -> dict[str, Any]:
    """:func:`resolve_retrain` then :func:`execute_retrain`; returns the summary."""
    spec = resolve_retrain(run_dir, suite=suite, overrides=overrides, iterations=iterations,
                           seed=seed, out=out)
    return execute_retrain(spec, force=force, progress=progress)
