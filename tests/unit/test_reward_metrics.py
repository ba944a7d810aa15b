"""Reward-recovery measures against hand-computed numbers, their invariances, and value
iteration on the grid."""

import numpy as np
import pytest
import torch
from mtirl_plugins.sgail import SGAIL, SGAILConfig
from mtirl_tasks.grid2 import DIST, GOALS, Grid2, tabular

from mtirl.api import AlgorithmContext
from mtirl.reward_metrics import (
    canonicalize,
    coverage_weights,
    epic_distance,
    learned_reward,
    pearson_distance,
    reward_report,
    true_reward,
    value_iteration_success,
)
from mtirl.tabular_solvers import greedy, value_iteration


def state_reward(values, n=3):
    """R(s, a, s') = values[s] for one action: [3, 1, 3]."""
    return np.repeat(np.asarray(values, float)[:, None, None], n, axis=2)


def test_canonical_reward_by_hand():
    # R(s) = (0, 1, 2), gamma = 0.5: m = R, mu = 1, so C(s, a, s') = 0.5 (R(s') - 1)
    c = canonicalize(state_reward([0, 1, 2]), 0.5)
    np.testing.assert_allclose(c[:, 0, :], np.tile([-0.5, 0.0, 0.5], (3, 1)))


def test_epic_by_hand_on_three_states():
    # C_a = 0.5 (-1, 0, 1)[s'], C_b = 0.5 (-1, 1, 0)[s']: rho = 1/2 over the 9 triples, so
    # D_EPIC = sqrt((1 - 1/2) / 2) = 1/2
    w = np.ones((3, 1, 3))
    assert epic_distance(state_reward([0, 1, 2]), state_reward([0, 2, 1]), 0.5, w) == \
        pytest.approx(0.5)
    # raw rewards (0, 1, 2)[s] and (0, 2, 1)[s] also correlate by 1/2
    assert pearson_distance(state_reward([0, 1, 2]), state_reward([0, 2, 1]), w) == \
        pytest.approx(0.5)
    # on the transitions 0 -> 1, 1 -> 1, 2 -> 0 only: C_a = 0.5 (0, 0, -1) and
    # C_b = 0.5 (1, 1, -1) there; centred (1, 1, -2) / 6 and (1, 1, -2) / 3, so rho = 1: on
    # what this MDP can do, the two rewards agree
    w = np.zeros((3, 1, 3))
    w[[0, 1, 2], 0, [1, 1, 0]] = 1
    assert epic_distance(state_reward([0, 1, 2]), state_reward([0, 2, 1]), 0.5, w) == \
        pytest.approx(0.0, abs=1e-7)


def test_epic_ignores_shaping_and_scale_and_flips_for_a_negated_reward():
    rng = np.random.default_rng(0)
    r = rng.normal(size=(5, 3, 5))
    phi = rng.normal(size=5)
    gamma = 0.9
    shaped = 2.5 * (r + gamma * phi[None, None, :] - phi[:, None, None])
    w = rng.uniform(0.1, 1.0, size=(5, 3, 5))
    assert epic_distance(shaped, r, gamma, w) == pytest.approx(0.0, abs=1e-6)
    assert epic_distance(-r, r, gamma, w) == pytest.approx(1.0, abs=1e-9)
    assert pearson_distance(shaped, r, w) > 0.1  # without canonicalisation shaping shows


def test_value_iteration_on_the_true_grid_reward_is_the_bfs_policy():
    table, cells = tabular("onehot")
    for task in range(len(GOALS)):
        q = value_iteration(table.reward[task], table.next_state[task], 0.95)
        act = greedy(q)[:-1]
        moved = cells + np.array([(1, 0), (0, 1), (-1, 0), (0, -1)])[act]
        d = DIST[task]
        here = d[cells[:, 0], cells[:, 1]]
        inside = ((moved >= 0) & (moved <= 10)).all(-1)
        nxt = np.where(inside, d[np.clip(moved[:, 0], 0, 10), np.clip(moved[:, 1], 0, 10)], -1)
        away = here > 0  # the goal itself: nothing to choose there
        assert (nxt[away] == here[away] - 1).all(), "every greedy move is a shortest-path move"
        truth = true_reward(table, task)
        assert value_iteration_success(truth, table, task, 0.95, 25) == 1.0


def test_the_true_reward_scores_zero_and_the_other_tasks_reward_does_not():
    table, _ = tabular("onehot")
    w0 = coverage_weights(table, 0)
    r0, r1 = true_reward(table, 0), true_reward(table, 1)
    assert epic_distance(r0, r0, 0.95, w0) == pytest.approx(0.0, abs=1e-9)
    # grid2's tasks share one reward function (-1 per step, 0 in the absorbing state): they
    # differ in their dynamics (where the absorbing state is entered), which the coverage of
    # each task's own transitions carries
    assert np.array_equal(r0, r1)
    assert not np.array_equal(w0, coverage_weights(table, 1))


class Oracle(SGAIL):
    """A reward learner whose reward is grid2's true reward, on any layout (for the plumbing)."""

    def reward(self, obs, actions, next_obs, done, context, *, absorbing=None, next_absorbing=None):
        return torch.where(absorbing, 0.0, -1.0)


def test_the_report_of_a_perfect_reward():
    suite = Grid2()
    algo = Oracle(AlgorithmContext(suite.spec, 0, 5), SGAILConfig())
    report = reward_report(algo, suite, 0.95, None, suite.transfer_variants())
    for name in ("bottom_left", "top_right"):
        assert report[f"eval/{name}/reward_epic"] == pytest.approx(0.0, abs=1e-6)
        assert report[f"eval/{name}/reward_vi_success"] == 1.0
        assert report[f"eval/{name}/reward_vi_success_shifted"] == 1.0
        assert 0.0 <= report[f"eval/{name}/policy_success_shifted"] <= 1.0


def test_learned_reward_reads_the_algorithms_reward_on_every_triple():
    suite = Grid2()
    table = suite.tabular()
    algo = SGAIL(AlgorithmContext(suite.spec, 0, 5), SGAILConfig())
    r = learned_reward(algo, table, 1)
    assert r.shape == (110, 4, 110)
    s, a = 7, 2
    with torch.no_grad():
        direct = algo.reward(torch.as_tensor(table.obs[[s]]), torch.tensor([a]),
                             torch.as_tensor(table.obs[[3]]), torch.tensor([False]),
                             torch.eye(2)[[1]])
    assert r[s, a, 3] == pytest.approx(direct.item(), abs=1e-6)
