import numpy as np
import torch
from mtirl_tasks.grid2 import GridVectorEnv

from mtirl.rollout import collect


class Fixed:
    def __init__(self, action):
        self.action = action

    def act(self, obs, context, *, deterministic, generator=None):
        return torch.full((obs.shape[0],), self.action, dtype=torch.int64)


def run(mode, cells=((2, 0), (3, 3)), horizon=5):
    env = GridVectorEnv(np.zeros(len(cells)), horizon)
    ctx = torch.eye(2)[[0] * len(cells)]
    return collect(env, Fixed(2), ctx, horizon=horizon, terminal=mode, deterministic=True,
                   generator=None, options={"start_cells": np.array(cells)})


def test_absorbing_mode_pads_with_the_absorbing_state():
    b = run("absorbing")
    # slot 0 reaches (0, 0) after two steps; slot 1 never does
    assert b.length.tolist() == [2, 5] and b.success.tolist() == [True, False]
    assert b.valid.all() and not b.done.any()
    assert b.absorbing[:, 0].tolist() == [False, False, True, True, True, True]
    assert not b.absorbing[:, 1].any()
    assert b.acted[:, 0].tolist() == [True, True, False, False, False]
    assert (b.obs[2:, 0] == 0).all()
    assert b.reward[:, 0].tolist() == [-1, -1, 0, 0, 0]
    assert b.env_steps == 7


def test_goal_row_mode_adds_one_row_at_the_goal():
    b = run("goal_row")
    assert b.valid[:, 0].tolist() == [True, True, True, False, False]
    assert b.done[:, 0].tolist() == [False, False, True, False, False]
    assert torch.allclose(b.obs[2, 0], torch.tensor([0.0, 0.0]))
    assert not b.absorbing.any()


def test_none_mode_ends_at_the_goal():
    b = run("none")
    assert b.valid[:, 0].tolist() == [True, True, False, False, False]
    assert b.done[:, 0].tolist() == [False, True, False, False, False]
    # the unfinished episode bootstraps from its final state
    assert not b.done[:, 1].any() and torch.allclose(b.obs[5, 1], torch.tensor([0.0, 0.3]))
