"""Short reacher2 runs through the real runner: finite losses, distances and recordings, with
rendering available and with it unavailable."""

import ctypes.util
import json
import math
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
from mtirl_tasks.reacher2 import Reacher2
from rerun.chunk import RrdReader

from mtirl.runner import execute, resolve

SHORT = {"run.iterations": "3", "run.envs_per_task": "4", "run.eval_trials": "3",
         "run.eval_every": "2", "run.demos": "3", "suite.horizon": "12",
         "suite.render_size": "32"}


def entities(path: Path) -> dict[str, list]:
    out: dict[str, list] = {}
    for chunk in RrdReader(str(path)).stream():
        out.setdefault(str(chunk.entity_path), []).append(chunk.to_record_batch())
    return out


def test_short_run_completes_with_finite_losses(tmp_path, monkeypatch):
    monkeypatch.setenv("MTIRL_CACHE", str(tmp_path / "cache"))
    spec = resolve("sgail", "reacher2", 0, SHORT)
    assert spec.run.success_bar == 0.95  # the suite's own bar: 38/40
    summary = execute(spec, tmp_path)
    assert summary["status"] == "complete"
    rows = [json.loads(line) for line in
            (tmp_path / "reacher2" / "sgail" / "seed0" / "metrics.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in rows] == [0, 1, 2]
    for row in rows:
        for key in ("disc/loss", "gen/value_loss", "gen/kl", "gen/entropy"):
            assert math.isfinite(row[key]), (key, row[key])
    last = rows[-1]
    for task in ("red", "blue"):
        assert 0.0 <= last[f"eval/{task}/min_distance"] <= last[f"eval/{task}/final_distance"] < 0.5
        assert last[f"eval/{task}/return"] < 0  # Reacher's reward is never positive
    assert summary["env_steps"] == 3 * 8 * 12
    ent = entities(tmp_path / "reacher2" / "sgail" / "seed0" / "recording.rrd")
    assert "/rollouts/red/paths" in ent and "/rollouts/blue/scene/targets" in ent
    assert "/eval/red/success" in ent and "/train/disc/loss" in ent


def test_recording_holds_rendered_episodes_when_opengl_works(tmp_path, monkeypatch):
    probe = Reacher2()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        frames = probe.render(probe.expert(), torch.tensor([[1.0, 0.0]]), 0, seed=0)
    if frames is None:
        pytest.skip("no OpenGL on this machine")
    assert frames.shape == (51, 240, 240, 3) and frames.dtype == np.uint8
    assert frames[0].std() > 0 and not np.array_equal(frames[0], frames[-1])  # the arm moved
    monkeypatch.setenv("MTIRL_CACHE", str(tmp_path / "cache"))
    execute(resolve("sgail", "reacher2", 0, SHORT), tmp_path)
    ent = entities(tmp_path / "reacher2" / "sgail" / "seed0" / "recording.rrd")
    last = int(SHORT["run.iterations"]) - 1
    for task in ("red", "blue"):
        for it in (0, last):  # iteration 0 and the last, each its own entity
            images = ent[f"/render/{task}/iteration_{it}"]
            assert sum(b.num_rows for b in images) == 13  # horizon + 1 frames
            assert any("EncodedImage" in name for name in images[0].schema.names)


def test_run_without_opengl_still_completes(tmp_path, monkeypatch):
    """Rendering raising (as with no EGL/OSMesa/GLFW) skips the images with one warning."""
    from mtirl_tasks import reacher2

    def no_gl(self):
        raise RuntimeError("no OpenGL context available")

    monkeypatch.setattr(reacher2.Reacher2Env, "render", no_gl)
    monkeypatch.setenv("MTIRL_CACHE", str(tmp_path / "cache"))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        summary = execute(resolve("sgail", "reacher2", 0, SHORT), tmp_path)
    assert summary["status"] == "complete"
    ours = [w for w in caught if "rendering unavailable" in str(w.message)]
    assert len(ours) == 1 and "no OpenGL context" in str(ours[0].message)
    ent = entities(tmp_path / "reacher2" / "sgail" / "seed0" / "recording.rrd")
    assert not any(e.startswith("/render") for e in ent) and "/rollouts/red/paths" in ent


@pytest.mark.skipif(ctypes.util.find_library("OSMesa") is not None,
                    reason="OSMesa is installed here; this test needs a machine without it")
def test_cli_run_with_an_unloadable_gl_backend(tmp_path):
    """MUJOCO_GL=osmesa without libOSMesa: with PyOpenGL 3 `import mujoco` fails, with
    PyOpenGL 4 the first OpenGL context does. Either way the run goes on without images, with
    one warning that names the backend and no traceback."""
    env = {k: v for k, v in os.environ.items() if k != "PYOPENGL_PLATFORM"}
    env |= {"MUJOCO_GL": "osmesa", "MTIRL_CACHE": str(tmp_path / "cache")}
    args = [sys.executable, "-m", "mtirl.cli", "run", "--algo", "sgail", "--suite", "reacher2",
            "--out", str(tmp_path)]
    for key, value in SHORT.items():
        args += ["--set", f"{key}={value}"]
    proc = subprocess.run(args, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "MUJOCO_GL=osmesa cannot load" in proc.stderr or "OSMesa" in proc.stderr
    assert proc.stderr.count("rendering unavailable") == 1
    assert "Traceback" not in proc.stderr
    ent = entities(tmp_path / "reacher2" / "sgail" / "seed0" / "recording.rrd")
    assert not any(e.startswith("/render") for e in ent)
