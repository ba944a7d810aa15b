import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from mtirl_tasks.grid2 import DIST, FREE, GOALS, PUDDLES, Grid2, GridVectorEnv, start_cells, tabular

from mtirl.rollout import collect


def make(cells, task=0, horizon=25):
    env = GridVectorEnv(np.full(len(cells), task), horizon, seed=0)
    obs, _ = env.reset(options={"start_cells": np.array(cells)})
    return env, obs


def test_layout_matches_the_authors_code():
    assert len(PUDDLES) == 12 and FREE.sum() == 109
    assert max(DIST[t][FREE].max() for t in range(2)) == 20
    assert all(len(start_cells(t)) == 108 for t in range(2))


def test_puddles_and_edges_block_moves():
    # (4, 0) moving +x would enter puddle (5, 0); (0, 3) moving -x leaves the grid.
    env, _ = make([(4, 0), (0, 3), (6, 5)])
    obs, r, term, trunc, info = env.step(np.array([0, 2, 0]))
    assert info["position"].tolist() == [[4, 0], [0, 3], [7, 5]]
    assert np.allclose(obs, np.array([[4, 0], [0, 3], [7, 5]]) / 10)
    assert r.tolist() == [0.0, 0.0, 0.0] and not term.any() and not trunc.any()
    # (8, 6) moving -y would enter puddle (8, 5)
    env, _ = make([(8, 6)])
    env.step(np.array([3]))
    assert env.pos.tolist() == [[8, 6]]


def test_goal_ends_the_episode_and_the_slot_then_ignores_actions():
    env, _ = make([(1, 0), (3, 3)])
    _, r, term, trunc, info = env.step(np.array([2, 2]))
    assert term.tolist() == [True, False] and info["success"].tolist() == [True, False]
    assert r.tolist() == [1.0, 0.0]  # the task's reward: +1 on the step into its goal
    _, r, term, trunc, info = env.step(np.array([0, 2]))
    assert env.pos[0].tolist() == [0, 0]          # finished slot did not move
    assert r.tolist() == [0.0, 0.0] and not term[0]
    assert info["success"].tolist() == [True, False]


def test_horizon_truncates():
    env, _ = make([(3, 3)], horizon=4)
    flags = [env.step(np.array([1]))[3][0] for _ in range(4)]
    assert flags == [False, False, False, True]


def test_random_starts_exclude_the_goal_and_puddles():
    env = GridVectorEnv(np.repeat([0, 1], 2000), 25, seed=1)
    env.reset()
    assert FREE[env.pos[:, 0], env.pos[:, 1]].all()
    for t in (0, 1):
        assert not (env.pos[env.task_ids == t] == GOALS[t]).all(-1).any()
    assert len({tuple(p) for p in env.pos[env.task_ids == 0]}) == 108


def test_bfs_expert_is_optimal_from_every_start():
    suite = Grid2()
    n, options = suite.reset_options_all_starts()
    env = suite.make_env(n, seed=0)
    task = torch.as_tensor(env.task_ids)
    ctx = torch.nn.functional.one_hot(task, 2).float()
    batch = collect(env, suite.expert(), ctx, horizon=25, terminal="absorbing",
                    deterministic=False, generator=torch.Generator().manual_seed(0), options=options)
    cells = options["start_cells"]
    shortest = DIST[task.numpy(), cells[:, 0], cells[:, 1]]
    assert batch.success.all()
    assert (batch.length.numpy() == shortest).all()


def test_expert_breaks_ties_with_the_generator():
    expert = Grid2().expert()
    obs = torch.full((400, 2), 0.5)  # (5, 5): for goal (0, 0), -x and -y are both optimal
    ctx = torch.eye(2)[[0] * 400]
    a1 = expert.act(obs, ctx, deterministic=False, generator=torch.Generator().manual_seed(3))
    a2 = expert.act(obs, ctx, deterministic=False, generator=torch.Generator().manual_seed(3))
    assert torch.equal(a1, a2) and set(a1.tolist()) == {2, 3}


@pytest.mark.parametrize("layout", ["plus", "shifted"])
def test_tabular_form_agrees_with_the_dynamics(layout):
    from mtirl_tasks.grid2 import LAYOUTS

    tab, cells = tabular("onehot", layout)
    assert tab.next_state.shape == (2, 110, 4) and tab.obs.shape == (110, 121)
    assert Grid2(Grid2.Config(layout=layout)).tabular().obs.tobytes() == tab.obs.tobytes()
    absorbing = 109
    for task, goal in enumerate(GOALS):
        env = GridVectorEnv(np.full(109, task), 25, encoding="onehot", layout=layout)
        for a in range(4):
            obs, _ = env.reset(options={"start_cells": cells})
            _, r, term, _, info = env.step(np.full(109, a))
            want = np.where(term, absorbing, tab.index(_onehot(env.pos)))
            assert (tab.next_state[task, :109, a] == want).all()
            assert (tab.success[task, :109, a] == term).all()  # the step that ends it succeeds
            assert (tab.reward[task, :109, a] == r).all()
        assert (tab.next_state[task, absorbing] == absorbing).all()
        assert (tab.reward[task, absorbing] == 0).all()
        goal_state = tab.index(_onehot(np.array([goal])))[0]
        assert tab.start[task, goal_state] == 0 and tab.start[task].sum() == pytest.approx(1)
    assert not any(tuple(c) in LAYOUTS[layout] for c in cells.tolist())


def _onehot(cells):
    from mtirl_tasks.grid2 import to_obs

    return to_obs(cells, "onehot")


def test_shifted_layout_moves_every_wall_and_keeps_the_goals():
    from mtirl_tasks.grid2 import LAYOUTS, distances

    assert not set(LAYOUTS["plus"]) & set(LAYOUTS["shifted"])
    for goal in GOALS:
        d = distances(goal, "shifted")
        assert d[goal] == 0 and 0 < d.max() <= 20  # every free cell reachable within the horizon
    suite = Grid2()
    variants = suite.transfer_variants()
    assert list(variants) == ["shifted"] and variants["shifted"].config.layout == "shifted"
    from mtirl.testing import check_suite

    class Shifted(Grid2):
        def __init__(self, config=None):
            super().__init__(config or Grid2.Config(layout="shifted"))

    assert all(c.ok for c in check_suite(Shifted, raise_on_failure=False))


def test_registered_as_single_gymnasium_environments():
    env = gym.make("mtirl/Grid2TopRight-v0")
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs) and obs.shape == (121,)  # the suite's default
    assert gym.make("mtirl/Grid2TopRight-v0", encoding="xy").observation_space.shape == (2,)
    _, r, term, trunc, _ = env.step(0)
    assert r in (0.0, 1.0) and isinstance(term, bool)
    check_env(env.unwrapped, skip_render_check=True)


def test_encodings_round_trip_to_cells():
    from mtirl_tasks.grid2 import to_cells, to_obs

    cells = FREE_CELLS_SAMPLE = np.array([(0, 0), (10, 10), (3, 7)])
    onehot = to_obs(FREE_CELLS_SAMPLE, "onehot")
    assert onehot.shape == (3, 121) and (onehot.sum(-1) == 1).all() and onehot[2, 3 * 11 + 7] == 1
    assert (to_cells(onehot) == cells).all() and (to_cells(to_obs(cells, "xy")) == cells).all()
    suite = Grid2()
    assert suite.config.encoding == "onehot" and suite.spec.obs_dim == 121
    env = suite.make_env(2, seed=0)
    obs, info = env.reset()
    assert (to_cells(obs) == info["position"]).all()
