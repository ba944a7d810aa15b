"""Demonstrations through Minari datasets (the minari extra): an exported suite's demonstrations
train a run whose metrics equal, byte for byte, the run on the .npz they came from; a
goal-conditioned PointMaze dataset made with minari.DataCollector trains maze2 through the goal
map; bad datasets and settings get one line."""

from pathlib import Path

import numpy as np
import pytest
import torch
from helpers import assert_one_line, cli
from typer.testing import CliRunner

from mtirl.cli import app

minari = pytest.importorskip("minari")
runner = CliRunner()

SHORT = {"grid2": ["--iterations", "3", "--set", "run.envs_per_task=8", "--set", "run.eval_trials=4",
                   "--set", "run.eval_all_starts=false", "--set", "run.sinks="],
         "reacher2": ["--iterations", "2", "--set", "run.envs_per_task=4", "--set",
                      "run.eval_trials=4", "--set", "run.sinks=", "--set", "run.demos=4"]}


@pytest.fixture(autouse=True)
def _local_datasets(tmp_path, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))


@pytest.mark.parametrize("suite", ["grid2", "reacher2"])
def test_an_exported_dataset_trains_byte_identically_to_its_npz(tmp_path, suite):
    name = f"mtirl/{suite}-expert-v0"
    demos = [a for a in SHORT[suite] if a.startswith("run.demos")]
    sets = [x for d in demos for x in ("--set", d)]
    done = runner.invoke(app, ["demos", "--suite", suite, *sets, "--export-minari", name])
    assert done.exit_code == 0, done.output
    npz = [ln for ln in done.output.splitlines() if ln.startswith("demonstrations: ")][-1]
    npz = npz.removeprefix("demonstrations: ")
    assert name in minari.list_local_datasets()

    dataset = minari.load_dataset(name)
    meta = dataset.storage.metadata
    assert meta["algorithm_name"].startswith(f"{suite} expert")
    assert meta["ref_max_score"] > meta["ref_min_score"]
    assert "Tasks: 0 = " in meta["description"]
    episodes = list(dataset.iterate_episodes())
    n_tasks = 2
    per_task = int(demos[0].split("=")[1]) if demos else 30
    assert len(episodes) == n_tasks * per_task
    ep = episodes[0]
    assert len(ep.observations) == len(ep.actions) + 1
    assert ep.infos["task"].shape == (len(ep.observations),)
    assert ep.infos["context"].shape == (len(ep.observations), n_tasks)
    assert bool(ep.terminations[-1]) != bool(ep.truncations[-1])
    assert {int(e.infos["task"][0]) for e in episodes} == set(range(n_tasks))

    outs = {}
    for how, demo_file in (("npz", npz), ("minari", f"minari:{name}")):
        out = tmp_path / how
        done = runner.invoke(app, ["run", "--algo", "sgail", "--suite", suite, "--out", str(out),
                                   *SHORT[suite], "--set", f"run.demo_file={demo_file}"])
        assert done.exit_code == 0, done.output
        outs[how] = (out / suite / "sgail" / "seed0" / "metrics.jsonl").read_bytes()
    assert outs["npz"] == outs["minari"]
    assert len(outs["npz"].splitlines()) == int(SHORT[suite][1])


def test_exported_episodes_end_as_the_environment_ended_them():
    """grid2 terminates at the goal: the exported last observation is the goal cell (not the
    absorbing state's zeros), terminated; the round trip restores the absorbing padding."""
    from mtirl.minari_io import export_demos, load_minari
    from mtirl.runner import resolve_suite

    cls, run, cfg = resolve_suite("grid2", {}, {})
    suite = cls(cfg)
    export_demos(suite, "mtirl/g-v0", 3, 0, "absorbing")
    eps = list(minari.load_dataset("mtirl/g-v0").iterate_episodes())
    for ep in eps:
        assert ep.terminations[-1] and not ep.truncations[-1]
        assert ep.observations[-1].sum() > 0  # a real state
        assert ep.infos["success"][-1]
    back = load_minari("mtirl/g-v0", suite, "absorbing")
    n = int(back.length[0])
    assert back.absorbing[n:, 0].all() and back.valid[:, 0].all()
    assert torch.equal(back.obs[n, 0], torch.zeros(back.obs.shape[-1]))
    none = load_minari("mtirl/g-v0", suite, "none")
    assert none.done[n - 1, 0] and not none.valid[n:, 0].any()


def _pointmaze_dataset(name: str, xml_dir: Path) -> dict[str, int]:
    """A goal-conditioned dataset as D4RL's pointmaze ones are made: gymnasium-robotics'
    PointMaze_UMaze-v3 with dict observations (observation, achieved_goal, desired_goal), recorded
    by minari.DataCollector, driven by maze2's expert towards goal cells (1, 1) and (3, 1), plus
    episodes towards cell (1, 3), which is no maze2 task's goal. Returns the episodes per cell."""
    import gymnasium as gym
    import gymnasium_robotics
    from minari import DataCollector
    from mtirl_tasks.pointmaze import MazeExpert

    gym.register_envs(gymnasium_robotics)
    with _xml_in(xml_dir):  # gymnasium-robotics leaves the maze's XML in the temporary folder
        env = DataCollector(gym.make("PointMaze_UMaze-v3", continuing_task=False,
                                     max_episode_steps=150))
    expert = MazeExpert("maze2")
    counts = {}
    rng = torch.Generator().manual_seed(0)
    for k, (cell, task) in enumerate([((1, 1), 0), ((3, 1), 1)] * 3 + [((1, 3), None)] * 2):
        obs, _ = env.reset(seed=k, options={"goal_cell": np.array(cell),
                                            "reset_cell": np.array((2, 3))})
        for _ in range(150):
            if task is None:  # not an expert of any maze2 task
                action = (torch.rand(2, generator=rng) * 2 - 1).numpy()
            else:
                action = expert.act(torch.as_tensor(obs["observation"])[None],
                                    torch.nn.functional.one_hot(torch.tensor([task]), 2).float(),
                                    deterministic=True)[0].numpy()
            obs, _, term, trunc, _ = env.step(action)
            if term or trunc:
                break
        counts[cell] = counts.get(cell, 0) + 1
    env.create_dataset(dataset_id=name, algorithm_name="maze2 expert (test)",
                       author="mtirl tests", description="PointMaze U-maze, three goal cells")
    env.close()
    return counts


def _xml_in(folder: Path):
    import contextlib
    import tempfile

    @contextlib.contextmanager
    def ctx():
        folder.mkdir(exist_ok=True)
        old, tempfile.tempdir = tempfile.tempdir, str(folder)
        try:
            yield
        finally:
            tempfile.tempdir = old
    return ctx()


def _continuing_dataset(name: str, xml_dir: Path) -> int:
    """One episode of a continuing PointMaze task (the goal moves when reached, as in D4RL's
    datasets): maze2's expert reaches cell (1, 1), then random actions until step 120. Returns
    the step at which the goal moved."""
    import gymnasium as gym
    import gymnasium_robotics
    from minari import DataCollector
    from mtirl_tasks.pointmaze import MazeExpert

    gym.register_envs(gymnasium_robotics)
    with _xml_in(xml_dir):
        env = DataCollector(gym.make("PointMaze_UMaze-v3", continuing_task=True,
                                     reset_target=True, max_episode_steps=120))
    expert, rng = MazeExpert("maze2"), torch.Generator().manual_seed(1)
    obs, _ = env.reset(seed=3, options={"goal_cell": np.array((1, 1)),
                                        "reset_cell": np.array((2, 3))})
    first, moved = obs["desired_goal"].copy(), None
    for t in range(120):
        if moved is None:
            action = expert.act(torch.as_tensor(obs["observation"])[None],
                                torch.tensor([[1.0, 0.0]]), deterministic=True)[0].numpy()
        else:
            action = (torch.rand(2, generator=rng) * 2 - 1).numpy()
        obs, _, term, trunc, _ = env.step(action)
        if moved is None and not np.array_equal(obs["desired_goal"], first):
            moved = t + 1
        if term or trunc:
            break
    env.create_dataset(dataset_id=name, algorithm_name="maze2 expert, then random (test)",
                       author="mtirl tests", description="a continuing PointMaze episode")
    env.close()
    assert moved is not None, "the expert never reached the goal"
    return moved


def test_a_goal_conditioned_pointmaze_dataset_trains_maze2_through_the_goal_map(tmp_path):
    from mtirl.minari_io import load_minari
    from mtirl.runner import resolve_suite

    name = "pointmaze/umaze-test-v0"
    counts = _pointmaze_dataset(name, tmp_path / "xml")
    cls, run, cfg = resolve_suite("maze2", {}, {})
    suite = cls(cfg)
    demos = load_minari(name, suite, "absorbing", "goal")
    assert demos.n_episodes == counts[(1, 1)] + counts[(3, 1)]  # cell (1, 3) is left out
    assert demos.task.tolist() == [0, 1] * 3
    assert demos.success.all()  # no success info: terminated counts (the goal was reached)
    for i in range(demos.n_episodes):
        n = int(demos.length[i])
        assert n < suite.spec.horizon and demos.absorbing[n:, i].all()

    continuing = "pointmaze/umaze-continuing-test-v0"
    moved = _continuing_dataset(continuing, tmp_path / "xml")
    cut = load_minari(continuing, suite, "absorbing", "goal")
    assert cut.n_episodes == 1 and int(cut.length[0]) == moved  # the steps after chase another goal
    assert cut.task.tolist() == [0] and cut.absorbing[moved:, 0].all() and cut.success[0]

    one_task = load_minari(name, suite, "absorbing", "task=bottom_left")
    assert one_task.n_episodes == sum(counts.values()) and (one_task.task == 1).all()

    shown = runner.invoke(app, ["demos", "--suite", "maze2", "--set", f"run.demo_file=minari:{name}",
                                "--set", "run.demo_tasks=goal"])
    assert shown.exit_code == 0, shown.output
    assert "top_left" in shown.output and "Minari" in shown.output

    done = runner.invoke(app, ["run", "--algo", "bc", "--suite", "maze2", "--iterations", "3",
                               "--out", str(tmp_path), "--set", f"run.demo_file=minari:{name}",
                               "--set", "run.demo_tasks=goal", "--set", "run.eval_trials=4",
                               "--set", "run.sinks="])
    assert done.exit_code == 0, done.output
    assert (tmp_path / "maze2" / "bc" / "seed0" / "metrics.jsonl").read_text().count("\n") == 3


def test_bad_minari_input_is_one_line(tmp_path, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    run = ["run", "--iterations", "1", "--out", str(tmp_path / "runs"), "--set", "run.sinks="]
    assert_one_line(cli(*run, "--set", "run.demo_file=minari:nope/none-v0"), 2, "not among the local")
    assert_one_line(cli(*run, "--set", "run.demo_file=minari:bad name"), 2, "not a Minari dataset id")
    assert_one_line(cli(*run, "--set", "run.demo_tasks=goal"), 2, "Minari datasets only")
    assert runner.invoke(app, ["demos", "--suite", "grid2", "--set", "run.demos=2",
                               "--export-minari", "mtirl/g2-v0"]).exit_code == 0
    assert_one_line(cli("demos", "--suite", "grid2", "--set", "run.demos=2", "--export-minari",
                 "mtirl/g2-v0"), 2, "exists already")
    assert_one_line(cli(*run, "--suite", "reacher2", "--set", "run.demo_file=minari:mtirl/g2-v0"), 2,
             "observations have shape")
    assert_one_line(cli(*run, "--set", "run.demo_file=minari:mtirl/g2-v0", "--set",
                 "run.demo_tasks=task=nowhere"), 2, "no task 'nowhere'")
    assert_one_line(cli(*run, "--set", "run.demo_file=minari:mtirl/g2-v0", "--set",
                 "run.demo_tasks=goal"), 2, "desired_goal")
    assert not (tmp_path / "runs" / "grid2" / "sgail" / "seed0" / "metrics.jsonl").exists()
    assert Path(tmp_path / "minari" / "mtirl" / "g2-v0").is_dir()
