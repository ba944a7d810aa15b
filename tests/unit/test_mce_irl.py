"""mce-irl: the gradient is the visitation gap, training matches the expert's visitation, and
the learned reward's optimal policy solves every start of grid2."""

import numpy as np
import pytest
import torch
from mtirl_plugins.mce_irl import MCEIRL, MCEIRLConfig
from mtirl_tasks.grid2 import Grid2
from mtirl_tasks.reacher2 import Reacher2

from mtirl.api import AlgorithmContext
from mtirl.demos import make_demos
from mtirl.errors import ConfigError
from mtirl.tabular_solvers import (
    greedy,
    soft_value_iteration,
    state_visitation,
    success_from_every_start,
    value_iteration,
)
from mtirl.testing import check_algorithm

GAMMA, HORIZON = 0.95, 25
ITERATIONS = 100  # x 20 Adam steps: converged, mu^ - mu = lambda theta within 1e-3 per state


@pytest.fixture(scope="module")
def grid2():
    suite = Grid2()  # one-hot cells
    return suite, suite.tabular(), make_demos(suite, 30, seed=0, terminal="absorbing")


@pytest.fixture(scope="module")
def trained(grid2):
    suite, table, demos = grid2
    algo = MCEIRL(AlgorithmContext(suite.spec, 0, ITERATIONS, tabular=table),
                  MCEIRLConfig(features="state"))
    for _ in range(ITERATIONS):
        metrics = algo.update(demos)
    return algo, metrics


def expert_visitation(table, demos, task):
    """The discounted visitation mu^ [S] and empirical start rho [S] of one task's demos,
    computed here from the observations independently of the plugin."""
    sel = (demos.task == task).numpy()
    n = int(sel.sum())
    states = np.stack([table.index(demos.obs[t, sel].numpy(), demos.absorbing[t, sel].numpy())
                       for t in range(HORIZON)])
    mu_hat = np.zeros(table.n_states)
    np.add.at(mu_hat, states.ravel(), np.repeat(GAMMA ** np.arange(HORIZON), n) / n)
    return mu_hat, np.bincount(states[0], minlength=table.n_states) / n


def soft_visitation(table, reward, task, rho):
    """The soft policy's discounted visitation [S] and V_0 [S] for a state reward [S]."""
    pi, v = soft_value_iteration(np.repeat(reward[:, None], table.n_actions, 1),
                                 table.next_state[task], GAMMA, HORIZON)
    d = state_visitation(pi, table.next_state[task], rho)
    return ((GAMMA ** np.arange(HORIZON))[:, None] * d).sum(0), v[0]


def test_the_step_is_the_gradient_of_the_dual(grid2):
    """One plain gradient step from theta = 0 moves theta by lr x dL/dtheta; central finite
    differences of L(theta) = theta . mu^ - rho . V_0 agree, so mu^ - mu is its gradient."""
    suite, table, demos = grid2
    lr = 1e-3
    algo = MCEIRL(AlgorithmContext(suite.spec, 0, 1, tabular=table),
                  MCEIRLConfig(optimizer="sgd", lr=lr, steps_per_iteration=1, l2=0.0,
                               features="state"))
    algo.update(demos)
    step = algo.rewards() / lr
    for task in range(2):
        mu_hat, rho = expert_visitation(table, demos, task)

        def dual(theta, mu_hat=mu_hat, rho=rho, task=task):
            return theta @ mu_hat - rho @ soft_visitation(table, theta, task, rho)[1]

        start = int(np.flatnonzero(rho)[0])
        unvisited = int(np.flatnonzero((mu_hat == 0) & ~table.absorbing)[0])
        for s in (start, unvisited, table.n_states - 1):
            e = np.zeros(table.n_states)
            e[s] = 1e-5
            fd = (dual(e) - dual(-e)) / 2e-5
            assert step[task, s] == pytest.approx(fd, rel=1e-5, abs=1e-8)
        assert step[task, -1] > 0  # the expert sits in the absorbing state more than chance


def test_the_state_action_step_is_the_gradient_of_the_dual(grid2):
    """The same with features phi(s, a): L(theta) = sum theta . mu^ - rho . V_0 over (s, a)
    pairs; the absorbing state's actions share one parameter (each copy gets 1/A of its
    gradient, so a move of all four copies together follows the whole of it)."""
    suite, table, demos = grid2
    lr = 1e-3
    algo = MCEIRL(AlgorithmContext(suite.spec, 0, 1, tabular=table),
                  MCEIRLConfig(optimizer="sgd", lr=lr, steps_per_iteration=1, l2=0.0,
                               features="state_action"))
    algo.update(demos)
    step = algo.rewards() / lr  # [K, S, A]
    absorbing = table.n_states - 1
    sel0 = (demos.task == 0).numpy()
    for task in range(2):
        sel = (demos.task == task).numpy()
        _, rho = expert_visitation(table, demos, task)
        states = np.stack([table.index(demos.obs[t, sel].numpy(), demos.absorbing[t, sel].numpy())
                           for t in range(HORIZON)])
        acts = demos.actions[:HORIZON, sel].numpy()
        w = GAMMA ** np.arange(HORIZON)

        def dual(theta, states=states, acts=acts, rho=rho, task=task, w=w):
            live = states != absorbing
            fit = (w[:, None] * np.where(live, theta[states, acts], theta[absorbing, 0])).sum()
            _, v = soft_value_iteration(theta, table.next_state[task], GAMMA, HORIZON)
            return fit / states.shape[1] - rho @ v[0]

        s0, a0 = states[0, 0], acts[0, 0]
        for s, a in ((s0, a0), (s0, (a0 + 1) % 4)):
            e = np.zeros((table.n_states, table.n_actions))
            e[s, a] = 1e-5
            fd = (dual(e) - dual(-e)) / 2e-5
            assert step[task, s, a] == pytest.approx(fd, rel=1e-5, abs=1e-8)
        e = np.zeros((table.n_states, table.n_actions))
        e[absorbing] = 1e-5
        fd = (dual(e) - dual(-e)) / 2e-5
        assert step[task, absorbing].sum() == pytest.approx(fd, rel=1e-5, abs=1e-8)
        assert np.ptp(step[task, absorbing]) == 0.0
    assert sel0.any()


def test_soft_policy_matches_the_expert_visitation(grid2, trained):
    """After training, mu^ - mu = lambda theta (the optimum's condition) up to 1e-3 per state,
    and the L1 gap (over the total discounted mass) is 0.007 against 1.1 before training."""
    _, table, demos = grid2
    algo, metrics = trained
    r = algo.rewards()
    total = (GAMMA ** np.arange(HORIZON)).sum()
    for task in range(2):
        mu_hat, rho = expert_visitation(table, demos, task)
        mu, _ = soft_visitation(table, r[task], task, rho)
        mu_0, _ = soft_visitation(table, np.zeros(table.n_states), task, rho)
        assert np.abs(mu_hat - mu_0).sum() / total > 0.5  # the uniform policy is far off
        assert np.abs(mu_hat - mu - algo.config.l2 * r[task]).max() < 1e-3
        assert np.abs(mu_hat - mu).sum() / total < 0.01
    assert metrics["mce/visitation_gap"] < 0.01 and metrics["mce/grad_norm"] < 1e-2


def test_learned_reward_solves_every_start_by_value_iteration(grid2, trained):
    """Value iteration (gamma 0.95) on r_k(s), the same for every action, gives a greedy policy
    that reaches the goal from every one of the 108 starts of each task within 25 steps."""
    _, table, _ = grid2
    algo, _ = trained
    for task in range(2):
        reward = np.repeat(algo.rewards()[task][:, None], table.n_actions, 1)
        q = value_iteration(reward, table.next_state[task], GAMMA)
        assert success_from_every_start(table, task, greedy(q), horizon=HORIZON) == 1.0
        # and so does the plugin's own greedy policy, pi_0, acting on the observations
        obs = torch.as_tensor(table.obs[:-1])
        context = torch.nn.functional.one_hot(torch.full((len(obs),), task), 2).float()
        acts = algo.policy().act(obs, context, deterministic=True).numpy()
        assert success_from_every_start(table, task, np.append(acts, 0), horizon=HORIZON) == 1.0


def test_reward_and_value_read_the_table(grid2, trained):
    """reward is theta of the current state (absorbing flag first, the zero observation is the
    absorbing state, a cell outside the table gets 0); value is the soft V_0."""
    suite, table, _ = grid2
    algo, _ = trained
    obs = torch.as_tensor(table.obs)
    n = len(obs)
    flags = torch.as_tensor(table.absorbing)
    actions, done = torch.zeros(n, dtype=torch.int64), torch.zeros(n, dtype=torch.bool)
    for task in range(2):
        context = torch.nn.functional.one_hot(torch.full((n,), task), 2).float()
        r = algo.reward(obs, actions, obs, done, context, absorbing=flags)
        assert r.dtype == torch.float32 and r.shape == (n,)
        assert np.allclose(r.numpy(), algo.rewards()[task], atol=1e-6)
        assert algo.reward(obs, actions, obs, done, context)[-1] == r[-1]  # zeros, no flag
        _, v0 = soft_visitation(table, algo.rewards()[task], task, table.start[task])
        assert np.allclose(algo.value(obs, context).numpy(), v0, rtol=1e-6, atol=1e-6)
    puddle = torch.zeros(1, table.obs.shape[1])
    puddle[0, 5 * 11 + 0] = 1.0  # cell (5, 0) is a puddle
    one = torch.tensor([[1.0, 0.0]])
    assert algo.reward(puddle, actions[:1], puddle, done[:1], one).item() == 0.0
    assert algo.value(puddle, one).item() == 0.0


def test_conforms():
    check_algorithm("mce-irl")


def test_refuses_a_suite_without_a_table():
    suite = Reacher2()
    with pytest.raises(ConfigError) as info:
        MCEIRL(AlgorithmContext(suite.spec, 0, 1, tabular=suite.tabular()))
    assert str(info.value) == ("mce-irl needs a suite with a tabular MDP (Suite.tabular); "
                               "reacher2 has none")


def test_refuses_demonstrations_without_the_absorbing_state(grid2):
    suite, table, _ = grid2
    demos = make_demos(suite, 3, seed=0, terminal="goal_row")
    algo = MCEIRL(AlgorithmContext(suite.spec, 0, 1, tabular=table))
    with pytest.raises(ConfigError, match="run.terminal=absorbing"):
        algo.update(demos)

