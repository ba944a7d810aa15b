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
    assert b.reward[:, 0].tolist() == [0, 1, 0, 0, 0]  # +1 on the step into the goal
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


def test_truncation_keeps_the_real_next_state_and_flat_pairs_it():
    # the environment's own limit (2 steps) is shorter than the padding horizon (5)
    env = GridVectorEnv(np.zeros(1), horizon=2)
    b = collect(env, Fixed(2), torch.eye(2)[[0]], horizon=5, terminal="absorbing",
                deterministic=True, generator=None, options={"start_cells": np.array([(3, 3)])})
    cell = b.obs[:, 0].numpy()  # (x, y) / 10 observations
    assert b.length.tolist() == [2] and b.valid[:, 0].tolist() == [True, True, False, False, False]
    assert not b.done.any()  # truncated, not done: bootstrapped from obs[2]
    np.testing.assert_allclose(cell[2], [0.1, 0.3])  # (1, 3), the state after two moves left
    steps = b.flat()
    assert len(steps) == 2
    np.testing.assert_allclose(steps.next_obs.numpy(), [[0.2, 0.3], [0.1, 0.3]])
    assert not steps.done.any() and not steps.next_absorbing.any()


def test_flat_gives_each_step_its_transition_in_every_terminal_mode():
    for mode, n, last_done in (("absorbing", 10, False), ("goal_row", 8, True), ("none", 7, True)):
        b = run(mode)
        s = b.flat()
        assert len(s) == n == int(b.valid.sum())
        # time-major: step (t, i) is followed in its episode by (t + 1, i)
        t, i = torch.nonzero(b.valid, as_tuple=True)
        assert torch.equal(s.next_obs, b.obs[t + 1, i]) and torch.equal(s.done, b.done[t, i])
        assert torch.equal(s.next_absorbing, b.absorbing[t + 1, i])
        slot0 = i == 0
        assert bool(s.done[slot0][-1]) == last_done


class Remembers(Fixed):
    """A policy that keeps every observation batch it was handed."""

    def __init__(self, action):
        super().__init__(action)
        self.seen = []

    def act(self, obs, context, *, deterministic, generator=None):
        self.seen.append(obs)
        return super().act(obs, context, deterministic=deterministic, generator=generator)


def test_the_batch_has_its_dtypes_and_what_the_policy_saw_stays_as_it_saw_it():
    env = GridVectorEnv(np.zeros(2), 5)
    policy = Remembers(2)
    ends = {}
    b = collect(env, policy, torch.eye(2)[[0, 0]], horizon=5, terminal="absorbing",
                deterministic=True, generator=None, ends=ends,
                options={"start_cells": np.array([(2, 0), (3, 3)])})
    assert (b.obs.dtype, b.actions.dtype, b.reward.dtype, b.length.dtype) == (
        torch.float32, torch.int64, torch.float32, torch.int64)
    assert {x.dtype for x in (b.valid, b.absorbing, b.done, b.success)} == {torch.bool}
    assert ends["terminated"].dtype == torch.bool and ends["terminated"].tolist() == [True, False]
    # each batch the policy was handed is the observation of its step, not a buffer that the
    # later steps overwrote
    for t, seen in enumerate(policy.seen):
        running = b.acted[t]
        assert torch.equal(seen[running], b.obs[t][running])
    assert not torch.equal(policy.seen[0][1], policy.seen[-1][1])
