import numpy as np
from mtirl_example.grid4 import CELLS, GOALS, Grid4, Grid4Env, onehot

from mtirl.testing import check_algorithm


def test_tabular_form_agrees_with_the_dynamics():
    """Every state stepped with every action in the vector env: the table's next states,
    rewards and successes are the env's, the goal leads to the absorbing state."""
    tab = Grid4().tabular()
    n = len(CELLS)
    assert n == 72 and tab.next_state.shape == (4, n + 1, 4) and tab.obs.shape == (n + 1, 81)
    assert tab.index(onehot(CELLS)).tolist() == list(range(n))
    absorbing = n
    for task, goal in enumerate(GOALS):
        env = Grid4Env(np.full(n, task), 20, seed=0)
        for a in range(4):
            env.reset(options={"start_cells": CELLS})
            _, r, term, trunc, _ = env.step(np.full(n, a))
            assert not trunc.any()
            want = np.where(term, absorbing, tab.index(onehot(env.pos)))
            assert (tab.next_state[task, :n, a] == want).all()
            assert (tab.success[task, :n, a] == term).all()
            assert (tab.reward[task, :n, a] == r).all()
        assert (tab.next_state[task, absorbing] == absorbing).all()
        assert (tab.reward[task, absorbing] == 0).all() and not tab.success[task, absorbing].any()
        goal_state = tab.index(onehot(np.array([goal])))[0]
        assert tab.start[task, goal_state] == 0
        assert np.allclose(tab.start[task, :n][np.arange(n) != goal_state], 1 / (n - 1))
        assert tab.start[task, absorbing] == 0
        # into a corner goal: from its two free neighbours, and its own two blocked moves (the
        # goal is no start, but the env too ends an episode standing there)
        assert tab.success[task].sum() == 4
    assert tab.absorbing.tolist() == [False] * n + [True] and not tab.obs[absorbing].any()


def test_mce_irl_conforms_on_grid4():
    check_algorithm("mce-irl", suite="grid4")


def test_grid4_true_rewards_name_their_tasks_against_every_control():
    # own true reward: EPIC 0, DARD 0, VI 1 on the shared dynamics (every corner ends the
    # episode); a constant, a random and every other task's true reward clearly worse
    from mtirl.testing import check_true_rewards

    assert "4 tasks" in check_true_rewards(Grid4())


def test_mce_irl_reward_beats_every_control_on_grid4():
    from mtirl_plugins.mce_irl import MCEIRL

    from mtirl.api import AlgorithmContext
    from mtirl.demos import make_demos
    from mtirl.reward_metrics import reward_report
    from mtirl.testing import check_beats_controls

    suite = Grid4()
    table = suite.tabular()
    demos = make_demos(suite, 30, seed=0, terminal="absorbing")
    algo = MCEIRL(AlgorithmContext(suite.spec, 0, 100, tabular=table))
    for _ in range(100):
        algo.update(demos)
    check_beats_controls(reward_report(algo, suite, 0.95), [t.name for t in suite.spec.tasks])
