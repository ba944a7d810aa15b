"""Did it recover the reward? Exact measures of a learned reward on a suite's finite MDP, each
read against controls computed by the same code.

Every measure is taken on a :class:`mtirl.api.TabularMDP`, without sampling, and by default on
its **shared dynamics** (:meth:`~mtirl.api.TabularMDP.shared_next_state`): one MDP for all
tasks in which every task's goal ends the episode and only the task's own goal counts as
success. On each task's own dynamics (only its own goal ends the episode) a reward that merely
says "end the episode" looks like the task's; on the shared one it has to pick its goal.

1. **Does it rank transitions like the true reward?**

   - EPIC (Gleave et al. 2021). Canonicalise with D_S and D_A uniform over states and actions,
     which removes potential shaping:

         m(s) = E_{a ~ D_A, s' ~ D_S}[R(s, a, s')],      mu = E_{s ~ D_S}[m(s)]
         C_EPIC(R)(s, a, s') = R(s, a, s') + gamma m(s') - m(s) - gamma mu

   - DARD (Wulfe et al. 2022, "Dynamics-Aware Comparison of Learned Reward Functions", eq. 5).
     Canonicalise with the transition model T instead of uniform successors, so the reward is
     read only on transitions the dynamics make (or one step removed from them):

         C_DARD(R)(s, a, s') = R(s, a, s')
             + E[gamma R(s', A, S'') - R(s, A, S') - gamma R(S', A, S'')],
         A ~ D_A (uniform),  S' ~ T(s, A),  S'' ~ T(s', A)

     Both are invariant to potential shaping R + gamma phi(s') - phi(s) and to positive scaling.
   - Distance, for either: D = sqrt((1 - rho(C(R_learned), C(R_true))) / 2), in [0, 1], with rho
     the Pearson correlation over a coverage distribution of transitions (0: equal up to
     shaping and scale; 0.707: uncorrelated, as a constant reward; 1: opposite). The Pearson
     distance, the same formula on the raw rewards, shows what canonicalisation buys.
   - Coverage (``COVERAGES``): ``reachable`` (default), uniform over the transitions
     (s, a, T(s, a)) from the states an episode of the task can be in (reachable from its
     starts; the absorbing state excluded); ``feasible``, the same from every state, the
     absorbing self-loops and the moves out of cells no episode reaches included; ``all``,
     every triple (s, a, s'), possible or not (EPIC only: DARD's point is the dynamics). The
     default counts what an episode can meet, and nothing the environment never pays.

2. **Does it solve the task?** The greedy optimal policy of the learned reward, found exactly by
   value iteration (discount ``gamma``), scored by true success from every start. What the
   absorbing state is worth (``ABSORBING``): ``loop`` (default), r(A)/(1 - gamma), its own
   reward for ever, as in training's absorbing mode; or ``zero``, nothing, as in the suite's own
   environment, whose episode ends there. A learned reward is fixed only up to an added
   constant (an adversarial reward's level, MCE-IRL's likelihood, none of them pins it): adding
   c to every step adds c / (1 - gamma) to every value under ``loop`` and changes no choice,
   while under ``zero`` the constant alone decides whether ending the episode pays (a reward
   below 0 everywhere heads for the nearest goal, above 0 for none). What made ``loop``
   flattering on each task's own dynamics, an absorbing state worth more than the steps before
   it ("end the episode"), buys nothing on the shared dynamics, where either goal ends it.

3. **Does it transfer?** The same on suite variants with dynamics the demonstrator never saw
   (:meth:`mtirl.api.Suite.transfer_variants`), beside the trained policy's own success there
   (on the task's own dynamics, as the environment runs it).

Controls (:func:`controls`), computed by the same functions and logged beside every method: a
constant reward (-1 and +1 on every step), a uniform random reward (seeded), the task's own
true reward, the other tasks' true rewards (the mean of their scores); and from the method
itself, its reward read under the wrong context (another task's; the mean over the others) and
task-blind (its rewards averaged over every task's context). A method's number is read only
against these.

Metric keys, per task (``eval/<task>/<key>``): ``reward_epic``, ``reward_dard``,
``reward_vi_success`` (the primary measures: shared dynamics, reachable coverage, absorbing
state worth r(A) / (1 - gamma)), ``reward_pearson``; other conventions
``reward_epic__feasible``, ``reward_epic__all``, ``reward_dard__feasible``,
``reward_vi_success__zero``, ``reward_vi_success__pertask``, ``reward_vi_success__pertask_zero``
(each task's own dynamics);
the method's controls ``<primary>__wrong_context`` and ``<primary>__task_blind``; the fixed
controls ``<primary>__ctl_<name>``; transfer ``reward_vi_success_<variant>`` and
``policy_success_<variant>``.

The learned reward is what :meth:`mtirl.api.Algorithm.reward` returns for each task (its context,
or for latent-code methods the code assigned to the task).
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch

from mtirl.api import Algorithm, Suite, TabularMDP
from mtirl.eval_setup import EvalSetup, task_context
from mtirl.sinks import Sink
from mtirl.state import LoopState
from mtirl.tabular_solvers import greedy, success_from_every_start, value_iteration

Coverage = Literal["reachable", "feasible", "all"]
Absorbing = Literal["loop", "zero"]
COVERAGES: tuple[Coverage, ...] = ("reachable", "feasible", "all")
ABSORBING: tuple[Absorbing, ...] = ("loop", "zero")
PRIMARY = ("reward_epic", "reward_dard", "reward_vi_success")
"""The primary measures: shared dynamics, reachable coverage, absorbing state worth
r(A) / (1 - gamma)."""
CONTROLS = ("constant", "constant_pos", "random", "true", "other_task")
"""The fixed controls: -1 and +1 on every step, a uniform random reward, the task's own true
reward, the other tasks' true rewards."""
METHOD_CONTROLS = ("wrong_context", "task_blind")
"""The method's own reward read under another task's context, and averaged over contexts."""


def canonicalize(reward: np.ndarray, gamma: float) -> np.ndarray:
    """C_EPIC(R) [S, A, S] with uniform D_S and D_A (see the module docstring)."""
    reward = np.asarray(reward, dtype=np.float64)
    m = reward.mean(axis=(1, 2))
    mu = m.mean()
    return reward + gamma * m[None, None, :] - m[:, None, None] - gamma * mu


def dard_canonicalize(reward: np.ndarray, next_state: np.ndarray, gamma: float) -> np.ndarray:
    """C_DARD(R) [S, A, S] under deterministic dynamics `next_state` [S, A] and uniform D_A:

        C(s, a, s') = R(s, a, s') + gamma mean_A R(s', A, T(s', A)) - mean_A R(s, A, T(s, A))
                      - gamma mean_A R(T(s, A), A, T(s', A))
    """
    reward = np.asarray(reward, dtype=np.float64)
    nxt = np.asarray(next_state)
    n_states, n_actions = nxt.shape
    states = np.arange(n_states)
    on_model = reward[states[:, None], np.arange(n_actions)[None, :], nxt].mean(1)  # [S]
    between = np.zeros((n_states, n_states))  # mean_A R(T(s, A), A, T(s', A)) [s, s']
    for a in range(n_actions):
        between += reward[nxt[:, a][:, None], a, nxt[:, a][None, :]]
    between /= n_actions
    return (reward + gamma * on_model[None, None, :] - on_model[:, None, None]
            - gamma * between[:, None, :])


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


def _distance(rho: float) -> float:
    return float(np.sqrt(max(0.0, (1.0 - rho) / 2.0)))


def reachable_states(next_state: np.ndarray, start: np.ndarray) -> np.ndarray:
    """bool [S]: the states reachable from the start distribution [S] (start > 0 included)
    under deterministic dynamics `next_state` [S, A]."""
    seen = np.asarray(start) > 0
    frontier = seen.copy()
    while frontier.any():
        new = np.zeros_like(seen)
        new[np.asarray(next_state)[frontier].ravel()] = True
        frontier = new & ~seen
        seen |= new
    return seen


def coverage_weights(table: TabularMDP, task: int, coverage: Coverage = "reachable",
                     next_state: np.ndarray | None = None) -> np.ndarray:
    """Weights [S, A, S] of the coverage distribution (unnormalised) under `next_state` [S, A]
    (default: the task's own dynamics)."""
    s, a = table.n_states, table.n_actions
    if coverage == "all":
        return np.ones((s, a, s))
    nxt = table.next_state[task] if next_state is None else np.asarray(next_state)
    w = np.zeros((s, a, s))
    idx_s, idx_a = np.meshgrid(np.arange(s), np.arange(a), indexing="ij")
    w[idx_s, idx_a, nxt] = 1.0
    if coverage == "reachable":
        keep = reachable_states(nxt, table.start[task]) & ~np.asarray(table.absorbing)
        w[~keep] = 0.0
    elif coverage != "feasible":
        raise ValueError(f"unknown coverage {coverage!r}; expected one of {COVERAGES}")
    return w


def epic_distance(learned: np.ndarray, true: np.ndarray, gamma: float,
                  weights: np.ndarray) -> float:
    """D_EPIC between two rewards [S, A, S] over coverage `weights` [S, A, S]."""
    return _distance(_pearson(canonicalize(learned, gamma), canonicalize(true, gamma), weights))


def dard_distance(learned: np.ndarray, true: np.ndarray, next_state: np.ndarray, gamma: float,
                  weights: np.ndarray) -> float:
    """D_DARD between two rewards [S, A, S] under dynamics `next_state` [S, A], over coverage
    `weights` [S, A, S]."""
    return _distance(_pearson(dard_canonicalize(learned, next_state, gamma),
                              dard_canonicalize(true, next_state, gamma), weights))


def pearson_distance(learned: np.ndarray, true: np.ndarray, weights: np.ndarray) -> float:
    """sqrt((1 - rho) / 2) on the raw rewards, without canonicalisation."""
    rho = _pearson(np.asarray(learned, np.float64), np.asarray(true, np.float64), weights)
    return _distance(rho)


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


def on_transitions(reward: np.ndarray, table: TabularMDP, task: int,
                   next_state: np.ndarray | None = None) -> np.ndarray:
    """A reward [S, A, S] read on the transitions of `next_state` [S, A] (default: the task's
    own): [S, A]."""
    nxt = table.next_state[task] if next_state is None else np.asarray(next_state)
    idx_s, idx_a = np.meshgrid(np.arange(table.n_states), np.arange(table.n_actions), indexing="ij")
    return reward[idx_s, idx_a, nxt]


def value_iteration_success(reward: np.ndarray, table: TabularMDP, task: int, gamma: float,
                            horizon: int, *, absorbing: Absorbing = "loop",
                            next_state: np.ndarray | None = None) -> float:
    """True success from every start of the greedy optimal policy of `reward` [S, A, S] under
    `next_state` [S, A] (default: the task's own dynamics), the absorbing state worth its own
    reward for ever (``loop``) or 0 (``zero``)."""
    nxt = table.next_state[task] if next_state is None else np.asarray(next_state)
    r = on_transitions(reward, table, task, nxt)
    if absorbing == "zero":
        r = np.where(np.asarray(table.absorbing)[:, None], 0.0, r)
    elif absorbing != "loop":
        raise ValueError(f"unknown absorbing convention {absorbing!r}; expected one of {ABSORBING}")
    q = value_iteration(r, nxt, gamma)
    return success_from_every_start(table, task, greedy(q), horizon, nxt)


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
    its shared dynamics, each task's true reward and coverages, the transfer variants' tables,
    and the fixed controls' scores."""

    table: TabularMDP
    task_names: tuple[str, ...]
    horizon: int
    gamma: float
    shared: tuple[np.ndarray, ...]
    """Each task's dynamics for the measures, [S, A]: the shared dynamics
    (:meth:`mtirl.api.TabularMDP.shared_next_state`) for every task, or where the tasks'
    dynamics differ beyond where episodes end, each task's own (with a warning)."""
    truth: tuple[np.ndarray, ...]
    """Each task's true reward [S, A, S]."""
    weights: tuple[dict[str, np.ndarray], ...]
    """Each task's coverage weights [S, A, S] on the shared dynamics, by coverage name."""
    variants: Mapping[str, TabularMDP]
    controls: dict[str, float]
    variant_dynamics: dict[str, tuple[np.ndarray, ...]]
    """Each transfer variant's dynamics for the measures, per task (as :attr:`shared`)."""
    """``eval/<task>/<primary>__ctl_<control>`` of every fixed control."""


def _dynamics(table: TabularMDP) -> tuple[np.ndarray, ...]:
    """The dynamics of each task for the measures (see :attr:`Reference.shared`)."""
    shared = table.shared_next_state()
    if shared is None:
        warnings.warn("the tasks' dynamics differ beyond where episodes end, so there is no "
                      "shared MDP: the reward measures use each task's own dynamics, on which a "
                      "reward that only ends the episode can score as the task's", stacklevel=3)
        return tuple(np.asarray(table.next_state[k]) for k in range(table.n_tasks))
    return (shared,) * table.n_tasks


def reference(suite: Suite, variants: Mapping[str, Suite] | None = None,
              table: TabularMDP | None = None, gamma: float = 0.95) -> Reference | None:
    """The :class:`Reference` of `suite` (None without a table); `table` saves building it
    again where the caller has it."""
    table = table if table is not None else suite.tabular()
    if table is None:
        return None
    others = {name: v.tabular() for name, v in (variants or {}).items()}
    dynamics = _dynamics(table)
    tasks = range(table.n_tasks)
    ref = Reference(table, tuple(t.name for t in suite.spec.tasks), suite.spec.horizon, gamma,
                    dynamics, tuple(true_reward(table, k) for k in tasks),
                    tuple({c: coverage_weights(table, k, c, dynamics[k]) for c in COVERAGES}
                          for k in tasks),
                    {name: other for name, other in others.items() if other is not None}, {},
                    {name: _dynamics(other) for name, other in others.items() if other is not None})
    ref.controls.update(controls(ref))
    return ref


def measures_of(reward: np.ndarray, ref: Reference, task: int, *,
                conventions: bool = True) -> dict[str, float]:
    """Every measure of one reward [S, A, S] read as task `task`'s, by key (without the
    ``eval/<task>/`` prefix): the primary ones, and with `conventions` the others."""
    table, truth, w, gamma = ref.table, ref.truth[task], ref.weights[task], ref.gamma
    shared = ref.shared[task]
    out = {
        "reward_epic": epic_distance(reward, truth, gamma, w["reachable"]),
        "reward_dard": dard_distance(reward, truth, shared, gamma, w["reachable"]),
        "reward_vi_success": value_iteration_success(reward, table, task, gamma, ref.horizon,
                                                     next_state=shared),
    }
    if conventions:
        out["reward_pearson"] = pearson_distance(reward, truth, w["reachable"])
        out["reward_epic__feasible"] = epic_distance(reward, truth, gamma, w["feasible"])
        out["reward_epic__all"] = epic_distance(reward, truth, gamma, w["all"])
        out["reward_dard__feasible"] = dard_distance(reward, truth, shared, gamma,
                                                     w["feasible"])
        out["reward_vi_success__zero"] = value_iteration_success(
            reward, table, task, gamma, ref.horizon, absorbing="zero", next_state=shared)
        out["reward_vi_success__pertask"] = value_iteration_success(
            reward, table, task, gamma, ref.horizon)
        out["reward_vi_success__pertask_zero"] = value_iteration_success(
            reward, table, task, gamma, ref.horizon, absorbing="zero")
    return out


def control_rewards(ref: Reference, task: int) -> dict[str, list[np.ndarray]]:
    """The fixed controls of `task` as rewards [S, A, S] (a list: several are averaged)."""
    table = ref.table
    shape = (table.n_states, table.n_actions, table.n_states)
    rng = np.random.default_rng(20_221_025 + task)
    return {
        "constant": [np.full(shape, -1.0)],
        "constant_pos": [np.full(shape, 1.0)],
        "random": [rng.uniform(-1.0, 1.0, shape)],
        "true": [ref.truth[task]],
        "other_task": [ref.truth[j] for j in range(table.n_tasks) if j != task],
    }


def _mean_of(measures: list[dict[str, float]]) -> dict[str, float]:
    return {key: float(np.mean([m[key] for m in measures])) for key in measures[0]}


def controls(ref: Reference) -> dict[str, float]:
    """``eval/<task>/<measure>__ctl_<control>`` for every task and fixed control, every
    convention included."""
    out: dict[str, float] = {}
    for k, name in enumerate(ref.task_names):
        for control, rewards in control_rewards(ref, k).items():
            scores = _mean_of([measures_of(r, ref, k) for r in rewards])
            out.update({f"eval/{name}/{key}__ctl_{control}": v for key, v in scores.items()})
    return out


def measure(algo: Algorithm, ref: Reference, gamma: float | None = None,
            assignment: list[int] | None = None) -> dict[str, float]:
    """Every measure for every task (the keys of the module docstring), the fixed controls'
    included."""
    if gamma is not None and gamma != ref.gamma:
        raise ValueError(f"the reference was built for gamma {ref.gamma}, not {gamma}")
    out: dict[str, float] = {}
    table, horizon = ref.table, ref.horizon
    n = len(ref.task_names)
    rewards = [learned_reward(algo, table, j, assignment) for j in range(n)]
    blind = np.mean(rewards, axis=0)
    for k, name in enumerate(ref.task_names):
        out.update({f"eval/{name}/{key}": v for key, v in measures_of(rewards[k], ref, k).items()})
        if n > 1:
            wrong = _mean_of([measures_of(rewards[j], ref, k, conventions=False)
                              for j in range(n) if j != k])
            out.update({f"eval/{name}/{key}__wrong_context": v for key, v in wrong.items()})
        blind_scores = measures_of(blind, ref, k, conventions=False)
        out.update({f"eval/{name}/{key}__task_blind": v for key, v in blind_scores.items()})
        for variant, other in ref.variants.items():
            r_other = learned_reward(algo, other, k, assignment)
            out[f"eval/{name}/reward_vi_success_{variant}"] = value_iteration_success(
                r_other, other, k, ref.gamma, horizon, next_state=ref.variant_dynamics[variant][k])
            out[f"eval/{name}/policy_success_{variant}"] = policy_success(
                algo, other, k, horizon, assignment)
    return {**out, **ref.controls}


def reward_report(algo: Algorithm, suite: Suite, gamma: float,
                  assignment: list[int] | None = None,
                  variants: Mapping[str, Suite] | None = None) -> dict[str, float]:
    """:func:`measure` against `suite` and its `variants` ({} without a table)."""
    ref = reference(suite, variants, gamma=gamma)
    return {} if ref is None else measure(algo, ref, gamma, assignment)


class RewardRecovery:
    """An evaluator: the reward measures every ``run.reward_every`` iterations and at the end
    (suites with a table, algorithms that learn a reward); discount ``gamma`` = 0.95, the
    S-GAIL paper's. Its metrics join the row and the run's final results."""

    def __init__(self, setup: EvalSetup, table: TabularMDP | None = None,
                 gamma: float = 0.95) -> None:
        self.setup = setup
        self.gamma = gamma
        ref = reference(setup.suite, setup.suite.transfer_variants(), table, gamma)
        if ref is None:
            raise ValueError(f"suite {setup.suite.spec.name!r} has no tabular MDP to measure on")
        self.reference = ref

    def on_iteration(self, state: LoopState, algo: Algorithm, sink: Sink) -> dict[str, float]:
        if not self.setup.due(self.setup.run.reward_every, state.iteration):
            return {}
        metrics = measure(algo, self.reference, self.gamma, state.assignment)
        state.final_eval = {**state.final_eval, **metrics}
        return metrics
