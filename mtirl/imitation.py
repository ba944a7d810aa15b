"""The one small base class of the adversarial learners, and the per-task composition.

:class:`AdversarialImitation` owns what every adversarial method shares - the generator (a
:class:`~mtirl.generator.PolicyGradientLearner`), a scalar network f over (s, a[, c]), its Adam
optimiser, the beta schedule position - and runs one iteration in the paper's order:

    1. k discriminator steps on expert versus generated (s, a) pairs, D = sigmoid(logit);
    2. the generator's pseudo-reward from the updated discriminator;
    3. one policy-gradient step (value regression, GAE, TRPO or PPO).

A subclass writes its own equations: :meth:`logit` and :meth:`pseudo_reward` (and, for latent-code
methods, :meth:`extra_update`). :class:`PerTask` trains one independent single-task model per
task on that task's data only.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

import torch

from mtirl.adversarial import discriminator_loss, linear_schedule
from mtirl.api import Algorithm, AlgorithmContext, Policy, SuiteSpec, TaskSpec, Trajectories
from mtirl.config import param
from mtirl.generator import GeneratorConfig, PolicyGradientLearner
from mtirl.nets import encode_actions, mlp, state_features


@dataclass(frozen=True)
class Steps:
    """The valid steps of a batch, flattened (B = number of valid steps)."""

    obs: torch.Tensor  # [B, d]
    actions: torch.Tensor  # [B] or [B, a]
    context: torch.Tensor  # [B, k]
    absorbing: torch.Tensor  # [B]

    @classmethod
    def of(cls, batch: Trajectories) -> Steps:
        T = batch.horizon
        v = batch.valid
        ctx = batch.context.unsqueeze(0).expand(T, -1, -1)
        return cls(batch.obs[:T][v], batch.actions[v], ctx[v], batch.absorbing[:T][v])

    def __len__(self) -> int:
        return self.obs.shape[0]

    def take(self, idx: torch.Tensor | slice) -> Steps:
        return Steps(self.obs[idx], self.actions[idx], self.context[idx], self.absorbing[idx])


@dataclass(frozen=True)
class AdversarialConfig:
    """Settings every adversarial learner shares (embedded in each algorithm's config)."""

    disc_lr: float = param(1e-3, "discriminator Adam learning rate alpha_w (paper: 1e-3)", gt=0.0)
    disc_steps: int = param(5, "discriminator Adam steps per iteration (the authors' code: 1, "
                            "over 100x more iterations)", ge=1)
    disc_minibatch: int = param(0, "samples per discriminator step from each side (0 = all)", ge=0)
    disc_hidden: tuple[int, ...] = param((128, 128), "hidden widths of the discriminator network")
    generator: GeneratorConfig = param(factory=GeneratorConfig, doc="the policy-gradient learner")


class AdversarialImitation(Algorithm):
    """Shared loop of the adversarial learners; subclasses give the discriminator and reward."""

    disc_uses_context: ClassVar[bool] = True
    """Whether the discriminator network sees the context c (S-GAIL, cGAIL) or not (GAIL, InfoGAIL)."""

    def __init__(self, ctx: AlgorithmContext, config: Any, ctx_dim: int) -> None:
        super().__init__(ctx, config)
        spec = self.spec
        self.ctx_dim = ctx_dim
        disc_in = spec.obs_dim + 1 + spec.action_dim + (ctx_dim if self.disc_uses_context else 0)
        with torch.random.fork_rng(devices=[]):  # seeded initialisation, no global side effect
            torch.manual_seed(ctx.seed)
            self.learner = PolicyGradientLearner(spec, config.generator, ctx_dim, ctx.seed)
            self.disc = mlp(disc_in, config.disc_hidden, 1)
            self.build_extra()
        self.disc_opt = torch.optim.Adam(self.disc.parameters(), lr=config.disc_lr)
        self.rng = torch.Generator().manual_seed(ctx.seed + 104729)
        self.iteration = 0

    # -- hooks ------------------------------------------------------------------------------
    def build_extra(self) -> None:
        """Build further networks (under the seeded RNG), e.g. InfoGAIL's posterior."""

    def expert_context(self, expert: Trajectories) -> torch.Tensor:
        """The context c paired with expert steps (default: the task one-hot)."""
        return self.context(expert.task)

    def logit(self, f: torch.Tensor, steps: Steps, log_pi: torch.Tensor) -> torch.Tensor:
        """The discriminator's logit, D = sigmoid(logit)."""
        raise NotImplementedError

    def pseudo_reward(self, f: torch.Tensor, steps: Steps, log_pi: torch.Tensor,
                      beta: float) -> torch.Tensor:
        """The generator's reward for each generated step."""
        raise NotImplementedError

    def disc_log_pi(self, steps: Steps) -> torch.Tensor:
        """log pi used inside the discriminator (AIRL form); default log pi(a|s,c)."""
        return self.learner.log_prob(steps.obs, steps.context, steps.actions, steps.absorbing)

    def disc_penalty(self, expert: Steps, generated: Steps) -> torch.Tensor | None:
        """A regulariser added to the discriminator's loss (e.g. a gradient penalty); none here."""
        return None

    def extra_update(self, generated: Steps) -> dict[str, float]:
        """Further per-iteration updates after the discriminator's (InfoGAIL's posterior)."""
        return {}

    # -- the shared iteration ---------------------------------------------------------------
    @property
    def beta(self) -> float:
        cfg = self.config
        start = getattr(cfg, "beta", 0.0)
        return linear_schedule(start, getattr(cfg, "beta_end", None), self.iteration,
                               self.ctx.total_iterations)

    def disc_input(self, steps: Steps) -> torch.Tensor:
        """The discriminator network's input: features(s), action encoding[, c]."""
        parts = [state_features(steps.obs, steps.absorbing),
                 encode_actions(self.spec, steps.actions, steps.absorbing)]
        if self.disc_uses_context:
            parts.append(steps.context)
        return torch.cat(parts, -1)

    def f(self, steps: Steps) -> torch.Tensor:
        return self.disc(self.disc_input(steps)).squeeze(-1)

    def update(self, expert: Trajectories, generated: Trajectories) -> dict[str, float]:
        cfg = self.config
        beta = self.beta
        expert = expert.with_context(self.expert_context(expert))
        metrics: dict[str, float] = {}
        if self.iteration == 0:
            metrics |= self.learner.pretrain(expert)
        e, g = Steps.of(expert), Steps.of(generated)
        with torch.no_grad():
            dlogpi_e, dlogpi_g = self.disc_log_pi(e), self.disc_log_pi(g)

        # Discriminator: maximise E_E[log D] + E_G[log(1 - D)].
        for _ in range(cfg.disc_steps):
            ie, ig = self._sample(len(e)), self._sample(len(g))
            se, sg = e.take(ie), g.take(ig)
            loss = discriminator_loss(self.logit(self.f(se), se, dlogpi_e[ie]),
                                      self.logit(self.f(sg), sg, dlogpi_g[ig]))
            penalty = self.disc_penalty(se, sg)
            if penalty is not None:
                loss = loss + penalty
            self.disc_opt.zero_grad()
            loss.backward()
            self.disc_opt.step()
        metrics |= self.extra_update(g)

        # Generator reward from the updated discriminator w_{i+1}.
        with torch.no_grad():
            f_g = self.f(g)
            log_pi_g = self.learner.log_prob(g.obs, g.context, g.actions, g.absorbing)
            r_flat = self.pseudo_reward(f_g, g, log_pi_g, beta)
            logit_e = self.logit(self.f(e), e, dlogpi_e)
            logit_g = self.logit(f_g, g, dlogpi_g)
            rewards = torch.zeros_like(generated.reward)
            rewards[generated.valid] = r_flat
        metrics |= {
            "disc/loss": loss.item(),
            "disc/expert_d": torch.sigmoid(logit_e).mean().item(),
            "disc/generator_d": torch.sigmoid(logit_g).mean().item(),
            "disc/accuracy": 0.5 * ((logit_e > 0).float().mean() + (logit_g < 0).float().mean()).item(),
            "reward/mean": r_flat.mean().item(),
            "reward/f_mean": f_g.mean().item(),
            "beta": beta,
        }
        metrics |= self.learner.update(generated, rewards)
        self.iteration += 1
        return metrics

    def _sample(self, n: int) -> torch.Tensor | slice:
        k = self.config.disc_minibatch
        if k <= 0 or k >= n:
            return slice(None)
        return torch.randint(n, (k,), generator=self.rng)

    # -- contract ---------------------------------------------------------------------------
    def policy(self) -> Policy:
        return self.learner.policy

    @torch.no_grad()
    def reward(self, obs, actions, context, absorbing) -> torch.Tensor:
        """The learned reward network's output f (AIRL form: it recovers the advantage)."""
        return self.f(Steps(obs, actions, context, absorbing))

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

    Subclasses set ``Model``, an algorithm class, and ``Config`` (the model's config)."""

    Model: ClassVar[type[Algorithm]]

    def __init__(self, ctx: AlgorithmContext, config: Any) -> None:
        super().__init__(ctx, config)
        self.models = [
            self.Model(AlgorithmContext(single_task_spec(ctx.spec, t), ctx.seed * 1000 + t.index,
                                        ctx.total_iterations), config)
            for t in ctx.spec.tasks]
        self._policy = _RoutedPolicy(self.models)

    @staticmethod
    def _part(batch: Trajectories, task: int) -> Trajectories:
        sel = batch.select(batch.task == task)
        n = sel.n_episodes
        return dataclasses.replace(sel, task=torch.zeros(n, dtype=torch.int64),
                                   context=torch.ones(n, 1))

    def update(self, expert: Trajectories, generated: Trajectories) -> dict[str, float]:
        merged: dict[str, list[float]] = {}
        for t, model in zip(self.spec.tasks, self.models):
            m = model.update(self._part(expert, t.index), self._part(generated, t.index))
            for key, value in m.items():
                merged.setdefault(key, []).append(value)
                merged.setdefault(f"{key}/{t.name}", []).append(value)
        return {k: sum(v) / len(v) for k, v in merged.items()}

    def policy(self) -> Policy:
        return self._policy

    def reward(self, obs, actions, context, absorbing):
        return route(context, self.models, lambda m, i: m.reward(
            obs[i], actions[i], torch.ones(len(i), 1), absorbing[i]))

    def value(self, obs, context):
        return route(context, self.models, lambda m, i: m.value(obs[i], torch.ones(len(i), 1)))

    def state_dict(self) -> dict[str, Any]:
        return {"models": [m.state_dict() for m in self.models]}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for m, s in zip(self.models, state["models"]):
            m.load_state_dict(s)
