"""PointMaze suites: the cell geometry against gymnasium-robotics' own, goals absent from the
observation and fixed per task, the seeded start noise, termination on success, the shortest-path
expert, the value-map lattice, episode metrics and the demonstration cache key."""

import glob
import os
import tempfile

import gymnasium as gym
import numpy as np
import pytest
import torch
from mtirl_tasks.pointmaze import (
    LAYOUTS,
    Maze2,
    Maze4,
    MazeConfig,
    MazeTaskEnv,
    next_targets,
)

from mtirl.config import build_config
from mtirl.demos import demo_key
from mtirl.errors import ConfigError
from mtirl.testing import check_suite, expert_rollouts


def one_hot(task, n):
    return torch.nn.functional.one_hot(torch.as_tensor(task), n).to(torch.float32)


def maze_files():
    root = tempfile.gettempdir()
    return set(glob.glob(os.path.join(root, "ant_maze*.xml"))
               + glob.glob(os.path.join(root, "mtirl-maze-*")))


@pytest.mark.parametrize("name", ["maze2", "maze4"])
def test_cell_geometry_matches_gymnasium_robotics(name):
    env = MazeTaskEnv(0, name)
    try:
        maze, layout = env.env.maze, LAYOUTS[name]
        assert layout.shape == (maze.map_length, maze.map_width)
        rng = np.random.default_rng(0)
        for cell in np.argwhere(~layout.walls):
            np.testing.assert_allclose(layout.centre(cell), maze.cell_rowcol_to_xy(cell))
            xy = layout.centre(cell) + rng.uniform(-0.49, 0.49, 2)
            np.testing.assert_array_equal(layout.cell_of(xy), maze.cell_xy_to_rowcol(xy))
        for cell in np.argwhere(layout.walls):  # walls are the map's 1 cells
            assert maze.maze_map[cell[0]][cell[1]] == 1
    finally:
        env.close()


def test_goal_absent_from_observation_and_fixed_per_task():
    top, bottom = MazeTaskEnv(0, "maze2"), MazeTaskEnv(1, "maze2")
    try:
        for seed in (0, 1):
            a, _ = top.reset(seed=seed)
            b, _ = bottom.reset(seed=seed)
            assert a.shape == (4,) and a.dtype == np.float32
            np.testing.assert_array_equal(a, b)  # the same start for either goal: only c differs
            # the goal sits on its cell's centre (gymnasium-robotics' noise undone), every reset
            np.testing.assert_allclose(top.env.goal, (-1.0, 1.0))
            np.testing.assert_allclose(bottom.env.goal, (-1.0, -1.0))
            site = top.env.point_env.model.site_pos[top.env.target_site_id][:2]
            np.testing.assert_allclose(site, (-1.0, 1.0))  # the drawn target too
        for _ in range(5):
            top.step(np.array([0.5, 0.5]))
        np.testing.assert_allclose(top.env.goal, (-1.0, 1.0))
    finally:
        top.close()
        bottom.close()


def test_start_noise_is_seeded_and_bounded():
    env = MazeTaskEnv(0, "maze2")
    try:
        first = [env.reset(seed=s)[0] for s in (3, 4, 3)]
        np.testing.assert_array_equal(first[0], first[2])
        assert not np.array_equal(first[0], first[1])
        starts = np.array([env.reset(seed=s)[0] for s in range(40)])
        centre = LAYOUTS["maze2"].centre(np.array((2, 3)))
        assert np.all(np.abs(starts[:, :2] - centre) <= 0.25 + 1e-9)
        assert starts[:, :2].std(0).min() > 0.1  # uniform on +-0.25: std 0.144
        np.testing.assert_array_equal(starts[:, 2:], 0.0)  # at rest
    finally:
        env.close()
    still = MazeTaskEnv(0, "maze2", start_noise=0.0)
    try:
        a, _ = still.reset(seed=1)
        np.testing.assert_allclose(a[:2], LAYOUTS["maze2"].centre(np.array((2, 3))))
    finally:
        still.close()


def test_success_terminates_and_the_slot_is_not_stepped_again():
    suite = Maze2()
    env = suite.make_env(3, seed=0)
    expert = suite.expert()
    try:
        obs, _ = env.reset(seed=0)
        ctx = one_hot(env.task_ids, 2)
        ended = np.zeros(6, dtype=bool)
        for _ in range(150):
            act = expert.act(torch.as_tensor(obs), ctx, deterministic=True).numpy()
            obs, r, term, trunc, info = env.step(act)
            assert not ((term | trunc) & ended).any()
            np.testing.assert_array_equal(r[ended], 0.0)
            np.testing.assert_array_equal(term, info["success"] & ~ended)
            # the sparse reward is 1 exactly on the step that reaches the goal
            np.testing.assert_array_equal(r[~ended], term[~ended].astype(float))
            goals = suite.goals()[env.task_ids]
            dist = np.linalg.norm(info["position"] - goals, axis=-1)
            np.testing.assert_array_equal(term[~ended], dist[~ended] <= 0.45)
            ended |= term | trunc
        assert ended.all()
    finally:
        env.close()


def test_next_targets_follow_the_shortest_path():
    layout = LAYOUTS["maze2"]
    towards_top = next_targets(layout, (1, 1))
    # from the start (2, 3) the path to (1, 1) goes up to (1, 3); to (3, 1) down to (3, 3)
    np.testing.assert_allclose(towards_top[2, 3], layout.centre(np.array((1, 3))))
    np.testing.assert_allclose(next_targets(layout, (3, 1))[2, 3], layout.centre(np.array((3, 3))))
    np.testing.assert_allclose(towards_top[1, 1], layout.centre(np.array((1, 1))))  # the goal
    assert np.isnan(towards_top[layout.walls]).all()
    assert not np.isnan(towards_top[~layout.walls]).any()


def test_experts_solve_every_task_from_random_starts():
    two = expert_rollouts(Maze2(), 10, seed=1)
    assert two.success.all() and (two.length < 150).all()
    four = expert_rollouts(Maze4(), 10, seed=1)
    assert four.success.all() and (four.length < 300).all()
    # the far corner is the longest way (about 120 steps against about 85 for the nearest)
    mean = [four.length[four.task == t].float().mean().item() for t in range(4)]
    assert mean[3] == max(mean) and mean[0] == min(mean)


def test_value_map_lattice_masks_the_walls():
    suite = Maze2(MazeConfig(value_map_resolution=2))
    vm = suite.value_map()
    assert vm.mask.shape == (10, 10) and vm.obs.shape == (100, 4)
    np.testing.assert_array_equal(vm.obs[:, 2:], 0.0)  # at rest
    # row 0 is the top of the maze, column 0 its left side; the outer ring of cells is wall
    assert vm.obs[0, 1] > vm.obs[-1, 1] and vm.obs[0, 0] < vm.obs[9, 0]
    assert not vm.mask[:2].any() and not vm.mask[:, :2].any()
    free = ~LAYOUTS["maze2"].walls
    np.testing.assert_array_equal(vm.mask, np.kron(free, np.ones((2, 2), dtype=bool)))


def test_scene_has_every_wall_and_goal():
    suite = Maze4()
    scene = suite.scene()
    assert len(scene.obstacles) == int(LAYOUTS["maze4"].walls.sum())
    assert scene.bounds == (-4.0, -4.0, 4.0, 4.0)
    np.testing.assert_allclose(scene.targets, [(-2.5, 2.5), (2.5, 2.5), (-2.5, -2.5), (2.5, -2.5)])
    assert scene.target_radius == 0.45


def test_episode_metrics_measure_the_ball_to_its_goal():
    suite = Maze2()
    goals = suite.goals()
    positions = np.zeros((4, 2, 2))
    positions[:, 0] = goals[0] + [[2.0, 0], [1.0, 0], [0.3, 0], [0.5, 0]]
    positions[:, 1] = goals[1] + [0.3, 0.4]
    m = suite.episode_metrics(positions, np.array([3, 1]), np.array([0, 1]))
    np.testing.assert_allclose(m["final_distance"], [0.5, 0.5])
    np.testing.assert_allclose(m["min_distance"], [0.3, 0.5])


def test_bad_reward_type_is_refused():
    with pytest.raises(ConfigError, match="reward_type"):
        build_config(MazeConfig, {"reward_type": "shaped"})


def test_demonstration_key_holds_the_simulator_versions():
    import mujoco

    key = demo_key(Maze2(), 30, 0, "absorbing")
    assert key["versions"]["mujoco"] == mujoco.__version__
    assert "gymnasium-robotics" in key["versions"]


def test_gymnasium_ids_per_task():
    for env_id, goal in (("mtirl_tasks.pointmaze:mtirl/Maze2TopLeft-v0", (-1.0, 1.0)),
                         ("mtirl/Maze4BottomRight-v0", (2.5, -2.5))):
        env = gym.make(env_id, horizon=5)
        obs, info = env.reset(seed=0)
        assert obs.shape == (4,) and info["position"].shape == (2,)
        np.testing.assert_allclose(env.unwrapped.goal, goal)
        for _ in range(5):
            obs, r, term, trunc, info = env.step(env.action_space.sample())
        assert trunc
        env.close()


def test_conformance_checks_pass():
    for suite in (Maze2, Maze4):
        results = check_suite(suite, envs_per_task=2)
        assert results and all(c.ok for c in results)


def test_rendered_episode_frames():
    suite = Maze2(MazeConfig(horizon=12, render_size=32, render_stride=4))

    class Still:
        def act(self, obs, context, *, deterministic, generator=None):
            return torch.zeros(len(obs), 2)

    frames = suite.render(Still(), one_hot([0], 2), 0, seed=0)
    if frames is None:
        pytest.skip("no OpenGL on this machine")
    assert frames.shape == (4, 32, 32, 3) and frames.dtype == np.uint8
    assert frames.std() > 0


def test_no_maze_file_is_left_in_the_temporary_directory():
    before = maze_files()
    envs = [MazeTaskEnv(t, "maze4") for t in range(4)]
    for env in envs:
        env.close()
    frames = Maze2(MazeConfig(horizon=2, render_size=16)).render(
        type("Zero", (), {"act": lambda self, o, c, **k: torch.zeros(len(o), 2)})(),
        one_hot([1], 2), 1, seed=0)
    assert frames is None or len(frames) == 2  # the start and step 2
    assert maze_files() == before
