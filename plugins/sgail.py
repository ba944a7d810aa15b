"""S-GAIL: Situated Generative Adversarial Imitation Learning (the seed paper of mtirl).

Multitask imitation with a task variable c (one-hot, known for every demonstration):

    D_w(s,a,c) = exp f_w(s,a,c) / (exp f_w(s,a,c) + pi_theta(a|s,c))          (AIRL form)
    max_w  E_{c, pi_E}[log D_w] + E_{c, pi_theta}[log(1 - D_w)]                 (BCE, Adam)
    R      = log D - log(1 - D) + beta log pi = f_w - (1 - beta) log pi_theta  (generator reward)
    min_phi E[(R_target - V_phi(s,c))^2],   A = R + gamma V_phi(s',c) - V_phi(s,c)  (GAE)
    theta  <- TRPO step on A;               beta <- beta + delta_beta          (ERC schedule)

Sign conventions: f is a reward (higher = more expert-like); log pi <= 0 for discrete actions, so
-(1 - beta) log pi is an entropy bonus that beta = 1 removes. beta = 0 is AIRL's pseudo-reward.

Choices where the paper is silent or disagrees with the authors' code (each a config field):
the discriminator's Adam rate is the paper's 1e-3 (the code used 1e-4); V_phi regresses on the
lambda-return (the algorithm box writes R); terminals default to an absorbing state, see
:class:`mtirl.api.Trajectories`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from torch import nn

from mtirl.adversarial import airl_logit, airl_reward, discriminator_loss, linear_schedule
from mtirl.api import Algorithm, AlgorithmContext, Trajectories
from mtirl.config import param
from mtirl.generator import GeneratorConfig, PolicyGradientLearner
from mtirl.nets import encode_actions, mlp, state_features


@dataclass(frozen=True)
class SGAILConfig:
    """Settings of S-GAIL."""

    beta: float = param(0.9, "entropy-regularisation coefficient beta at the first iteration",
                        ge=0.0, le=1.0)
    beta_end: float | None = param(
        None, "beta at the last iteration, reached linearly (none = constant beta)", ge=0.0, le=1.0)
    disc_lr: float = param(1e-3, "discriminator Adam learning rate alpha_w (paper: 1e-3)", gt=0.0)
    disc_steps: int = param(5, "discriminator Adam steps per iteration (the authors' code: 1, "
                            "over 100x more iterations)", ge=1)
    disc_minibatch: int = param(0, "samples per discriminator step from each side (0 = all)", ge=0)
    disc_hidden: tuple[int, ...] = param((128, 128), "hidden widths of f_w(s,a,c)")
    generator: GeneratorConfig = param(factory=GeneratorConfig, doc="the policy-gradient learner")


class RewardNet(nn.Module):
    """f_w(s, a, c): concat(features(s), action encoding, c) -> hidden -> 1, leaky ReLU."""

    def __init__(self, in_dim: int, hidden: tuple[int, ...]) -> None:
        super().__init__()
        self.net = mlp(in_dim, hidden, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x).squeeze(-1)


def flat_steps(batch: Trajectories) -> tuple[torch.Tensor, ...]:
    """The valid steps of a batch as flat tensors: obs, actions, context, absorbing."""
    T = batch.horizon
    v = batch.valid
    ctx = batch.context.unsqueeze(0).expand(T, -1, -1)
    return batch.obs[:T][v], batch.actions[v], ctx[v], batch.absorbing[:T][v]


class SGAIL(Algorithm):
    """S-GAIL: task-conditioned AIRL discriminator with the entropy-regularisation coefficient."""

    Config = SGAILConfig

    def __init__(self, ctx: AlgorithmContext, config: SGAILConfig | None = None) -> None:
        super().__init__(ctx, config or SGAILConfig())
        cfg = self.config
        spec = self.spec
        self.ctx_dim = spec.n_tasks
        with torch.random.fork_rng(devices=[]):  # seeded initialisation, no global side effect
            torch.manual_seed(ctx.seed)
            self.learner = PolicyGradientLearner(spec, cfg.generator, self.ctx_dim, ctx.seed)
            self.f = RewardNet(spec.obs_dim + 1 + spec.action_dim + self.ctx_dim, cfg.disc_hidden)
        self.disc_opt = torch.optim.Adam(self.f.parameters(), lr=cfg.disc_lr)
        self.rng = torch.Generator().manual_seed(ctx.seed + 104729)
        self.iteration = 0

    @property
    def beta(self) -> float:
        cfg = self.config
        return linear_schedule(cfg.beta, cfg.beta_end, self.iteration, self.ctx.total_iterations)

    def _f(self, obs, actions, context, absorbing) -> torch.Tensor:
        x = torch.cat([state_features(obs, absorbing),
                       encode_actions(self.spec, actions, absorbing), context], -1)
        return self.f(x)

    def _log_pi(self, obs, actions, context, absorbing) -> torch.Tensor:
        return self.learner.log_prob(obs, context, actions, absorbing)

    def update(self, expert: Trajectories, generated: Trajectories) -> dict[str, float]:
        cfg = self.config
        beta = self.beta
        expert = expert.with_context(self.context(expert.task))
        metrics: dict[str, float] = {}
        if self.iteration == 0:
            metrics |= self.learner.pretrain(expert)
        e = flat_steps(expert)
        g = flat_steps(generated)
        with torch.no_grad():
            logpi_e = self._log_pi(*e)
            logpi_g = self._log_pi(*g)

        # Discriminator: maximise E_E[log D] + E_G[log(1 - D)], D = sigmoid(f - log pi).
        for _ in range(cfg.disc_steps):
            ie = self._sample(len(logpi_e))
            ig = self._sample(len(logpi_g))
            logit_e = airl_logit(self._f(*(x[ie] for x in e)), logpi_e[ie])
            logit_g = airl_logit(self._f(*(x[ig] for x in g)), logpi_g[ig])
            loss = discriminator_loss(logit_e, logit_g)
            self.disc_opt.zero_grad()
            loss.backward()
            self.disc_opt.step()

        # Generator reward with the updated w_{i+1}: R = f - (1 - beta) log pi.
        with torch.no_grad():
            f_g = self._f(*g)
            r_flat = airl_reward(f_g, logpi_g, beta)
            logit_e = airl_logit(self._f(*e), logpi_e)
            logit_g = f_g - logpi_g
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

    def policy(self):
        return self.learner.policy

    @torch.no_grad()
    def reward(self, obs, actions, context, absorbing) -> torch.Tensor:
        """The learned reward f_w(s,a,c), which at the optimum recovers the advantage A*(s,a,c)."""
        return self._f(obs, actions, context, absorbing)

    @torch.no_grad()
    def value(self, obs, context) -> torch.Tensor:
        return self.learner.value(obs, torch.zeros(obs.shape[0], dtype=torch.bool), context)

    def state_dict(self) -> dict[str, Any]:
        return {"learner": self.learner.state_dict(), "f": self.f.state_dict(),
                "disc_opt": self.disc_opt.state_dict(), "rng": self.rng.get_state(),
                "iteration": self.iteration}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.learner.load_state_dict(state["learner"])
        self.f.load_state_dict(state["f"])
        self.disc_opt.load_state_dict(state["disc_opt"])
        self.rng.set_state(state["rng"])
        self.iteration = int(state["iteration"])
