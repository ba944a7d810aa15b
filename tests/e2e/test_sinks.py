"""Sinks: a third-party sink found through the mtirl.sinks entry-point group receives exactly
what metrics.jsonl holds; a suite without positions trains, evaluates and records."""

import importlib.metadata as md
import json
import sys

import numpy as np
import pytest
from rerun.chunk import RrdReader

from mtirl import registry
from mtirl.errors import UnknownNameError
from mtirl.record import read_metrics
from mtirl.runner import execute, resolve

TINY = {"run.envs_per_task": "4", "run.eval_trials": "4", "run.eval_every": "2"}

SINK_MODULE = '''
from mtirl.plugin import Sink

RECEIVED = {"metrics": [], "timing": [], "rollouts": 0, "value_maps": 0, "closed": 0, "setup": None}


class MemorySink(Sink):
    def __init__(self, setup):
        super().__init__(setup)
        RECEIVED["setup"] = setup

    def metrics(self, step, row):
        RECEIVED["metrics"].append((step, dict(row)))

    def timing(self, step, row):
        RECEIVED["timing"].append((step, dict(row)))

    def rollouts(self, step, task, positions, lengths, success):
        RECEIVED["rollouts"] += 1

    def value_maps(self, step, values, mask):
        RECEIVED["value_maps"] += 1

    def close(self):
        RECEIVED["closed"] += 1
'''

POSITIONLESS_MODULE = '''
import numpy as np
from mtirl_tasks.grid2 import Grid2, GridVectorEnv


class NoPositionEnv(GridVectorEnv):
    def _info(self):
        return {"success": self.reached.copy()}


class Grid2NoScene(Grid2):
    """grid2 without a scene, value map or positions."""

    def make_env(self, envs_per_task, seed):
        return NoPositionEnv(np.repeat(np.arange(2), envs_per_task), self.config.horizon, seed,
                             self.config.encoding)

    def scene(self):
        return None

    def value_map(self):
        return None
'''


@pytest.fixture
def plugins(monkeypatch, tmp_path):
    (tmp_path / "memory_sink_mod.py").write_text(SINK_MODULE)
    (tmp_path / "positionless_mod.py").write_text(POSITIONLESS_MODULE)
    monkeypatch.syspath_prepend(str(tmp_path))
    real = registry._entry_points
    extra = {"mtirl.sinks": [md.EntryPoint("memory", "memory_sink_mod:MemorySink", "mtirl.sinks")],
             "mtirl.suites": [md.EntryPoint("grid2-noscene", "positionless_mod:Grid2NoScene",
                                            "mtirl.suites")]}
    monkeypatch.setattr(registry, "_entry_points", lambda group: real(group) + extra.get(group, []))
    yield
    for name in ("memory_sink_mod", "positionless_mod"):
        sys.modules.pop(name, None)


def test_a_registered_sink_receives_every_row(plugins, tmp_path):
    spec = resolve("sgail", "grid2", 0, TINY | {"run.sinks": "rerun,memory",
                                                 "run.value_map_every": "2"}, iterations=3)
    execute(spec, tmp_path / "out")
    import memory_sink_mod

    got = memory_sink_mod.RECEIVED
    folder = tmp_path / "out" / "grid2" / "sgail" / "seed0"
    rows = read_metrics(folder / "metrics.jsonl")
    assert [r for _, r in got["metrics"]] == rows
    assert [s for s, _ in got["metrics"]] == [0, 1, 2]
    assert [s for s, _ in got["timing"]] == [0, 1, 2] and "wall_time" in got["timing"][0][1]
    assert got["rollouts"] == 2 and got["value_maps"] == 2 and got["closed"] == 1
    assert got["setup"].config == json.loads((folder / "config.json").read_text())
    assert (folder / "recording.rrd").exists()  # rerun still on beside it


def test_an_unknown_sink_is_refused_before_running(tmp_path):
    with pytest.raises(UnknownNameError, match="unknown sink 'nope'"):
        resolve("sgail", "grid2", 0, {"run.sinks": "rerun,nope"})


def test_a_suite_without_positions_trains_evaluates_and_records(plugins, tmp_path):
    spec = resolve("sgail", "grid2-noscene", 0, TINY, iterations=3)
    summary = execute(spec, tmp_path)
    folder = tmp_path / "grid2-noscene" / "sgail" / "seed0"
    rows = read_metrics(folder / "metrics.jsonl")
    assert summary["status"] == "complete" and len(rows) == 3
    assert {"eval/bottom_left/success", "eval/top_right/success_all_starts"} <= set(rows[0])
    entities = {str(c.entity_path) for c in RrdReader(str(folder / "recording.rrd")).stream()}
    assert "/train/disc/loss" in entities and "/eval/top_right/success" in entities
    assert not any(e.startswith(("/rollouts", "/value")) for e in entities)
    assert np.isfinite([r["disc/loss"] for r in rows]).all()
    # the summary says whether the final evaluation is at the bar, as the last row shows it
    last = rows[-1]
    assert summary["final_at_bar"] == all(last[f"eval/{t}/success"] >= summary["success_bar"]
                                          for t in ("bottom_left", "top_right"))
    easy = execute(resolve("sgail", "grid2-noscene", 0, TINY | {"run.success_bar": "0"},
                           iterations=1), tmp_path / "easy")
    assert easy["final_at_bar"] is True


def register(monkeypatch, tmp_path, module: str, source: str, group: str, name: str,
             attr: str) -> None:
    """Write `source` as `module` on sys.path and register `module:attr` as `name` in the
    entry-point `group`, as an installed plugin package would (undone after the test)."""
    (tmp_path / f"{module}.py").write_text(source)
    monkeypatch.syspath_prepend(str(tmp_path))
    real = registry._entry_points
    extra = [md.EntryPoint(name, f"{module}:{attr}", group)]
    monkeypatch.setattr(registry, "_entry_points",
                        lambda g: real(g) + (extra if g == group else []))


BAD_SINKS = '''
from mtirl.plugin import Sink


class NoFrames(Sink):
    def frames(self, step, task, frames):
        raise ValueError("frames are not for me")


class NoResume(Sink):
    def __init__(self, setup):
        super().__init__(setup)
        if setup.resumed:
            raise RuntimeError("cannot append")
'''


def test_check_sink_passes_the_built_ins_and_fails_a_broken_sink(monkeypatch, tmp_path):
    from mtirl.testing import check_sink

    assert all(c.ok for c in check_sink("jsonl"))
    register(monkeypatch, tmp_path, "bad_sinks_mod", BAD_SINKS, "mtirl.sinks", "no-resume",
             "NoResume")
    import bad_sinks_mod

    try:
        frames = check_sink(bad_sinks_mod.NoFrames, raise_on_failure=False)
        assert not frames[0].ok and "frames are not for me" in frames[0].detail
        resume = check_sink("no-resume", raise_on_failure=False)
        assert not all(c.ok for c in resume)
        assert any("cannot append" in c.detail for c in resume if not c.ok)
    finally:
        sys.modules.pop("bad_sinks_mod", None)


MEASURE_MODULE = '''
from mtirl_tasks.grid2 import Grid2


class Count:
    def __init__(self, setup):
        self.setup = setup

    def on_iteration(self, state, algo, sink):
        if not self.setup.due(2, state.iteration):
            return {}
        return {f"eval/{t.name}/my_count": float(state.iteration + t.index)
                for t in self.setup.suite.spec.tasks} | {"mine/other": 1.0}


class Grid2Measured(Grid2):
    """grid2 with an evaluator of its own."""

    def evaluators(self, setup):
        return [Count(setup)]
'''


def test_a_plugin_evaluators_task_metrics_join_the_summary(monkeypatch, tmp_path):
    register(monkeypatch, tmp_path, "measured_mod", MEASURE_MODULE, "mtirl.suites",
             "grid2-measured", "Grid2Measured")
    try:
        spec = resolve("sgail", "grid2-measured", 0, TINY | {"run.sinks": ""}, iterations=4)
        summary = execute(spec, tmp_path / "out")
    finally:
        sys.modules.pop("measured_mod", None)
    assert summary["final"]["bottom_left"]["my_count"] == 3.0  # the last iteration, 3, is due
    assert summary["final"]["top_right"]["my_count"] == 4.0
    assert "success" in summary["final"]["top_right"]  # the built-ins' stay
    assert "other" not in summary["final"]["top_right"]  # not an eval/<task>/ key
    written = json.loads((tmp_path / "out/grid2-measured/sgail/seed0/summary.json").read_text())
    assert written["final"] == summary["final"]
