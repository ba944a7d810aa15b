"""The shared policy-gradient learner: a conditioned policy, a value function V_phi(s, c), GAE,
and a TRPO (default) or PPO step. Algorithms hand it trajectories and their own rewards."""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from mtirl.api import Steps, SuiteSpec, Trajectories
from mtirl.generator.gae import gae
from mtirl.generator.policies import make_policy
from mtirl.generator.ppo import ppo_update
from mtirl.generator.trpo import trpo_step
from mtirl.nets import UniqueRowsMLP, forward_from, mlp, state_features, unique_row_groups
from mtirl.optim import Adam
from mtirl.settings import GeneratorConfig

WARM_BC_STEPS = 1000
"""Behaviour-cloning steps of ``init = bc`` when ``bc_init_steps`` is left at 0."""


class ValueFunction(nn.Module):
    """V_phi(s, c): concat(features(s), c) -> hidden -> 1. (The authors' s -> 128 plus c -> 128,
    added, is the same first layer written as two.)"""

    def __init__(self, obs_dim: int, context_dim: int, hidden: tuple[int, ...], *,
                 unique_rows: bool = False) -> None:
        super().__init__()
        self.net = mlp(obs_dim + 1 + context_dim, hidden, 1, unique_rows=unique_rows)

    def inputs(self, obs: torch.Tensor, absorbing: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        """The network's input rows: concat(features(s), c)."""
        return torch.cat([state_features(obs, absorbing), context], -1)

    def forward(self, obs: torch.Tensor, absorbing: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        return forward_from(self.net, self.inputs, obs, absorbing, context).squeeze(-1)


class PolicyGradientLearner:
    """Owns pi_theta(a|s,c) and V_phi(s,c); :meth:`update` takes one batch and its rewards."""

    def __init__(self, spec: SuiteSpec, config: GeneratorConfig, context_dim: int, seed: int) -> None:
        self.spec = spec
        self.config = config
        self.policy = make_policy(spec, context_dim, config.hidden)
        self.value = ValueFunction(spec.obs_dim, context_dim, config.value_hidden,
                                   unique_rows=spec.finite_states)
        self.value_opt = Adam(self.value.parameters(), lr=config.value_lr)
        self.policy_opt = (Adam(self.policy.parameters(), lr=config.ppo_lr)
                           if config.learner == "ppo" else None)
        self.rng = torch.Generator().manual_seed(seed + 7919)

    def values(self, batch: Trajectories) -> torch.Tensor:
        """V(s_t, c) for every step: [T+1, N]."""
        ctx = batch.context.unsqueeze(0).expand(batch.obs.shape[0], -1, -1)
        return self.value(batch.obs, batch.absorbing, ctx)

    def update(self, batch: Trajectories, rewards: torch.Tensor, *,
               valid_steps: Steps | None = None) -> dict[str, float]:
        """Advantages from the current V_phi (A = R + gamma V(s') - V(s), GAE-lambda), then a
        value regression and one policy step. `rewards` is [T, N]; `valid_steps`, if given, is
        ``batch.flat()`` already made."""
        cfg = self.config
        with torch.no_grad():
            values = self.values(batch)
        adv, returns = gae(rewards, values, batch.done, batch.valid, cfg.gamma, cfg.gae_lambda)
        metrics = self._update_value(batch, returns if cfg.value_target == "return" else rewards,
                                     valid_steps)

        acted = batch.acted
        steps = batch.flat(acted)
        obs, ctx, actions = steps.obs, steps.context, steps.actions
        a = adv[acted]
        if cfg.normalize_advantages and a.numel() > 1:
            a = (a - a.mean()) / (a.std() + 1e-8)
        if cfg.learner == "trpo":
            metrics |= trpo_step(self.policy, obs, ctx, actions, a, max_kl=cfg.max_kl,
                                 damping=cfg.cg_damping, cg_iters=cfg.cg_iters,
                                 backtrack_steps=cfg.backtrack_steps,
                                 fvp_samples=cfg.fvp_samples, generator=self.rng, fvp=cfg.fvp)
        else:
            assert self.policy_opt is not None
            metrics |= ppo_update(self.policy, self.policy_opt, obs, ctx, actions, a,
                                  clip=cfg.ppo_clip, epochs=cfg.ppo_epochs,
                                  minibatch=cfg.ppo_minibatch, entropy_coef=cfg.ppo_entropy,
                                  generator=self.rng)
        entropy = metrics.pop("gen/entropy", None)  # TRPO's line search may have read it
        if entropy is None:
            with torch.no_grad():
                entropy = self.policy.distribution(obs, ctx).entropy().mean().item()
        metrics["gen/entropy"] = entropy
        metrics["gen/advantage_std"] = adv[acted].std().item() if acted.sum() > 1 else 0.0
        return metrics

    @property
    def bc_steps(self) -> int:
        """Behaviour-cloning steps of the start: ``bc_init_steps``, or under ``init = bc`` its
        default of WARM_BC_STEPS when that is 0."""
        steps = self.config.bc_init_steps
        if self.config.init == "bc" and steps == 0:
            return WARM_BC_STEPS
        return steps

    def pretrain(self, expert: Trajectories) -> dict[str, float]:
        """Behaviour cloning: maximise E_expert[log pi(a|s,c)] for :attr:`bc_steps` full-batch
        Adam steps (expert.context must hold the contexts to clone under)."""
        steps = self.bc_steps
        if steps == 0:
            return {}
        demo = expert.flat(expert.acted)
        opt = Adam(self.policy.parameters(), lr=self.config.bc_init_lr)
        for _ in range(steps):
            loss = -self.policy.log_prob(demo.obs, demo.context, demo.actions).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
        return {"gen/bc_init_loss": loss.item()}

    def fit_value(self, parts: list[tuple[Trajectories, torch.Tensor]], steps: int) -> dict[str, float]:
        """Regress V_phi on discounted returns of several batches at once (the warm start's
        fit): for each (batch [T, N], rewards [T, N]) the Monte-Carlo return
        G_t = sum_k gamma^k r_{t+k} of every valid step (lambda = 1, nothing bootstrapped), then
        `steps` Adam steps on (V(s_t, c) - G_t)^2 over minibatches of all of them (passes over
        the data in a fresh order each)."""
        cfg = self.config
        obs, absorbing, ctx, ys = [], [], [], []
        for batch, rewards in parts:
            zeros = torch.zeros(batch.horizon + 1, batch.n_episodes)
            _, returns = gae(rewards, zeros, batch.done, batch.valid, cfg.gamma, 1.0)
            flat = batch.flat()
            obs.append(flat.obs)
            absorbing.append(flat.absorbing)
            ctx.append(flat.context)
            ys.append(returns[batch.valid])
        o, ab, c, y = torch.cat(obs), torch.cat(absorbing), torch.cat(ctx), torch.cat(ys)
        n = y.shape[0]
        mb = n if cfg.value_minibatch <= 0 else min(cfg.value_minibatch, n)
        done = 0
        while done < steps:
            perm = torch.randperm(n, generator=self.rng)
            for start in range(0, n, mb):
                if done == steps:
                    break
                idx = perm[start:start + mb]
                loss = ((self.value(o[idx], ab[idx], c[idx]) - y[idx]) ** 2).mean()
                self.value_opt.zero_grad()
                loss.backward()
                self.value_opt.step()
                done += 1
        with torch.no_grad():
            final = ((self.value(o, ab, c) - y) ** 2).mean().item()
        return {"init/value_loss": final, "init/return_mean": y.mean().item()}

    def _update_value(self, batch: Trajectories, targets: torch.Tensor,
                      valid_steps: Steps | None = None) -> dict[str, float]:
        cfg = self.config
        valid = batch.valid
        steps = batch.flat(valid) if valid_steps is None else valid_steps
        obs, absorbing, ctx = steps.obs, steps.absorbing, steps.context
        y = targets[valid]
        n = y.shape[0]
        mb = n if cfg.value_minibatch <= 0 else min(cfg.value_minibatch, n)
        total = 0.0
        steps = 0
        net = self.value.net
        # the network's input rows built once (each row is made from its step alone, so a
        # minibatch's rows of it are the rows its own build would give, to the bit); on
        # finite-state suites the batch's distinct inputs found once, each minibatch's values
        # read from the network on those (the same loss and gradient, see UniqueRowsMLP)
        x = self.value.inputs(obs, absorbing, ctx)
        groups = unique_row_groups(x) if isinstance(net, UniqueRowsMLP) else None
        if groups is not None:
            first, inverse = groups
            distinct = x.index_select(0, first)
        for _ in range(cfg.value_epochs):
            perm = torch.randperm(n, generator=self.rng)
            for start in range(0, n, mb):
                idx = perm[start:start + mb]
                if groups is None:
                    pred = net(x[idx]).squeeze(-1)
                else:
                    pred = net.plain(distinct).squeeze(-1).index_select(0, inverse[idx])
                loss = ((pred - y[idx]) ** 2).mean()
                self.value_opt.zero_grad()
                loss.backward()
                self.value_opt.step()
                total += loss.item()
                steps += 1
        return {"gen/value_loss": total / max(steps, 1)}

    def log_prob(self, obs: torch.Tensor, context: torch.Tensor, actions: torch.Tensor,
                 absorbing: torch.Tensor) -> torch.Tensor:
        """log pi(a|s,c); in the absorbing state (no choice is made there) 0, or with
        ``absorbing_log_pi = entropy`` -H(pi(.|s,c)), the expected log pi."""
        dist = self.policy.distribution(obs, context)
        logp = dist.log_prob(actions)
        fill = -dist.entropy() if self.config.absorbing_log_pi == "entropy" else torch.zeros_like(logp)
        return torch.where(absorbing, fill, logp)

    def state_dict(self) -> dict[str, Any]:
        state = {"policy": self.policy.state_dict(), "value": self.value.state_dict(),
                 "value_opt": self.value_opt.state_dict(), "rng": self.rng.get_state()}
        if self.policy_opt is not None:
            state["policy_opt"] = self.policy_opt.state_dict()
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.policy.load_state_dict(state["policy"])
        self.value.load_state_dict(state["value"])
        self.value_opt.load_state_dict(state["value_opt"])
        self.rng.set_state(state["rng"])
        if self.policy_opt is not None:
            self.policy_opt.load_state_dict(state["policy_opt"])
