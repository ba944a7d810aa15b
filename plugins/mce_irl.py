"""Tabular multitask maximum-causal-entropy IRL (MCE-IRL): Ziebart, Bagnell and Dey 2010,
"Modeling purposeful adaptive behavior with the principle of maximum causal entropy" (and
Ziebart's 2010 thesis of the same name), one reward per task on the suite's exact MDP.

It plans with the suite's :class:`~mtirl.api.TabularMDP` (``setup.tabular``) instead of
rollouts, so its reward is exactly the maximum-causal-entropy fit of the demonstrations: a
reference that bounds what sampling reward learners can recover from the same demonstrations.
Suites without a table are refused at construction.

Reward (sign: higher is better; one-hot state features phi(s), so a task-conditioned reward
with features phi(s) x onehot(c)). States s = 0..S-1 are the table's, the absorbing state last,
and its reward is a parameter too:

    r_k(s) = theta_k[s]                                       theta [K, S], initialised to 0

or with ``features=state_action`` one-hot features phi(s, a) (the absorbing state A keeps one
feature for all its actions, since nothing is chosen there):

    r_k(s, a) = theta_k[s, a],  theta_k[A, a] = theta_k[A]   theta [K, S, A], initialised to 0

Everything below holds for either with r_k(s, a) in place of r_k(s) and the visitations of
(s, a) pairs, D_t(s) pi_t(a | s), in place of those of states (summed over a at A).

Soft value iteration under task k's dynamics s' = f_k(s, a), horizon H (the suite's), discount
gamma (``mtirl.tabular_solvers.soft_value_iteration``):

    Q_t(s, a) = r_k(s) + gamma V_{t+1}(f_k(s, a)),   V_t(s) = log sum_a exp Q_t(s, a),   V_H = 0
    pi_t(a | s) = exp(Q_t(s, a) - V_t(s))

Start distribution rho_k: the empirical one of task k's demonstrations (Ziebart's choice: the
likelihood conditions on the observed starts, so the visitations below can match exactly; the
table's uniform starts would leave a step-0 gap no reward can close). Discounted visitations,
expected and the demonstrations' (N_k episodes of task k, s_t^i their states, the absorbing
state included for the steps after the goal):

    D_0 = rho_k,   D_{t+1}(s') = sum_{s, a: f_k(s, a) = s'} D_t(s) pi_t(a | s)
    mu_k(s) = sum_{t<H} gamma^t D_t(s),      mu^_k(s) = 1/N_k sum_i sum_{t<H} gamma^t [s_t^i = s]

Objective per task (the dual of the discounted maximum-causal-entropy problem), its gradient by
the soft-Bellman envelope (dV_0(s_0) / dtheta = expected discounted visitation from s_0), and the
L2 penalty lambda (``l2``):

    L(theta_k) = theta_k . mu^_k - rho_k . V_0 - lambda/2 |theta_k|^2
    dL/dtheta_k = mu^_k - mu_k - lambda theta_k

For gamma = 1 the first two terms are the demonstrations' log-likelihood per episode,
1/N_k sum_i sum_t log pi_t(a_t^i | s_t^i), because with deterministic dynamics
log pi_t(a_t | s_t) = r(s_t) + V_{t+1}(s_{t+1}) - V_t(s_t) telescopes. For gamma < 1 (default
0.95, the generator's discount) it is the discounted generalisation, whose gradient is the
gamma^t-weighted visitation gap (as imitation's ``mce_irl`` computes it). L is concave, so
Adam (or plain gradient ascent) on -L reaches its maximum; without L2 the rewards of states the
demonstrations never visit fall without bound, slowly.

Metrics, at the parameters of an iteration's last step: ``mce/loss``, the negative
log-likelihood -log pi_t(a_t | s_t) per demonstration step taken outside the absorbing state;
``mce/dual``, -(theta_k . mu^_k - rho_k . V_0) without the penalty, averaged over tasks;
``mce/grad_norm``, |dL/dtheta|; ``mce/visitation_gap``, |mu^_k - mu_k|_1 / sum_t gamma^t (0 when
the visitations match, at most 2), averaged over tasks. With L2 the optimum has
mu^_k - mu_k = lambda theta_k, so the gap settles at a small floor (0.007 on grid2), not 0.

The policy is the time-0 soft policy pi_0 (H steps ahead at every step: a receding horizon,
because ``act`` is not told the time), greedy (argmax) when deterministic, sampled otherwise;
``value`` is the soft V_0. ``reward(s, a, s', c)`` is r_c(s), of the current state only.
Observations that are no state of the table (a puddle cell of a value-map lattice, a cell only a
changed layout has) get reward 0, the value of a state the demonstrations never informed, value
0 and action 0; the zero observation without an absorbing flag is the absorbing state.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from mtirl_plugins.settings import MCEIRLConfig

from mtirl.api import Algorithm, AlgorithmContext, Policy, TabularMDP, Trajectories
from mtirl.errors import BatchShapeError, ConfigError
from mtirl.optim import Adam
from mtirl.tabular_solvers import soft_value_iteration, state_visitation


class _StateLookup:
    """Observation rows -> state indices of a table; -1 for rows that are no state."""

    def __init__(self, table: TabularMDP) -> None:
        obs = np.asarray(table.obs, dtype=np.float32)
        self.absorbing = table.n_states - 1
        self.rows = {obs[-1].tobytes(): self.absorbing}  # the zero observation, unless a state
        self.rows |= {row.tobytes(): i for i, row in enumerate(obs[:-1])}

    def __call__(self, obs: torch.Tensor | np.ndarray,
                 absorbing: torch.Tensor | np.ndarray | None = None) -> np.ndarray:
        obs = np.ascontiguousarray(np.asarray(obs, dtype=np.float32))
        out = np.array([self.rows.get(row.tobytes(), -1) for row in obs], dtype=np.int64)
        if absorbing is not None:
            out[np.asarray(absorbing, dtype=bool)] = self.absorbing
        return out


class _SoftPolicy:
    """Acts with pi_0 of each task: argmax when deterministic, else a sample."""

    def __init__(self, lookup: _StateLookup, pi0: np.ndarray) -> None:
        self.lookup = lookup
        self.pi0 = torch.as_tensor(pi0, dtype=torch.float64)  # [K, S, A]

    def act(self, obs: torch.Tensor, context: torch.Tensor, *, deterministic: bool,
            generator: torch.Generator | None = None) -> torch.Tensor:
        state = torch.as_tensor(self.lookup(obs))
        known = state >= 0
        probs = self.pi0[context.argmax(-1), state.clamp(min=0)]
        actions = (probs.argmax(-1) if deterministic
                   else torch.multinomial(probs, 1, generator=generator).squeeze(-1))
        return torch.where(known, actions, torch.zeros_like(actions))


class MCEIRL(Algorithm):
    """Maximum-causal-entropy IRL of one state reward per task on the suite's exact MDP."""

    Config = MCEIRLConfig
    uses_rollouts = False
    requires_tabular = True
    learns_reward = True
    has_value = True

    def __init__(self, setup: AlgorithmContext, config: MCEIRLConfig | None = None) -> None:
        super().__init__(setup, config or MCEIRLConfig())
        if setup.tabular is None:
            raise ConfigError(f"mce-irl needs a suite with a tabular MDP (Suite.tabular); "
                              f"{setup.spec.name} has none")
        self.table = setup.tabular
        if self.table.n_tasks != self.spec.n_tasks:
            raise ConfigError(f"the tabular MDP has {self.table.n_tasks} tasks, the suite "
                              f"{self.spec.n_tasks}")
        self.lookup = _StateLookup(self.table)
        self.per_action = self.config.features == "state_action"
        shape = (self.table.n_tasks, self.table.n_states) + (
            (self.table.n_actions,) if self.per_action else ())
        self.theta = torch.nn.Parameter(torch.zeros(shape, dtype=torch.float64))
        opt = Adam if self.config.optimizer == "adam" else torch.optim.SGD
        self.opt = opt([self.theta], lr=self.config.lr)
        self._plan()

    # ---- ALGORITHM LOGIC ----------------------------------------------------------------------

    def _soft(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """pi [H, S, A] and V [H + 1, S] of soft value iteration on r_k(s) = theta_k[s]."""
        r = self.theta.detach()[k].numpy()
        reward = r if self.per_action else np.broadcast_to(
            r[:, None], (self.table.n_states, self.table.n_actions))
        return soft_value_iteration(reward, self.table.next_state[k], self.config.gamma,
                                    self.spec.horizon)

    def _plan(self) -> None:
        """pi_0 and V_0 of every task under the current theta, for acting and valuing."""
        solved = [self._soft(k) for k in range(self.table.n_tasks)]
        self._pi0 = np.stack([pi[0] for pi, _ in solved])
        self._v0 = np.stack([v[0] for _, v in solved])

    def _expert_states(self, expert: Trajectories) -> np.ndarray:
        """int [H, N]: the state of every step of every demonstration (absorbing included)."""
        H = self.spec.horizon
        if expert.horizon != H:
            raise BatchShapeError(f"demonstrations have horizon {expert.horizon}, the suite {H}")
        if not bool(expert.valid.all()):
            raise ConfigError("mce-irl needs demonstrations padded with the absorbing state "
                              "(run.terminal=absorbing): its visitations run to the horizon")
        n, d = expert.n_episodes, expert.obs.shape[-1]
        states = self.lookup(expert.obs[:H].reshape(H * n, d),
                             expert.absorbing[:H].reshape(H * n)).reshape(H, n)
        if (states < 0).any():
            t, i = np.argwhere(states < 0)[0]
            raise BatchShapeError(f"demonstration {i} at step {t} is in no state of the table")
        return states

    def update(self, expert: Trajectories, generated: Trajectories | None = None) -> dict[str, float]:
        cfg, H, S = self.config, self.spec.horizon, self.table.n_states
        states = self._expert_states(expert)
        task = expert.task.numpy()
        discount = cfg.gamma ** np.arange(H)
        acted = expert.acted.numpy()
        actions = expert.actions.numpy()
        tasks = [k for k in range(self.table.n_tasks) if (task == k).any()]
        shape = tuple(self.theta.shape)
        mu_hat, rho = np.zeros(shape), np.zeros((self.table.n_tasks, S))
        for k in tasks:
            s_k = states[:, task == k]  # [H, N_k]
            n_k = s_k.shape[1]
            weight = np.repeat(discount, n_k) / n_k
            if self.per_action:  # (s, a) counts; every action of A shares A's count
                a_k = np.where(s_k == S - 1, 0, actions[:, task == k])
                np.add.at(mu_hat[k], (s_k.ravel(), a_k.ravel()), weight)
                mu_hat[k, S - 1] = mu_hat[k, S - 1].sum() / self.table.n_actions
            else:
                np.add.at(mu_hat[k], s_k.ravel(), weight)
            np.add.at(rho[k], s_k[0], 1.0 / n_k)
        for step in range(cfg.steps_per_iteration):
            last = step == cfg.steps_per_iteration - 1
            grad = np.zeros(shape)
            nll, dual, gap = 0.0, 0.0, 0.0
            for k in tasks:
                pi, v = self._soft(k)
                visits = state_visitation(pi, self.table.next_state[k], rho[k])  # [H, S]
                if self.per_action:
                    mu = np.einsum("t,ts,tsa->sa", discount, visits, pi)
                    mu[S - 1] = mu[S - 1].sum() / self.table.n_actions
                else:
                    mu = (discount[:, None] * visits).sum(0)
                theta_k = self.theta.detach()[k].numpy()
                grad[k] = mu_hat[k] - mu - cfg.l2 * theta_k
                if last:  # the metrics, at the parameters of the last step
                    fit = (theta_k * mu_hat[k]).sum() if self.per_action else theta_k @ mu_hat[k]
                    dual -= fit - rho[k] @ v[0]
                    gap += np.abs(mu_hat[k] - mu).sum() / discount.sum()
                    t_idx, i_idx = np.nonzero(acted & (task == k)[None, :])
                    nll -= np.log(pi[t_idx, states[t_idx, i_idx], actions[t_idx, i_idx]]).sum()
            self.theta.grad = torch.as_tensor(-grad)  # ascend L = descend -L
            self.opt.step()
        self._plan()
        return {"mce/loss": float(nll) / max(int(acted.sum()), 1),
                "mce/dual": float(dual) / max(len(tasks), 1),
                "mce/grad_norm": float(np.linalg.norm(grad)),
                "mce/visitation_gap": float(gap) / max(len(tasks), 1)}

    # ---- the Algorithm interface --------------------------------------------------------------

    def policy(self) -> Policy:
        return _SoftPolicy(self.lookup, self._pi0)

    def _per_state(self, table: np.ndarray, obs: torch.Tensor, context: torch.Tensor,
                   absorbing: torch.Tensor | None) -> torch.Tensor:
        state = torch.as_tensor(self.lookup(obs, absorbing))
        values = torch.as_tensor(table)[context.argmax(-1), state.clamp(min=0)]
        return torch.where(state >= 0, values, torch.zeros_like(values)).to(torch.float32)

    def reward(self, obs, actions, next_obs, done, context, *, absorbing=None, next_absorbing=None):
        """r_c(s) = theta_c[s] [B] of the current state s, or r_c(s, a) = theta_c[s, a] with
        state-action features (0 for observations outside the table)."""
        theta = self.theta.detach().numpy()
        if not self.per_action:
            return self._per_state(theta, obs, context, absorbing)
        state = torch.as_tensor(self.lookup(obs, absorbing))
        values = torch.as_tensor(theta)[context.argmax(-1), state.clamp(min=0),
                                        torch.as_tensor(actions).long()]
        return torch.where(state >= 0, values, torch.zeros_like(values)).to(torch.float32)

    def value(self, obs: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        """The soft V_0(s) of the context's task [B] (0 for observations outside the table)."""
        return self._per_state(self._v0, obs, context, None)

    def rewards(self) -> np.ndarray:
        """float64 [K, S] (or [K, S, A] with state-action features): the learned reward of every
        state of the table."""
        return self.theta.detach().numpy().copy()

    def state_dict(self) -> dict[str, Any]:
        return {"theta": self.theta.detach().clone(), "opt": self.opt.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        with torch.no_grad():
            self.theta.copy_(state["theta"])
        self.opt.load_state_dict(state["opt"])
        self._plan()
