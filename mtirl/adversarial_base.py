"""The one small base class of the adversarial learners, and the per-task composition.

(The equations they share - the log-space AIRL discriminator, the BCE loss, the rewards - are in
:mod:`mtirl.adversarial_math`; this module holds the classes that use them.)

:class:`AdversarialImitation` owns what every adversarial method shares - the generator (a
:class:`~mtirl.generator.PolicyGradientLearner`), a discriminator network, its Adam optimiser,
the iteration counter - and runs one iteration in the paper's order (:meth:`update`):

    1. :meth:`discriminator_step`, ``disc_steps`` times: BCE of expert versus generated
       transitions with D = sigmoid(:meth:`logit`), plus :meth:`disc_penalty`;
    2. :meth:`extra_update` (e.g. InfoGAIL's posterior);
    3. :meth:`generator_rewards`: the generator's :meth:`pseudo_reward` per generated step from
       the updated discriminator;
    4. one policy-gradient step of the learner (value regression, GAE, TRPO or PPO).

A subclass writes its own equations: :meth:`logit` and :meth:`pseudo_reward` (abstract), and may
replace the discriminator's form with :meth:`build_discriminator` and :meth:`f` alone - e.g. a
shaped f(s, a, s') = g(s, c) + gamma h(s', c) - h(s, c) reads ``steps.next_obs`` and
``steps.done``. Networks built in :meth:`build_discriminator` and :meth:`build_extra` are
initialised from ``torch.manual_seed(setup.seed)``, after the generator's, inside a forked RNG:
the same seed always gives the same networks and the global RNG is left untouched.

:class:`PerTask` trains one independent single-task model per task on that task's data only.
"""

from __future__ import annotations

import abc
import dataclasses
import weakref
from collections.abc import Callable
from typing import Any, ClassVar

import torch
from torch import nn

from mtirl.adversarial_math import discriminator_loss, linear_schedule
from mtirl.api import (
    Algorithm,
    AlgorithmContext,
    Policy,
    Steps,
    SuiteSpec,
    TaskSpec,
    Trajectories,
    steps_of,
)
from mtirl.generator import PolicyGradientLearner
from mtirl.nets import encode_actions, forward_from, mlp, state_features
from mtirl.optim import Adam
from mtirl.settings import AdversarialConfig as AdversarialConfig  # re-exported


class AdversarialImitation(Algorithm):
    """Shared loop of the adversarial learners; subclasses give the discriminator and reward.

    Attributes a subclass may use: ``self.spec`` (the :class:`SuiteSpec`), ``self.setup`` (the
    :class:`AlgorithmContext`: seed, total iterations), ``self.config``, ``self.context_dim``
    (the width of c), ``self.learner`` (the generator: ``log_prob``, ``value``, ``policy``),
    ``self.disc`` (the module :meth:`build_discriminator` made; its parameters are what
    ``self.disc_opt`` trains), ``self.rng`` (minibatch sampling), ``self.iteration`` (0-based,
    incremented at the end of :meth:`update`).
    """

    disc_uses_context: ClassVar[bool] = True
    """Whether the discriminator network sees the context c (S-GAIL, cGAIL) or not (GAIL, InfoGAIL)."""
    has_value: ClassVar[bool] = True

    def __init__(self, setup: AlgorithmContext, config: Any, context_dim: int) -> None:
        super().__init__(setup, config)
        self.context_dim = context_dim
        with torch.random.fork_rng(devices=[]):  # seeded initialisation, no global side effect
            torch.manual_seed(setup.seed)
            self.learner = PolicyGradientLearner(self.spec, config.generator, context_dim, setup.seed)
            self.build_discriminator()
            self.build_extra()
        self.disc_opt = Adam(self.disc.parameters(), lr=config.disc_lr)
        self.rng = torch.Generator().manual_seed(setup.seed + 104729)
        self.iteration = 0
        self._expert_steps: tuple[weakref.ref, torch.Tensor, Steps] | None = None
        self._log_pi_generated: tuple[Steps, torch.Tensor, tuple] | None = None

    # -- hooks: the discriminator's form ----------------------------------------------------
    @property
    def shaped(self) -> bool:
        """The config asks for the disentangled form f = g(s, c) + gamma h(s', c) - h(s, c)
        (a ``reward_form`` field set to ``shaped``; AIRL-form methods offer it)."""
        return getattr(self.config, "reward_form", "state_action") == "shaped"

    def build_discriminator(self) -> None:
        """Set ``self.disc``, an ``nn.Module`` holding every parameter of f: by default one MLP
        over :meth:`disc_input` with a scalar out; for ``reward_form = shaped`` a
        :class:`ShapedDiscriminator`."""
        if self.shaped:
            self.disc: nn.Module = ShapedDiscriminator(
                self.spec.obs_dim, self.context_dim if self.disc_uses_context else 0,
                self.config.disc_hidden, self.config.generator.gamma,
                unique_rows=self.spec.finite_states)
            return
        self.disc = mlp(self.disc_input_dim(), self.config.disc_hidden, 1,
                        unique_rows=self.spec.finite_states)

    def disc_input_dim(self) -> int:
        """Width of :meth:`disc_input`."""
        spec = self.spec
        return spec.obs_dim + 1 + spec.action_dim + (self.context_dim if self.disc_uses_context else 0)

    def disc_input(self, steps: Steps) -> torch.Tensor:
        """The default discriminator network's input: features(s), action encoding[, c]."""
        parts = [state_features(steps.obs, steps.absorbing),
                 encode_actions(self.spec, steps.actions, steps.absorbing)]
        if self.disc_uses_context:
            parts.append(steps.context)
        return torch.cat(parts, -1)

    def f(self, steps: Steps) -> torch.Tensor:
        """The discriminator's scalar f [B] per transition (default: f(s, a[, c]), or the shaped
        f(s, a, s') = g + gamma h(s') - h(s))."""
        if self.shaped:
            return self.disc(steps)
        fields = tuple(getattr(steps, k.name) for k in dataclasses.fields(steps))
        return forward_from(self.disc, self._disc_input_of, *fields).squeeze(-1)

    def _disc_input_of(self, *fields: torch.Tensor) -> torch.Tensor:
        """:meth:`disc_input` of the steps made of these fields (for :func:`forward_from`)."""
        return self.disc_input(Steps(*fields))

    def recovered_reward(self, steps: Steps) -> torch.Tensor:
        """The reward this method recovers, [B]: f itself, or g(s, c) for the shaped form (its
        test-time reward: the shaping h is what the dynamics added)."""
        if self.shaped:
            return self.disc.g(steps)
        return self.f(steps)

    def build_extra(self) -> None:
        """Build further networks (under the seeded RNG), e.g. InfoGAIL's posterior."""

    # -- hooks: the method's equations ------------------------------------------------------
    @abc.abstractmethod
    def logit(self, f: torch.Tensor, steps: Steps, log_pi: torch.Tensor) -> torch.Tensor:
        """The discriminator's logit, D = sigmoid(logit); `log_pi` is :meth:`disc_log_pi`."""

    @abc.abstractmethod
    def pseudo_reward(self, f: torch.Tensor, steps: Steps, log_pi: torch.Tensor) -> torch.Tensor:
        """The generator's reward for each generated step; `log_pi` is log pi(a|s,c)."""

    def expert_context(self, expert: Trajectories) -> torch.Tensor:
        """The context c paired with expert steps (default: the task one-hot)."""
        return self.context(expert.task)

    def disc_log_pi(self, steps: Steps) -> torch.Tensor:
        """log pi used inside the discriminator (AIRL form); default log pi(a|s,c)."""
        return self.learner.log_prob(steps.obs, steps.context, steps.actions, steps.absorbing)

    def disc_penalty(self, expert: Steps, generated: Steps) -> torch.Tensor | None:
        """A regulariser added to the discriminator's loss (e.g. a gradient penalty); none here."""
        return None

    def extra_update(self, generated: Steps) -> dict[str, float]:
        """Further per-iteration updates after the discriminator's (InfoGAIL's posterior)."""
        return {}

    def schedule_metrics(self) -> dict[str, float]:
        """Metrics of a method's own schedule (S-GAIL's beta); none here."""
        return {}

    # -- the shared iteration ---------------------------------------------------------------
    def discriminator_step(self, expert: Steps, generated: Steps, log_pi_expert: torch.Tensor,
                           log_pi_generated: torch.Tensor) -> torch.Tensor:
        """One Adam step on the negated objective E_E[log D] + E_G[log(1 - D)] (+ penalty), on
        minibatches when ``disc_minibatch`` is set; returns the loss."""
        ie, ig = self._sample(len(expert)), self._sample(len(generated))
        # the whole batch is the batch itself (its networks' inputs are then built once)
        se = expert if isinstance(ie, slice) else expert.take(ie)
        sg = generated if isinstance(ig, slice) else generated.take(ig)
        loss = discriminator_loss(self.logit(self.f(se), se, log_pi_expert[ie]),
                                  self.logit(self.f(sg), sg, log_pi_generated[ig]))
        penalty = self.disc_penalty(se, sg)
        if penalty is not None:
            loss = loss + penalty
        self.disc_opt.zero_grad()
        loss.backward()
        self.disc_opt.step()
        return loss

    @torch.no_grad()
    def generator_rewards(self, generated: Trajectories, e: Steps, g: Steps,
                          log_pi_expert: torch.Tensor,
                          log_pi_generated: torch.Tensor) -> tuple[torch.Tensor, dict[str, float]]:
        """The pseudo-reward [T, N] of every generated step (`g` = ``generated.flat()``) from the
        updated discriminator, and the discriminator's metrics on expert (`e`) and generated
        steps; the log pi arguments are :meth:`disc_log_pi` of each."""
        f_g = self.f(g)
        log_pi_g = self._policy_log_pi(g)
        r_flat = self.pseudo_reward(f_g, g, log_pi_g)
        logit_e = self.logit(self.f(e), e, log_pi_expert)
        logit_g = self.logit(f_g, g, log_pi_generated)
        rewards = torch.zeros_like(generated.reward)
        rewards[generated.valid] = r_flat
        metrics = {
            "disc/expert_d": torch.sigmoid(logit_e).mean().item(),
            "disc/generator_d": torch.sigmoid(logit_g).mean().item(),
            "disc/accuracy": 0.5 * ((logit_e > 0).float().mean() + (logit_g < 0).float().mean()).item(),
            "reward/mean": r_flat.mean().item(),
            "reward/f_mean": f_g.mean().item(),
        }
        return rewards, metrics

    @property
    def warm(self) -> bool:
        """The generator starts warm (``generator.init = bc``)."""
        return self.config.generator.init == "bc"

    def warm_start(self, expert: Trajectories) -> dict[str, float]:
        """``generator.init = bc``, before the first collection: behaviour cloning of the policy
        on the demonstrations under their contexts, max E_expert[log pi(a|s,c)]
        (``bc_init_steps`` Adam steps), so that the first batch is the cloned policy's own.
        The discriminator and V are warmed in the first :meth:`update`."""
        if not self.warm:
            return {}
        return self.learner.pretrain(expert.with_context(self.expert_context(expert)))

    def update(self, expert: Trajectories, generated: Trajectories) -> dict[str, float]:
        context = self.expert_context(expert)
        metrics: dict[str, float] = {}
        first_warm = self.warm and self.iteration == 0
        if self.iteration == 0 and not self.warm:  # the cold start's optional cloning
            metrics |= self.learner.pretrain(expert.with_context(context))
        e, g = self.expert_steps(expert, context), generated.flat()
        with torch.no_grad():
            dlogpi_e, dlogpi_g = self.disc_log_pi(e), self.disc_log_pi(g)
        self._log_pi_generated = ((g, dlogpi_g, self._policy_state())
                                  if type(self).disc_log_pi is AdversarialImitation.disc_log_pi
                                  else None)
        disc_steps = self.config.generator.init_disc_steps if first_warm else self.config.disc_steps
        for _ in range(disc_steps):
            loss = self.discriminator_step(e, g, dlogpi_e, dlogpi_g)
        metrics |= self.extra_update(g)
        rewards, disc_metrics = self.generator_rewards(generated, e, g, dlogpi_e, dlogpi_g)
        self._log_pi_generated = None
        metrics |= {"disc/loss": loss.item()} | disc_metrics | self.schedule_metrics()
        if first_warm:
            metrics |= self.warm_value(expert.with_context(context), e, generated, rewards)
        metrics |= self.learner.update(generated, rewards, valid_steps=g)
        self.iteration += 1
        return metrics

    def _policy_state(self) -> tuple[tuple[int, int], ...]:
        """Where the policy's parameters lie and how often they were written in place: equal
        while the policy is unchanged."""
        return tuple((p.data_ptr(), p._version) for p in self.learner.policy.parameters())

    def _policy_log_pi(self, g: Steps) -> torch.Tensor:
        """log pi(a|s,c) [B] of the generated steps `g` under the policy now: the update's
        :meth:`disc_log_pi` of these steps where that is the policy's own (the default) and
        the policy is unchanged since it was taken (the same numbers, without another pass);
        otherwise a fresh pass."""
        kept = self._log_pi_generated
        if kept is not None and kept[0] is g and kept[2] == self._policy_state():
            return kept[1]
        return self.learner.log_prob(g.obs, g.context, g.actions, g.absorbing)

    @torch.no_grad()
    def _expert_rewards(self, expert: Trajectories, e: Steps) -> torch.Tensor:
        """The generator's pseudo-reward [T, N] of every demonstration step (`e` =
        ``expert.flat()``), as if the policy had taken it."""
        log_pi = self.learner.log_prob(e.obs, e.context, e.actions, e.absorbing)
        rewards = torch.zeros_like(expert.reward)
        rewards[expert.valid] = self.pseudo_reward(self.f(e), e, log_pi)
        return rewards

    def warm_value(self, expert: Trajectories, e: Steps, generated: Trajectories,
                   rewards: torch.Tensor) -> dict[str, float]:
        """The warm start's value fit: V_phi regressed on the discounted returns of the
        demonstrations and of the first batch under the warmed discriminator's pseudo-reward
        (``init_value_steps`` Adam steps), so that the first advantages are not read off an
        untrained V."""
        expert_rewards = self._expert_rewards(expert, e)
        metrics = self.learner.fit_value([(expert, expert_rewards), (generated, rewards)],
                                         self.config.generator.init_value_steps)
        return metrics | {"init/expert_reward_mean": expert_rewards[expert.valid].mean().item()}

    def expert_steps(self, expert: Trajectories, context: torch.Tensor) -> Steps:
        """``expert.with_context(context).flat()``, kept while the same demonstrations come
        with equal contexts (every iteration, for a task one-hot): the same Steps object, whose
        networks' inputs :func:`~mtirl.nets.forward_from` then builds and groups once."""
        kept = self._expert_steps
        if kept is not None and kept[0]() is expert and torch.equal(kept[1], context):
            return kept[2]
        steps = expert.with_context(context).flat()
        self._expert_steps = (weakref.ref(expert), context, steps)
        return steps

    def _sample(self, n: int) -> torch.Tensor | slice:
        k = self.config.disc_minibatch
        if k <= 0 or k >= n:
            return slice(None)
        return torch.randint(n, (k,), generator=self.rng)

    # -- contract ---------------------------------------------------------------------------
    def policy(self) -> Policy:
        return self.learner.policy

    @torch.no_grad()
    def reward(self, obs, actions, next_obs, done, context, *, absorbing=None,
               next_absorbing=None) -> torch.Tensor:
        """:meth:`recovered_reward`: for the AIRL form f (it recovers the advantage at the
        optimum) or g (shaped form); for the GAIL form the logit log D - log(1 - D)."""
        return self.recovered_reward(steps_of(obs, actions, next_obs, done, context, absorbing,
                                              next_absorbing))

    @torch.no_grad()
    def value(self, obs, context) -> torch.Tensor:
        return self.learner.value(obs, torch.zeros(obs.shape[0], dtype=torch.bool), context)

    def extra_state(self) -> dict[str, Any]:
        return {}

    def load_extra_state(self, state: dict[str, Any]) -> None:
        pass

    def state_dict(self) -> dict[str, Any]:
        return {"learner": self.learner.state_dict(), "disc": self.disc.state_dict(),
                "disc_opt": self.disc_opt.state_dict(), "rng": self.rng.get_state(),
                "iteration": self.iteration, "extra": self.extra_state()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.learner.load_state_dict(state["learner"])
        self.disc.load_state_dict(state["disc"])
        self.disc_opt.load_state_dict(state["disc_opt"])
        self.rng.set_state(state["rng"])
        self.iteration = int(state["iteration"])
        self.load_extra_state(state["extra"])


class EntropyCoefficient:
    """S-GAIL's entropy-regularisation coefficient for the methods that have one (S-GAIL, AIRL,
    InfoGAIL+AIRL), listed before the adversarial base: ``beta`` from the config's ``beta`` and
    ``beta_end``, moved once per iteration (the paper's ``beta <- beta + delta_beta``), and logged
    as the metric ``beta``. Methods without one never see or log it."""

    config: Any
    iteration: int
    setup: AlgorithmContext

    @property
    def beta(self) -> float:
        """beta_i = beta + i * delta_beta: linear from ``beta`` to ``beta_end`` (or constant)."""
        cfg = self.config
        return linear_schedule(cfg.beta, cfg.beta_end, self.iteration, self.setup.total_iterations)

    def schedule_metrics(self) -> dict[str, float]:
        return {"beta": self.beta}


class ShapedDiscriminator(nn.Module):
    """The disentangled AIRL discriminator of Fu et al. 2018 (their eq. 4), conditioned on c:

        f(s, a, s', c) = g(s, c) + gamma h(s', c) - h(s, c)

    g is a state-only reward and h a shaping potential, each an MLP over features(s) (and c).
    Terminals: the paper's code applies gamma h(s') at every step, with no done mask (its
    episodes run to a fixed length). In mtirl's default absorbing mode every step has a
    successor as well - after the goal it is the absorbing state, whose h is learned like any
    other - so f is exactly that. A step marked done (``goal_row`` and ``none`` modes) has no
    successor; there gamma h(s') is taken as 0.
    """

    def __init__(self, obs_dim: int, context_dim: int, hidden: tuple[int, ...], gamma: float, *,
                 unique_rows: bool = False) -> None:
        super().__init__()
        self.context_dim = context_dim
        self.gamma = gamma
        self.g_net = mlp(obs_dim + 1 + context_dim, hidden, 1, unique_rows=unique_rows)
        self.h_net = mlp(obs_dim + 1 + context_dim, hidden, 1, unique_rows=unique_rows)

    def _x(self, obs: torch.Tensor, absorbing: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        parts = [state_features(obs, absorbing)]
        if self.context_dim:
            parts.append(context)
        return torch.cat(parts, -1)

    def g(self, steps: Steps) -> torch.Tensor:
        """The state-only reward g(s, c) [B]."""
        return forward_from(self.g_net, self._x, steps.obs, steps.absorbing, steps.context).squeeze(-1)

    def h(self, obs: torch.Tensor, absorbing: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        """The shaping potential h(s, c) [B]."""
        return forward_from(self.h_net, self._x, obs, absorbing, context).squeeze(-1)

    def forward(self, steps: Steps) -> torch.Tensor:
        h_next = self.h(steps.next_obs, steps.next_absorbing, steps.context)
        h_next = torch.where(steps.done, torch.zeros_like(h_next), h_next)
        return self.g(steps) + self.gamma * h_next - self.h(steps.obs, steps.absorbing, steps.context)


def single_task_spec(spec: SuiteSpec, task: TaskSpec) -> SuiteSpec:
    """The suite seen by a model that learns one task only."""
    return dataclasses.replace(spec, tasks=(dataclasses.replace(task, index=0),))


def route(context: torch.Tensor, models: list[Algorithm],
          fn: Callable[[Algorithm, torch.Tensor], torch.Tensor | None]) -> torch.Tensor | None:
    """Apply fn(model_i, idx) to the rows whose context is task i's one-hot and merge the results
    (None if any model returns None)."""
    task = context.argmax(-1)
    out = None
    for i, model in enumerate(models):
        idx = (task == i).nonzero(as_tuple=True)[0]
        if len(idx) == 0:
            continue
        part = fn(model, idx)
        if part is None:
            return None
        if out is None:
            out = torch.zeros((context.shape[0], *part.shape[1:]), dtype=part.dtype)
        out[idx] = part
    return out


class _RoutedPolicy:
    """Acts with model i for the episodes whose context is task i's one-hot."""

    def __init__(self, models: list[Algorithm]) -> None:
        self.models = models

    def act(self, obs, context, *, deterministic, generator=None):
        return route(context, self.models, lambda m, i: m.policy().act(
            obs[i], torch.ones(len(i), 1), deterministic=deterministic, generator=generator))


class PerTask(Algorithm):
    """One independent single-task model per task, each trained on its own task's episodes only.

    Subclasses set ``Model``, an algorithm class, and ``Config`` (the model's config); the
    capabilities are the model's."""

    Model: ClassVar[type[Algorithm]]

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        model = cls.__dict__.get("Model")
        if model is not None:
            cls.has_value = model.has_value
            cls.learns_reward = model.learns_reward
            cls.uses_rollouts = model.uses_rollouts

    def __init__(self, setup: AlgorithmContext, config: Any) -> None:
        super().__init__(setup, config)
        self.models = [
            self.Model(AlgorithmContext(single_task_spec(setup.spec, t), setup.seed * 1000 + t.index,
                                        setup.total_iterations), config)
            for t in setup.spec.tasks]
        self._policy = _RoutedPolicy(self.models)

    @staticmethod
    def _part(batch: Trajectories, task: int) -> Trajectories:
        sel = batch.select(batch.task == task)
        n = sel.n_episodes
        return dataclasses.replace(sel, task=torch.zeros(n, dtype=torch.int64),
                                   context=torch.ones(n, 1))

    def warm_start(self, expert: Trajectories) -> dict[str, float]:
        return self._merged([model.warm_start(self._part(expert, t.index))
                             for t, model in zip(self.spec.tasks, self.models)])

    def update(self, expert: Trajectories, generated: Trajectories) -> dict[str, float]:
        return self._merged([model.update(self._part(expert, t.index), self._part(generated, t.index))
                             for t, model in zip(self.spec.tasks, self.models)])

    def _merged(self, per_task: list[dict[str, float]]) -> dict[str, float]:
        """Each model's metrics under ``key/<task>`` and their mean under ``key``."""
        merged: dict[str, list[float]] = {}
        for t, m in zip(self.spec.tasks, per_task):
            for key, value in m.items():
                merged.setdefault(key, []).append(value)
                merged.setdefault(f"{key}/{t.name}", []).append(value)
        return {k: sum(v) / len(v) for k, v in merged.items()}

    def policy(self) -> Policy:
        return self._policy

    def reward(self, obs, actions, next_obs, done, context, *, absorbing=None, next_absorbing=None):
        st = steps_of(obs, actions, next_obs, done, context, absorbing, next_absorbing)
        return route(context, self.models, lambda m, i: m.reward(
            st.obs[i], st.actions[i], st.next_obs[i], st.done[i], torch.ones(len(i), 1),
            absorbing=st.absorbing[i], next_absorbing=st.next_absorbing[i]))

    def value(self, obs, context):
        return route(context, self.models, lambda m, i: m.value(obs[i], torch.ones(len(i), 1)))

    def state_dict(self) -> dict[str, Any]:
        return {"models": [m.state_dict() for m in self.models]}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for m, s in zip(self.models, state["models"]):
            m.load_state_dict(s)
