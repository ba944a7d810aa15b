"""Did it recover the reward? Exact measures of a learned reward on a suite's finite MDP.

Three questions, each answered without sampling on a :class:`mtirl.api.TabularMDP`:

1. **Does it rank transitions like the true reward?** The EPIC pseudometric (Gleave et al.
   2021) between the learned and the true reward of each task. Both are first canonicalised,
   which removes potential shaping: with D_S and D_A uniform over states and actions,

       m(s) = E_{a ~ D_A, s' ~ D_S}[R(s, a, s')],      mu = E_{s ~ D_S}[m(s)]
       C(R)(s, a, s') = R(s, a, s') + gamma m(s') - m(s) - gamma mu

   and then compared by Pearson correlation rho over a coverage distribution of transitions:

       D_EPIC = sqrt((1 - rho(C(R_learned), C(R_true))) / 2)          in [0, 1]

   0 means equal up to potential shaping and positive scaling; 1 means opposite. The Pearson
   distance, the same formula on the raw rewards, shows what the canonicalisation buys.
   Coverage: uniform over the transitions the task's MDP can make, (s, a, s'(s, a)) for every
   state and action. Uniform over every triple (s, a, s') would weigh transitions the grid
   cannot make: grid2's tasks share their step reward (-1 per step) and differ only in where
   the episode ends, so that measure could not tell one task's reward from the other's
   (``coverage="all"`` gives it, for comparison).
2. **Does it solve the task?** The optimal policy of the learned reward, found exactly by value
   iteration on the task's MDP (discount ``gamma``), scored by true success from every start.
3. **Does it transfer?** The same on a suite variant with dynamics the demonstrator never saw
   (:meth:`mtirl.api.Suite.transfer_variants`), beside the trained policy's own success there.

The learned reward is what :meth:`mtirl.api.Algorithm.reward` returns for each task (its context,
or for latent-code methods the code assigned to the task).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch

from mtirl.api import Algorithm, Suite, TabularMDP
from mtirl.evaluation import EvalSetup, task_context
from mtirl.sinks import Sink
from mtirl.state import LoopState
from mtirl.tabular_solvers import greedy, success_from_every_start, value_iteration

Coverage = Literal["transitions", "all"]


def canonicalize(reward: np.ndarray, gamma: float) -> np.ndarray:
    """C(R) [S, A, S] with uniform D_S and D_A (see the module docstring)."""
    reward = np.asarray(reward, dtype=np.float64)
    m = reward.mean(axis=(1, 2))
    mu = m.mean()
    return reward + gamma * m[None, None, :] - m[:, None, None] - gamma * mu


def _pearson(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> float:
    """Weighted Pearson correlation; 0 when either side is constant on the coverage (no
    linear relation can be seen)."""
    w = w / w.sum()
    da, db = a - (w * a).sum(), b - (w * b).sum()
    va, vb = (w * da * da).sum(), (w * db * db).sum()
    scale = max(abs(a).max(), abs(b).max(), 1.0)
    if va <= (1e-12 * scale) ** 2 or vb <= (1e-12 * scale) ** 2:
        return 0.0
    return float(np.clip((w * da * db).sum() / np.sqrt(va * vb), -1.0, 1.0))


def coverage_weights(table: TabularMDP, task: int, coverage: Coverage = "transitions") -> np.ndarray:
    """Weights [S, A, S] of the coverage distribution (unnormalised)."""
    s, a = table.n_states, table.n_actions
    if coverage == "all":
        return np.ones((s, a, s))
    w = np.zeros((s, a, s))
    idx_s, idx_a = np.meshgrid(np.arange(s), np.arange(a), indexing="ij")
    w[idx_s, idx_a, table.next_state[task]] = 1.0
    return w


def epic_distance(learned: np.ndarray, true: np.ndarray, gamma: float,
                  weights: np.ndarray) -> float:
    """D_EPIC between two rewards [S, A, S] over coverage `weights` [S, A, S]."""
    rho = _pearson(canonicalize(learned, gamma), canonicalize(true, gamma), weights)
    return float(np.sqrt(max(0.0, (1.0 - rho) / 2.0)))


def pearson_distance(learned: np.ndarray, true: np.ndarray, weights: np.ndarray) -> float:
    """sqrt((1 - rho) / 2) on the raw rewards, without canonicalisation."""
    rho = _pearson(np.asarray(learned, np.float64), np.asarray(true, np.float64), weights)
    return float(np.sqrt(max(0.0, (1.0 - rho) / 2.0)))


def true_reward(table: TabularMDP, task: int) -> np.ndarray:
    """The true reward of `task` as [S, A, S] (it depends on s and a only)."""
    r = np.asarray(table.reward[task], dtype=np.float64)
    return np.repeat(r[:, :, None], table.n_states, axis=2)


@torch.no_grad()
def learned_reward(algo: Algorithm, table: TabularMDP, task: int,
                   assignment: list[int] | None = None) -> np.ndarray:
    """The learned reward of `task` on every triple (s, a, s'), [S, A, S].

    Transitions are presented as training shows them in absorbing mode: nothing is done, and s'
    is the absorbing state after the step that ends the episode."""
    if not algo.spec.discrete:
        raise ValueError("tabular reward measures need a discrete action space")
    s, a = table.n_states, table.n_actions
    obs = torch.as_tensor(table.obs, dtype=torch.float32)
    absorbing = torch.as_tensor(table.absorbing)
    si, ai, ni = (t.reshape(-1) for t in torch.meshgrid(torch.arange(s), torch.arange(a),
                                                        torch.arange(s), indexing="ij"))
    n = len(si)
    context = task_context(algo, task, n, assignment)
    r = algo.reward(obs[si], ai, obs[ni], torch.zeros(n, dtype=torch.bool), context,
                    absorbing=absorbing[si], next_absorbing=absorbing[ni])
    return r.reshape(s, a, s).double().numpy()


def on_transitions(reward: np.ndarray, table: TabularMDP, task: int) -> np.ndarray:
    """A reward [S, A, S] read on the task's own transitions: [S, A]."""
    idx_s, idx_a = np.meshgrid(np.arange(table.n_states), np.arange(table.n_actions), indexing="ij")
    return reward[idx_s, idx_a, table.next_state[task]]


def value_iteration_success(reward: np.ndarray, table: TabularMDP, task: int, gamma: float,
                            horizon: int) -> float:
    """True success from every start of the greedy optimal policy of `reward` [S, A, S]."""
    q = value_iteration(on_transitions(reward, table, task), table.next_state[task], gamma)
    return success_from_every_start(table, task, greedy(q), horizon)


@torch.no_grad()
def policy_success(algo: Algorithm, table: TabularMDP, task: int, horizon: int,
                   assignment: list[int] | None = None) -> float:
    """True success from every start of the algorithm's greedy policy on this table."""
    real = np.flatnonzero(~table.absorbing)
    obs = torch.as_tensor(table.obs[real], dtype=torch.float32)
    acts = algo.policy().act(obs, task_context(algo, task, len(real), assignment),
                             deterministic=True)
    policy = np.zeros(table.n_states, dtype=np.int64)
    policy[real] = acts.numpy()
    return success_from_every_start(table, task, policy, horizon)


@dataclass(frozen=True)
class Reference:
    """What the measures compare a learned reward with, computed once per run: the suite's table,
    each task's true reward and coverage on it, and the transfer variants' tables."""

    table: TabularMDP
    task_names: tuple[str, ...]
    horizon: int
    truth: tuple[np.ndarray, ...]
    """Each task's true reward [S, A, S]."""
    weights: tuple[np.ndarray, ...]
    """Each task's coverage weights [S, A, S]."""
    variants: Mapping[str, TabularMDP]


def reference(suite: Suite, variants: Mapping[str, Suite] | None = None,
              table: TabularMDP | None = None) -> Reference | None:
    """The :class:`Reference` of `suite` (None without a table); `table` saves building it
    again where the caller has it."""
    table = table if table is not None else suite.tabular()
    if table is None:
        return None
    others = {name: v.tabular() for name, v in (variants or {}).items()}
    tasks = range(table.n_tasks)
    return Reference(table, tuple(t.name for t in suite.spec.tasks), suite.spec.horizon,
                     tuple(true_reward(table, k) for k in tasks),
                     tuple(coverage_weights(table, k) for k in tasks),
                     {name: other for name, other in others.items() if other is not None})


def measure(algo: Algorithm, ref: Reference, gamma: float,
            assignment: list[int] | None = None) -> dict[str, float]:
    """Every measure for every task: ``eval/<task>/reward_epic``, ``reward_pearson``,
    ``reward_vi_success`` and, per transfer variant V, ``reward_vi_success_V`` and
    ``policy_success_V``."""
    out: dict[str, float] = {}
    table, horizon = ref.table, ref.horizon
    for k, name in enumerate(ref.task_names):
        r = learned_reward(algo, table, k, assignment)
        out[f"eval/{name}/reward_epic"] = epic_distance(r, ref.truth[k], gamma, ref.weights[k])
        out[f"eval/{name}/reward_pearson"] = pearson_distance(r, ref.truth[k], ref.weights[k])
        out[f"eval/{name}/reward_vi_success"] = value_iteration_success(r, table, k, gamma,
                                                                        horizon)
        for variant, other in ref.variants.items():
            r_other = learned_reward(algo, other, k, assignment)
            out[f"eval/{name}/reward_vi_success_{variant}"] = value_iteration_success(
                r_other, other, k, gamma, horizon)
            out[f"eval/{name}/policy_success_{variant}"] = policy_success(
                algo, other, k, horizon, assignment)
    return out


def reward_report(algo: Algorithm, suite: Suite, gamma: float,
                  assignment: list[int] | None = None,
                  variants: Mapping[str, Suite] | None = None) -> dict[str, float]:
    """:func:`measure` against `suite` and its `variants` ({} without a table)."""
    ref = reference(suite, variants)
    return {} if ref is None else measure(algo, ref, gamma, assignment)


class RewardRecovery:
    """An evaluator: the reward measures every ``run.reward_every`` iterations and at the end
    (suites with a table, algorithms that learn a reward); discount ``gamma`` = 0.95, the
    S-GAIL paper's. Its metrics join the row and the run's final results."""

    def __init__(self, setup: EvalSetup, table: TabularMDP | None = None,
                 gamma: float = 0.95) -> None:
        self.setup = setup
        self.gamma = gamma
        ref = reference(setup.suite, setup.suite.transfer_variants(), table)
        if ref is None:
            raise ValueError(f"suite {setup.suite.spec.name!r} has no tabular MDP to measure on")
        self.reference = ref

    def on_iteration(self, state: LoopState, algo: Algorithm, sink: Sink) -> dict[str, float]:
        if not self.setup.due(self.setup.run.reward_every, state.iteration):
            return {}
        metrics = measure(algo, self.reference, self.gamma, state.assignment)
        state.final_eval = {**state.final_eval, **metrics}
        return metrics
