"""Exact planning on a :class:`mtirl.api.TabularMDP`: value iteration (hard and soft) and the
success of a policy from every start state. No sampling, so no RL noise in what they report.

Value iteration (discounted, to convergence):

    Q(s, a) = r(s, a) + gamma V(s'(s, a)),     V(s) = max_a Q(s, a)

Soft value iteration over a finite horizon H (maximum causal entropy, Ziebart 2010):

    Q_t(s, a) = r(s, a) + gamma V_{t+1}(s'(s, a)),   V_t(s) = log sum_a exp Q_t(s, a),   V_H = 0
    pi_t(a | s) = exp(Q_t(s, a) - V_t(s))
"""

from __future__ import annotations

import numpy as np

from mtirl.api import TabularMDP


def value_iteration(reward: np.ndarray, next_state: np.ndarray, gamma: float, *,
                    tol: float = 1e-9, max_iters: int = 100_000) -> np.ndarray:
    """Q [S, A] of the deterministic MDP (reward [S, A], next_state [S, A]) with discount
    gamma < 1, iterated until the largest change is below `tol`."""
    if not 0.0 <= gamma < 1.0:
        raise ValueError(f"value iteration needs 0 <= gamma < 1, got {gamma}")
    reward = np.asarray(reward, dtype=np.float64)
    v = np.zeros(reward.shape[0])
    for _ in range(max_iters):
        q = reward + gamma * v[next_state]
        new = q.max(-1)
        if np.max(np.abs(new - v)) < tol:
            return reward + gamma * new[next_state]
        v = new
    return reward + gamma * v[next_state]


def greedy(q: np.ndarray) -> np.ndarray:
    """The greedy action of every state [S] (ties go to the lowest action)."""
    return np.asarray(q).argmax(-1)


def soft_value_iteration(reward: np.ndarray, next_state: np.ndarray, gamma: float,
                         horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """Finite-horizon soft value iteration: the time-dependent maximum-entropy policy
    pi [H, S, A] and the soft values V [H + 1, S] (V_H = 0)."""
    reward = np.asarray(reward, dtype=np.float64)
    n_states, _ = reward.shape
    v = np.zeros((horizon + 1, n_states))
    pi = np.zeros((horizon, *reward.shape))
    for t in range(horizon - 1, -1, -1):
        q = reward + gamma * v[t + 1][next_state]
        top = q.max(-1, keepdims=True)
        v[t] = (top + np.log(np.exp(q - top).sum(-1, keepdims=True)))[:, 0]
        pi[t] = np.exp(q - v[t][:, None])
    return pi, v


def state_visitation(pi: np.ndarray, next_state: np.ndarray, start: np.ndarray) -> np.ndarray:
    """Expected visits [H, S] of each state at each step under the time-dependent policy
    pi [H, S, A] from the start distribution [S] (deterministic dynamics)."""
    horizon, n_states, n_actions = pi.shape
    d = np.zeros((horizon, n_states))
    d[0] = start
    for t in range(horizon - 1):
        flow = d[t][:, None] * pi[t]  # [S, A]
        np.add.at(d[t + 1], next_state.ravel(), flow.ravel())
    return d


def success_from_every_start(table: TabularMDP, task: int, policy: np.ndarray,
                             horizon: int, next_state: np.ndarray | None = None) -> float:
    """The fraction of task `task`'s start states (start probability > 0) from which the
    deterministic `policy` ([S] actions, or [H, S] per step) achieves the task within `horizon`
    steps under the task's dynamics, or under `next_state` [S, A] where given (the shared
    dynamics of :meth:`mtirl.api.TabularMDP.shared_next_state`, in which another task's goal
    ends the episode without success)."""
    nxt = table.next_state[task] if next_state is None else np.asarray(next_state)
    starts = np.flatnonzero(table.start[task] > 0)
    state = starts.copy()
    done = np.zeros(len(starts), dtype=bool)
    policy = np.asarray(policy)
    for t in range(horizon):
        act = policy[t][state] if policy.ndim == 2 else policy[state]
        done |= table.success[task, state, act]
        state = nxt[state, act]
    return float(done.mean())
