"""Task families: a suite whose tasks are described by descriptors (reacher-ring: c = (cos, sin)
of the target angle) with held-out tasks evaluated as the training ones are, reported apart and
kept out of the bar; methods that cannot take a new task refused in one line (and marked
unsupported in a matrix); one-hot suites' contexts exactly as before."""

import json

import gymnasium as gym
import numpy as np
import pytest
import torch
from helpers import assert_one_line, cli
from mtirl_tasks.reacher2 import Reacher2
from mtirl_tasks.reacher_ring import ReacherRing, held_out_angles, train_angles
from mtirl_tasks.settings import ReacherRingConfig

from mtirl.api import SuiteSpec, TaskSpec
from mtirl.errors import ConfigError, MtirlError, UnsupportedError
from mtirl.record import read_tree
from mtirl.retrain import Retrain, check_compatible, execute_retrain, resolve_retrain
from mtirl.runner import algorithm_context, execute, resolve
from mtirl.testing import check_suite

BOX = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
SHORT = {"run.envs_per_task": "4", "run.eval_trials": "4", "run.eval_every": "2",
         "run.demos": "3", "suite.horizon": "12", "suite.render_size": "32",
         "run.render_every": "100"}


def spec(tasks, held=()):
    return SuiteSpec("s", tuple(tasks), BOX, BOX, 5, held_out=tuple(held))


def test_a_one_hot_suite_keeps_its_one_hot_context():
    s = spec([TaskSpec("a", 0, (1, 2, 3)), TaskSpec("b", 1, (1, 2, 3))])
    task = torch.tensor([1, 0, 1])
    assert not s.has_descriptors and s.context_dim == 2
    assert torch.equal(s.contexts(task), torch.nn.functional.one_hot(task, 2).to(torch.float32))


def test_descriptors_must_be_whole_and_held_out_tasks_need_them():
    with pytest.raises(ValueError, match="descriptor of one length"):
        spec([TaskSpec("a", 0, (1, 2, 3), (1.0, 0.0)), TaskSpec("b", 1, (1, 2, 3))])
    with pytest.raises(ValueError, match="one length"):
        spec([TaskSpec("a", 0, (1, 2, 3), (1.0, 0.0)), TaskSpec("b", 1, (1, 2, 3), (1.0,))])
    with pytest.raises(ValueError, match="held-out tasks need descriptors"):
        spec([TaskSpec("a", 0, (1, 2, 3))], [TaskSpec("h", 1, (1, 2, 3))])
    with pytest.raises(ValueError, match="repeat"):
        spec([TaskSpec("a", 0, (1, 2, 3), (1.0,))], [TaskSpec("a", 1, (1, 2, 3), (2.0,))])
    with pytest.raises(ValueError, match="index 0, expected 1"):
        spec([TaskSpec("a", 0, (1, 2, 3), (1.0,))], [TaskSpec("h", 0, (1, 2, 3), (2.0,))])
    s = spec([TaskSpec("a", 0, (1, 2, 3), (1.0, 0.0))], [TaskSpec("h", 1, (1, 2, 3), (0.0, 1.0))])
    assert s.context_dim == 2 and s.task("h").index == 1
    assert torch.equal(s.contexts(torch.tensor([1, 0])), torch.tensor([[0.0, 1.0], [1.0, 0.0]]))


@pytest.mark.parametrize("k", [2, 4, 8, 16])
def test_every_held_out_angle_lies_between_two_training_angles(k):
    train, held = train_angles(k, 360.0), held_out_angles(16)
    assert len(train) == k and len(held) == 16
    gaps = np.abs(((held[:, None] - train[None] + 180) % 360) - 180)
    assert gaps.min() > 1.0  # never a training angle
    assert (gaps.min(1) <= 180.0 / k + 1e-9).all()  # within half a spacing of one: interpolation
    suite = ReacherRing(ReacherRingConfig(train_tasks=k))
    assert [t.index for t in suite.spec.held_out] == list(range(k, k + 16))
    np.testing.assert_allclose(np.hypot(*suite.targets.T), 0.15)


def test_the_arm_starts_anywhere_on_the_circle():
    """reacher-ring's shoulder starts uniform on [-pi, pi): also in the 74.5-188 degrees that
    reacher2's [-3.0, 1.3] rad never starts in; reacher2 keeps its range."""
    env = ReacherRing(ReacherRingConfig(train_tasks=2, stepping="threads")).make_env(200, 0)
    try:
        obs, _ = env.reset(seed=0)
    finally:
        env.close()
    start = np.degrees(np.arctan2(obs[:, 2], obs[:, 0]))  # (cos q1, cos q2, sin q1, ...)
    assert start.min() < -170 and start.max() > 170
    never_in_reacher2 = (start % 360 > 74.5) & (start % 360 < 188.0)
    assert 0.2 < never_in_reacher2.mean() < 0.4  # a 113.5-degree arc of 360
    assert Reacher2().config.theta1_low == -3.0 and Reacher2().config.theta1_high == 1.3


def test_an_arc_puts_some_held_out_angles_outside_it():
    train = train_angles(4, 90.0)
    np.testing.assert_allclose(train, [-45.0, -15.0, 15.0, 45.0])
    held = held_out_angles(16)
    outside = np.abs(((held + 180) % 360) - 180) > 45.0
    assert 0 < outside.sum() < 16


def test_a_held_out_angle_equal_to_a_training_one_is_refused():
    with pytest.raises(ConfigError, match="also a held-out angle"):
        ReacherRing(ReacherRingConfig(train_tasks=2, held_out=1))  # both put one at 180


def test_check_suite_covers_held_out_tasks():
    checks = {c.name: c for c in check_suite("reacher-ring", raise_on_failure=False)}
    held = checks["descriptors name every task; held-out tasks reset, step and are reachable"]
    assert held.ok and "16 held-out tasks" in held.detail

    class Broken(ReacherRing):  # its held-out env runs the training tasks
        def make_held_out_env(self, envs_per_task, seed):
            return self.make_env(envs_per_task, seed)

    checks = {c.name: c for c in check_suite(Broken, raise_on_failure=False)}
    held = checks["descriptors name every task; held-out tasks reset, step and are reachable"]
    assert not held.ok and "task_ids" in held.detail


@pytest.fixture(scope="module")
def ring_runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("ring")
    with_held = execute(resolve("sgail", "reacher-ring", 0, SHORT | {"suite.train_tasks": "2"},
                                iterations=3), out / "held")
    without = execute(resolve("sgail", "reacher-ring", 0, SHORT | {"suite.train_tasks": "2",
                                                                     "suite.held_out": "0"},
                              iterations=3), out / "none")
    return out, with_held, without


def rows(path):
    return [json.loads(line) for line in path.read_text().splitlines()]


def test_held_out_tasks_are_evaluated_and_reported_apart(ring_runs):
    out, summary, _ = ring_runs
    names = [f"h{round(a):03d}" for a in held_out_angles(16)]
    assert set(summary["held_out"]) == set(names)
    assert set(summary["final"]) == {"t000", "t180"}
    last = rows(out / "held" / "reacher-ring" / "sgail" / "seed0" / "metrics.jsonl")[-1]
    for n in names:
        for q in ("success", "success_sampled", "return", "final_distance", "min_distance"):
            assert f"eval/{n}/{q}" in last
        assert summary["held_out"][n]["success"] == last[f"eval/{n}/success"]
    tree = read_tree(out / "held" / "reacher-ring" / "sgail" / "seed0" / "recording.rrd")
    tabs = {t.get("name"): t for t in tree["children"]}
    assert "held-out tasks" in tabs

    def views(node):
        return [node] if "children" not in node else [v for c in node["children"] for v in views(c)]

    held = {v["name"]: v for v in views(tabs["held-out tasks"])}
    assert held["held-out tasks: greedy success"]["contents"] == sorted(
        f"+ /eval/{n}/success" for n in names)
    overview = [c for v in views(tabs["overview"]) for c in v.get("contents", [])]
    assert not any(f"/eval/{n}/" in c for n in names for c in overview)  # drawn apart


def test_held_out_evaluation_leaves_the_training_tasks_numbers_alone(ring_runs):
    out, _, _ = ring_runs
    a = rows(out / "held" / "reacher-ring" / "sgail" / "seed0" / "metrics.jsonl")
    b = rows(out / "none" / "reacher-ring" / "sgail" / "seed0" / "metrics.jsonl")
    assert len(a) == len(b)
    for ra, rb in zip(a, b):
        assert {k: v for k, v in ra.items() if not k.startswith("eval/h")} == rb


def test_the_angle_sweep_places_targets_and_contexts_as_the_suite_does(ring_runs):
    """results/unseen-situations/angle_sweep.py rolls a run's policy out on angles of its own
    choosing; on the run's training angles it must give the same episodes as the suite's env."""
    import importlib.util
    from pathlib import Path

    from mtirl.rewards import load_run
    from mtirl.rollout import collect

    path = Path(__file__).parents[2] / "results" / "unseen-situations" / "angle_sweep.py"
    module_spec = importlib.util.spec_from_file_location("angle_sweep", path)
    sweep = importlib.util.module_from_spec(module_spec)
    module_spec.loader.exec_module(sweep)
    out, _, _ = ring_runs
    run_dir = out / "held" / "reacher-ring" / "sgail" / "seed0"
    run = load_run(run_dir, need_reward=False)
    mine, context = sweep.ring_env(run.suite, np.array([0.0, 180.0]), 5)
    env = run.suite.make_env(5, 11)
    task = torch.as_tensor(np.asarray(env.task_ids), dtype=torch.int64)
    np.testing.assert_array_equal(mine._targets, env._targets)
    torch.testing.assert_close(context, run.algo.context(task), rtol=0, atol=0)
    mine.close()
    got = sweep.sweep(str(run_dir), np.array([0.0, 180.0]), 5, 11)
    positions = []
    batch = collect(env, run.algo.policy(), run.algo.context(task), horizon=run.suite.spec.horizon,
                    terminal=run.run_spec.run.terminal, deterministic=True,
                    generator=torch.Generator().manual_seed(0), seed=11, positions=positions)
    env.close()
    pos = np.stack(positions)
    end = pos[np.minimum(batch.length.numpy(), pos.shape[0] - 1), np.arange(task.numel())]
    np.testing.assert_array_equal(got["policy"], batch.success.numpy().reshape(2, 5).sum(1))
    np.testing.assert_array_equal(got["end_radius"].ravel(), np.hypot(end[:, 0], end[:, 1]))
    np.testing.assert_array_equal(got["train"], [0.0, 180.0])
    # another angle is another context: the policy's fingertip ends elsewhere
    other = sweep.sweep(str(run_dir), np.array([90.0, 270.0]), 5, 11)
    assert not np.array_equal(other["end_angle"], got["end_angle"])


def test_a_method_that_cannot_take_a_new_task_is_refused_in_one_line(tmp_path):
    done = cli("run", "--algo", "airl", "--suite", "reacher-ring", "--iterations", "1",
               "--out", str(tmp_path))
    assert_one_line(done, 2, "airl", "descriptors")
    for algo in ("gail", "infogail"):  # the same refusal, before anything is written
        with pytest.raises(UnsupportedError, match=f"{algo} cannot run on reacher-ring"):
            execute(resolve(algo, "reacher-ring", 0, {}, iterations=1), tmp_path)
    assert not (tmp_path / "reacher-ring").exists()  # nothing was written


def test_a_matrix_marks_unsupported_cells_and_runs_the_rest(tmp_path):
    args = ["matrix", "--algos", "bc,airl", "--suites", "reacher-ring", "--seeds", "0",
            "--iterations", "1", "--out", str(tmp_path)]
    for key, value in SHORT.items():
        args += ["--set", f"{key}={value}"]
    done = cli(*args, "--set", "suite.train_tasks=2", "--set", "suite.held_out=2")
    assert done.returncode == 0, done.stderr
    assert "unsupported reacher-ring/airl/seed0" in done.stderr
    index = {e["algo"]: e["status"] for e in json.loads((tmp_path / "matrix.json").read_text())}
    assert index == {"bc": "complete", "airl": "unsupported"}
    assert not (tmp_path / "reacher-ring" / "airl").exists()


def test_named_angles_replace_the_evenly_spaced_ones():
    suite = ReacherRing(ReacherRingConfig(angles=(11.25, -90.0), held_out=0))
    assert [t.name for t in suite.spec.tasks] == ["t011", "t270"]
    np.testing.assert_allclose(suite.targets, 0.15 * np.array([
        [np.cos(np.deg2rad(11.25)), np.sin(np.deg2rad(11.25))], [0.0, -1.0]]), atol=1e-12)
    with pytest.raises(ConfigError, match="also a held-out angle"):
        ReacherRing(ReacherRingConfig(angles=(11.25,)))  # h011 is held out by default


def test_a_family_reward_is_retrained_on_an_angle_it_never_saw(ring_runs):
    """The retrain's tasks may differ from the source's when both are described by descriptors:
    the new angle's c is its (cos, sin), and the frozen reward is asked about it."""
    out, _, _ = ring_runs
    source = out / "none" / "reacher-ring" / "sgail" / "seed0"  # trained on 0 and 180 degrees
    run = {k: v for k, v in SHORT.items() if k.startswith("run.") and k != "run.demos"}
    spec = resolve_retrain(source, overrides={"suite.angles": "11.25", **run}, iterations=1,
                           out=out / "retrain")
    assert [t.name for t in spec.suite.spec.tasks] == ["t011"]
    algo = Retrain(algorithm_context(spec.run_spec, spec.suite), spec.run_spec.algo_config,
                   spec.source)
    rad = np.deg2rad(11.25)
    assert torch.allclose(algo.context(torch.tensor([0])),
                          torch.tensor([[np.cos(rad), np.sin(rad)]], dtype=torch.float32))
    summary = execute_retrain(spec)
    assert set(summary["final"]) == {"t011"} and summary["source_algo"] == "sgail"
    with pytest.raises(MtirlError, match="one-hot contexts"):
        check_compatible(spec.suite.spec, Reacher2().spec)


def test_maze_goals_holds_out_the_other_colour_of_the_checkerboard():
    from mtirl_tasks.pointmaze import GOAL_CELLS, LAYOUTS, MazeGoals

    suite = MazeGoals()
    train, held = GOAL_CELLS
    assert (len(train), len(held)) == (12, 13) and not set(train) & set(held)
    assert [t.name for t in suite.spec.tasks] == [f"t{r}{c}" for r, c in train]
    assert [t.name for t in suite.spec.held_out] == [f"h{r}{c}" for r, c in held]
    walls = LAYOUTS["maze-goals"].walls
    for r, c in held:  # between training cells: each free neighbour is one (or the start)
        near = [(r + dr, c + dc) for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1))
                if not walls[r + dr, c + dc]]
        assert near and all(x in train or x == (3, 3) for x in near)
    c = suite.spec.contexts(torch.arange(25))
    assert c.shape == (25, 2) and c.abs().max() < 1 and len(torch.unique(c, dim=0)) == 25
    np.testing.assert_allclose(4 * c.numpy(), LAYOUTS["maze-goals"].centre(np.array(train + held)),
                               atol=1e-6)
