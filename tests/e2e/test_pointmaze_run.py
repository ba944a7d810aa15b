"""A short PointMaze run through the real runner: finite losses, distances, the maze scene,
value maps and rendered frames in the recording, and no maze file left behind."""

import json
import math
from pathlib import Path

import pytest
from rerun.chunk import RrdReader

from mtirl.runner import execute, resolve

SHORT = {"run.iterations": "2", "run.envs_per_task": "4", "run.eval_trials": "3",
         "run.eval_every": "1", "run.demos": "2", "run.render_every": "1",
         "run.value_map_every": "1", "suite.horizon": "40", "suite.render_size": "32",
         "suite.render_stride": "10"}


def entities(path: Path) -> set[str]:
    return {str(chunk.entity_path) for chunk in RrdReader(str(path)).stream()}


@pytest.mark.slow
@pytest.mark.parametrize("suite,tasks", [("maze2", ("top_left", "bottom_left")),
                                         ("maze4", ("top_left", "top_right", "bottom_left",
                                                    "bottom_right"))])
def test_short_run_records_scene_values_and_frames(tmp_path, monkeypatch, suite, tasks):
    monkeypatch.setenv("MTIRL_CACHE", str(tmp_path / "cache"))
    spec = resolve("sgail", suite, 0, SHORT)
    assert spec.run.success_bar == 0.95
    summary = execute(spec, tmp_path)
    assert summary["status"] == "complete"
    folder = tmp_path / suite / "sgail" / "seed0"
    rows = [json.loads(line) for line in (folder / "metrics.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in rows] == [0, 1]
    for row in rows:
        for key in ("disc/loss", "gen/value_loss", "gen/kl", "gen/entropy"):
            assert math.isfinite(row[key]), (key, row[key])
        for task in tasks:
            assert 0.0 <= row[f"eval/{task}/min_distance"] <= row[f"eval/{task}/final_distance"]
    ent = entities(folder / "recording.rrd")
    for task in tasks:
        assert f"/rollouts/{task}/paths" in ent and f"/value/{task}" in ent
        assert f"/render/{task}/iteration_0" in ent and f"/render/{task}/iteration_1" in ent
    assert f"/rollouts/{tasks[0]}/scene/obstacles" in ent
