"""Reward-recovery measures against hand-computed numbers, their invariances, and value
iteration on the grid."""

import numpy as np
import pytest
import torch
from mtirl_plugins.mce_irl import MCEIRL
from mtirl_plugins.sgail import SGAIL, SGAILConfig
from mtirl_tasks.grid2 import DIST, GOALS, Grid2, move, tabular, to_cells

from mtirl.api import AlgorithmContext
from mtirl.demos import make_demos
from mtirl.reward_metrics import (
    CONTROLS,
    PRIMARY,
    canonicalize,
    coverage_weights,
    dard_canonicalize,
    dard_distance,
    epic_distance,
    learned_reward,
    pearson_distance,
    reference,
    reward_report,
    true_reward,
    value_iteration_success,
)
from mtirl.tabular_solvers import greedy, value_iteration
from mtirl.testing import check_beats_controls, check_true_rewards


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


def test_dard_by_hand_on_three_states():
    # states 0, 1, 2; action 0 stays, action 1 moves on (s + 1) % 3; gamma = 0.5;
    # R(s, a, s') = [s' == 2]. With t1 = gamma mean_A R(s', A, T(s', A)),
    # t2 = mean_A R(s, A, T(s, A)), t3 = gamma mean_A R(T(s, A), A, T(s', A)):
    #   C(0, 1, 1) = 0 + 0.5 * (0 + 1) / 2 - (0 + 0) / 2 - 0.5 * (0 + 1) / 2 = 0
    #   C(1, 1, 2) = 1 + 0.5 * (1 + 0) / 2 - (0 + 1) / 2 - 0.5 * (1 + 0) / 2 = 0.5
    #   C(2, 0, 2) = 1 + 0.5 * (1 + 0) / 2 - (1 + 0) / 2 - 0.5 * (1 + 0) / 2 = 0.5
    #   C(0, 0, 2) = 1 + 0.5 * (1 + 0) / 2 - (0 + 0) / 2 - 0.5 * (1 + 0) / 2 = 1   (impossible)
    nxt = np.array([[0, 1], [1, 2], [2, 0]])
    reward = np.zeros((3, 2, 3))
    reward[:, :, 2] = 1.0
    c = dard_canonicalize(reward, nxt, 0.5)
    assert c[0, 1, 1] == pytest.approx(0.0)
    assert c[1, 1, 2] == pytest.approx(0.5)
    assert c[2, 0, 2] == pytest.approx(0.5)
    assert c[0, 0, 2] == pytest.approx(1.0)
    # a reward equal to it up to shaping scores 0, its negation 1, over the MDP's transitions
    w = np.zeros((3, 2, 3))
    w[np.arange(3)[:, None], np.arange(2)[None, :], nxt] = 1.0
    phi = np.array([0.3, -1.0, 2.0])
    shaped = reward + 0.5 * phi[None, None, :] - phi[:, None, None]
    assert dard_distance(shaped, reward, nxt, 0.5, w) == pytest.approx(0.0, abs=1e-7)
    assert dard_distance(-reward, reward, nxt, 0.5, w) == pytest.approx(1.0, abs=1e-7)


def test_dard_ignores_shaping_and_scale_and_flips_for_a_negated_reward():
    rng = np.random.default_rng(1)
    r = rng.normal(size=(5, 3, 5))
    phi = rng.normal(size=5)
    nxt = rng.integers(0, 5, size=(5, 3))
    gamma = 0.9
    shaped = 3.0 * (r + gamma * phi[None, None, :] - phi[:, None, None])
    np.testing.assert_allclose(dard_canonicalize(shaped, nxt, gamma),
                               3.0 * dard_canonicalize(r, nxt, gamma), atol=1e-12)
    w = rng.uniform(0.1, 1.0, size=(5, 3, 5))
    assert dard_distance(-r, r, nxt, gamma, w) == pytest.approx(1.0, abs=1e-9)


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


def test_the_true_reward_scores_zero_and_names_its_task():
    table, _ = tabular("onehot")
    r0, r1 = true_reward(table, 0), true_reward(table, 1)
    assert not np.array_equal(r0, r1)
    # +1 on the steps into the task's goal (from its two free neighbours, and its own two
    # blocked moves), 0 elsewhere
    assert table.reward[0].sum() == 4 and table.reward[1].sum() == 4
    assert (table.reward[0] == table.success[0]).all()
    w0 = coverage_weights(table, 0, "reachable", table.shared_next_state())
    assert epic_distance(r0, r0, 0.95, w0) == pytest.approx(0.0, abs=1e-9)
    assert epic_distance(r1, r0, 0.95, w0) > 0.6


def test_shared_dynamics_end_the_episode_at_either_goal():
    table, cells = tabular("onehot")
    shared = table.shared_next_state()
    absorbing = table.n_states - 1
    # exactly the steps that end an episode under some task lead to the absorbing state
    ends = (table.next_state == absorbing).any(0)
    assert ((shared == absorbing) == ends).all()
    assert ((shared == table.next_state[0]) | ends).all()
    # per goal: the moves in from its two free neighbours and its own two blocked moves (the
    # env too ends an episode that stands on the goal); then the absorbing state's 4 actions
    assert ends.sum() == 2 * 4 + 4
    # under shared dynamics the other goal ends the episode without success: the other
    # task's shortest paths never succeed, the task's own always do
    truth = [true_reward(table, k) for k in range(2)]
    for k in range(2):
        assert value_iteration_success(truth[k], table, k, 0.95, 25, next_state=shared) == 1.0
        assert value_iteration_success(truth[1 - k], table, k, 0.95, 25, next_state=shared) == 0.0
    # while on the task's own dynamics a step reward of -1 (the grid's earlier true reward,
    # the same for both tasks) solves every start: that measure could not see the task
    minus_one = np.where(table.absorbing[:, None, None], 0.0, -np.ones_like(truth[0]))
    assert value_iteration_success(minus_one, table, 0, 0.95, 25, absorbing="zero") == 1.0
    assert value_iteration_success(minus_one, table, 0, 0.95, 25, absorbing="zero",
                                   next_state=shared) < 0.6


def test_reachable_coverage_leaves_out_the_absorbing_state_and_unreached_cells():
    table, _ = tabular("onehot")
    shared = table.shared_next_state()
    feasible = coverage_weights(table, 0, "feasible", shared)
    reachable = coverage_weights(table, 0, "reachable", shared)
    assert feasible.sum() == table.n_states * table.n_actions  # one successor per (s, a)
    # task 0's goal is no start and is entered only by ending the episode: it and the
    # absorbing state are the two states an episode never stands in
    assert reachable.sum() == (table.n_states - 2) * table.n_actions
    assert reachable[-1].sum() == 0


class Oracle(SGAIL):
    """A reward learner whose reward is grid2's true reward of the context's task, on either
    layout (no puddle lies next to a corner goal, so the plus layout's moves decide which steps
    enter it: from its free neighbours, and its own moves off the grid)."""

    def reward(self, obs, actions, next_obs, done, context, *, absorbing=None, next_absorbing=None):
        cells = move(to_cells(obs.numpy()), actions.numpy())
        goal = np.array(GOALS)[context.argmax(-1).numpy()]
        enters = (cells == goal).all(-1) & ~absorbing.numpy()
        return torch.as_tensor(enters, dtype=torch.float32)


def test_the_report_of_a_perfect_reward_and_its_controls():
    suite = Grid2()
    algo = Oracle(AlgorithmContext(suite.spec, 0, 5), SGAILConfig())
    report = reward_report(algo, suite, 0.95, None, suite.transfer_variants())
    for name in ("bottom_left", "top_right"):
        for key in ("reward_epic", "reward_dard", "reward_epic__feasible", "reward_epic__all",
                    "reward_dard__feasible"):
            assert report[f"eval/{name}/{key}"] == pytest.approx(0.0, abs=1e-6), key
        for key in ("reward_vi_success", "reward_vi_success__zero", "reward_vi_success__pertask",
                    "reward_vi_success__pertask_zero", "reward_vi_success_shifted"):
            assert report[f"eval/{name}/{key}"] == 1.0, key
        assert 0.0 <= report[f"eval/{name}/policy_success_shifted"] <= 1.0
        # the context-swapped true reward is the other task's: clearly worse on every measure
        assert report[f"eval/{name}/reward_epic__wrong_context"] > 0.6
        assert report[f"eval/{name}/reward_dard__wrong_context"] > 0.6
        assert report[f"eval/{name}/reward_vi_success__wrong_context"] == 0.0
        # task-blind (both goals paid): heads for the nearer goal, right about half the time
        assert 0.2 < report[f"eval/{name}/reward_vi_success__task_blind"] < 0.8
        assert report[f"eval/{name}/reward_epic__task_blind"] > 0.3
        # the fixed controls ride along, the same numbers as check_true_rewards reads
        for control in CONTROLS:
            for key in PRIMARY:
                assert f"eval/{name}/{key}__ctl_{control}" in report
        assert report[f"eval/{name}/reward_epic__ctl_true"] == pytest.approx(0.0, abs=1e-9)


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


def test_grid2_true_rewards_name_their_tasks_against_every_control():
    # own true reward: EPIC 0, DARD 0, VI 1; a constant, a random and the other task's true
    # reward (the context-swapped true reward) each at least TRUE_REWARD_MARGIN worse
    assert "controls" in check_true_rewards(Grid2())


def test_mce_irl_reward_beats_every_control_on_grid2():
    suite = Grid2()
    table = suite.tabular()
    demos = make_demos(suite, 30, seed=0, terminal="absorbing")
    algo = MCEIRL(AlgorithmContext(suite.spec, 0, 100, tabular=table))
    for _ in range(100):
        algo.update(demos)
    report = reward_report(algo, suite, 0.95)
    check_beats_controls(report, ["bottom_left", "top_right"])


def test_tasks_whose_dynamics_differ_fall_back_to_their_own_with_a_warning():
    import dataclasses

    base = tabular("onehot")[0]
    nxt = base.next_state.copy()
    nxt[1, 7, 0] = 8 if nxt[0, 7, 0] != 8 else 9  # task 1 moves elsewhere from one cell
    table = dataclasses.replace(base, next_state=nxt)
    assert table.shared_next_state() is None

    class Odd(Grid2):
        def tabular(self):
            return table

    with pytest.warns(UserWarning, match="each task's own dynamics"):
        ref = reference(Odd(), None, None, 0.95)
    assert ref.shared[0] is table.next_state[0] or np.array_equal(ref.shared[0], nxt[0])
    assert np.array_equal(ref.shared[1], nxt[1])
    assert ref.controls["eval/top_right/reward_vi_success__ctl_true"] == 1.0


def test_check_beats_controls_fails_a_reward_at_a_controls_level():
    ref = reference(Grid2(), None, None, 0.95)
    report = dict(ref.controls)
    for name in ("bottom_left", "top_right"):
        for m in PRIMARY:
            report[f"eval/{name}/{m}"] = report[f"eval/{name}/{m}__ctl_constant"]
    with pytest.raises(AssertionError, match="control"):
        check_beats_controls(report, ["bottom_left", "top_right"])
