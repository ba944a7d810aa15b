"""A short Meta-World run through the real runner and CLI: finite losses, distances, the top-down
scene and rendered frames in the recording, and gymnasium ids per task."""

import json
import math
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from rerun.chunk import RrdReader

from mtirl.runner import execute, resolve

SHORT = {"run.iterations": "2", "run.envs_per_task": "4", "run.eval_trials": "3",
         "run.eval_every": "1", "run.demos": "2", "run.render_every": "1", "suite.horizon": "15",
         "suite.render_size": "32", "suite.render_stride": "5"}


def entities(path: Path) -> set[str]:
    return {str(chunk.entity_path) for chunk in RrdReader(str(path)).stream()}


@pytest.mark.slow
def test_short_run_records_scene_distances_and_frames(tmp_path, monkeypatch):
    monkeypatch.setenv("MTIRL_CACHE", str(tmp_path / "cache"))
    spec = resolve("sgail", "mw-reach2", 0, SHORT)
    assert spec.run.success_bar == 0.95 and spec.run.envs_per_task == 4
    summary = execute(spec, tmp_path)
    assert summary["status"] == "complete"
    folder = tmp_path / "mw-reach2" / "sgail" / "seed0"
    rows = [json.loads(line) for line in (folder / "metrics.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in rows] == [0, 1]
    for row in rows:
        for key in ("disc/loss", "gen/value_loss", "gen/kl", "gen/entropy"):
            assert math.isfinite(row[key]), (key, row[key])
        for task in ("left", "right"):
            assert 0.0 <= row[f"eval/{task}/min_distance"] <= row[f"eval/{task}/final_distance"] < 1.0
    ent = entities(folder / "recording.rrd")
    assert "/rollouts/left/paths" in ent and "/rollouts/right/scene/targets" in ent
    assert "/eval/left/success" in ent and "/train/disc/loss" in ent
    probe = gym.make("mtirl/MwReach2Left-v0", render_mode="rgb_array", size=16)
    probe.reset(seed=0)
    renders = probe.render() is not None
    probe.close()
    if renders:
        assert "/render/left/iteration_0" in ent and "/render/right/iteration_1" in ent


def test_gymnasium_ids_per_task():
    # the module prefix imports the suite, which registers the ids
    for env_id, goal in (("mtirl_tasks.sawyer:mtirl/MwReach2Left-v0", (-0.3, 0.75, 0.2)),
                         ("mtirl/MwPush2Right-v0", (0.2, 0.8, 0.02)),
                         ("mtirl/MwMt10WindowClose-v0", None)):
        env = gym.make(env_id, horizon=5)
        obs, info = env.reset(seed=0)
        assert obs.shape == (36,) and obs.dtype == np.float32 and "position" in info
        if goal is not None:
            # push puts its goal at the puck's own height (it settles to 0.0194)
            np.testing.assert_allclose(env.unwrapped.goal, goal, atol=1e-3)
        for _ in range(5):
            obs, r, term, trunc, info = env.step(env.action_space.sample())
        assert trunc
        env.close()


def test_a_bad_jitter_is_one_line(tmp_path):
    """(`mtirl check mw-push2`'s checks are tests/contract/test_conformance.py's; the command
    itself is tested on grid2 in tests/e2e/test_cli.py.)"""
    bad = subprocess.run([sys.executable, "-m", "mtirl.cli", "run", "--algo", "sgail", "--suite",
                          "mw-push2", "--set", "suite.object_jitter=0.2", "--out", str(tmp_path)],
                         capture_output=True, text=True, timeout=300)
    assert bad.returncode != 0
    lines = [line for line in bad.stderr.strip().splitlines() if line.strip()]
    assert len(lines) == 1 and "loop forever" in lines[0], bad.stderr
    assert not any(tmp_path.iterdir())  # nothing written
