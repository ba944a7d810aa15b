"""Runs that survive faults: determinism, exact resume, signals (real subprocesses), bad files."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from mtirl_plugins.sgail import SGAIL
from mtirl_tasks.grid2 import Grid2
from rerun.chunk import RrdReader
from typer.testing import CliRunner

from mtirl.cli import app
from mtirl.demos import demo_path
from mtirl.record import read_metrics, segments
from mtirl.runner import Interrupted, execute, load_checkpoint, resolve

SHORT = {"run.envs_per_task": "8", "run.eval_every": "4", "run.checkpoint_every": "3"}
ITERS = 14
RUN = "grid2/sgail/seed0"


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The same run left alone: its metrics file is what every interrupted run must reproduce."""
    out = tmp_path_factory.mktemp("ref")
    execute(resolve("sgail", "grid2", 0, SHORT, iterations=ITERS), out)
    return (out / RUN / "metrics.jsonl").read_bytes()


def test_same_command_twice_gives_identical_metrics(tmp_path, reference):
    execute(resolve("sgail", "grid2", 0, SHORT, iterations=ITERS), tmp_path)
    assert (tmp_path / RUN / "metrics.jsonl").read_bytes() == reference
    assert len(reference.splitlines()) == ITERS


def test_interrupted_then_resumed_equals_left_alone(tmp_path, reference):
    spec = resolve("sgail", "grid2", 0, SHORT, iterations=ITERS)

    def stop_at_7(it, row):
        if it == 7:
            os.kill(os.getpid(), signal.SIGTERM)

    with pytest.raises(Interrupted) as info:
        execute(spec, tmp_path, progress=stop_at_7)
    assert info.value.exit_code == 143
    summary = json.loads((tmp_path / RUN / "summary.json").read_text())
    assert summary["status"] == "interrupted" and summary["completed_iterations"] == 8
    assert load_checkpoint(tmp_path / RUN / "checkpoint.pt")["loop"]["iteration"] == 8
    execute(spec, tmp_path, resume=True)
    assert (tmp_path / RUN / "metrics.jsonl").read_bytes() == reference
    assert json.loads((tmp_path / RUN / "summary.json").read_text())["status"] == "complete"


def _cli(out: Path, *extra: str) -> list[str]:
    args = [sys.executable, "-m", "mtirl.cli", "run", "--seed", "0", "--iterations", str(ITERS),
            "--out", str(out)]
    for k, v in SHORT.items():
        args += ["--set", f"{k}={v}"]
    return args + list(extra)


def _start_and_signal(out: Path, sig: int, after_rows: int) -> subprocess.CompletedProcess:
    proc = subprocess.Popen(_cli(out), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "COLUMNS": "200"})
    metrics = out / RUN / "metrics.jsonl"
    deadline = time.time() + 120
    while time.time() < deadline:
        if metrics.exists() and len(metrics.read_text().splitlines()) >= after_rows:
            break
        if proc.poll() is not None:
            break
        time.sleep(0.05)
    proc.send_signal(sig)
    stdout, stderr = proc.communicate(timeout=120)
    return subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)


@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_signal_stops_cleanly_and_resume_matches(tmp_path, reference, sig, code):
    done = _start_and_signal(tmp_path, sig, after_rows=4)
    assert done.returncode == code, done.stderr
    assert "checkpoint written" in done.stderr and "Traceback" not in done.stderr
    summary = json.loads((tmp_path / RUN / "summary.json").read_text())
    assert summary["status"] == "interrupted"
    ckpt = load_checkpoint(tmp_path / RUN / "checkpoint.pt")
    assert ckpt["loop"]["iteration"] == summary["completed_iterations"] < ITERS
    # the recording was flushed and closed: readable as it is
    assert sum(1 for _ in RrdReader(str(tmp_path / RUN / "recording.rrd")).stream()) > 0
    again = subprocess.run(_cli(tmp_path, "--resume"), capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert (tmp_path / RUN / "metrics.jsonl").read_bytes() == reference


@pytest.mark.filterwarnings("ignore:RRD file has no footer")
def test_sigkill_then_resume_continues_from_the_last_checkpoint(tmp_path, reference):
    done = _start_and_signal(tmp_path, signal.SIGKILL, after_rows=8)
    assert done.returncode == -signal.SIGKILL
    ckpt = load_checkpoint(tmp_path / RUN / "checkpoint.pt")
    assert ckpt["loop"]["iteration"] in (3, 6, 9, 12)
    again = subprocess.run(_cli(tmp_path, "--resume"), capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert (tmp_path / RUN / "metrics.jsonl").read_bytes() == reference
    segs = segments(tmp_path / RUN)
    assert [s.name for s in segs] == ["recording.rrd", "recording.2.rrd"]
    for seg in segs:  # every segment reads back (a torn tail is cut off on resume)
        assert sum(1 for _ in RrdReader(str(seg)).stream()) > 0


def test_numerical_fault_names_the_quantity_and_keeps_the_last_good_checkpoint(tmp_path, monkeypatch):
    real = SGAIL.update

    def update(self, expert, generated):
        metrics = real(self, expert, generated)
        if self.iteration == 8:
            metrics["disc/loss"] = float("nan")
        return metrics

    monkeypatch.setattr(SGAIL, "update", update)
    runner = CliRunner()
    args = ["run", "--seed", "0", "--iterations", str(ITERS), "--out", str(tmp_path)]
    for k, v in SHORT.items():
        args += ["--set", f"{k}={v}"]
    result = runner.invoke(app, args, terminal_width=200)
    assert result.exit_code == 1
    assert "disc/loss became nan at iteration 7" in result.output
    assert load_checkpoint(tmp_path / RUN / "checkpoint.pt")["loop"]["iteration"] == 6
    assert json.loads((tmp_path / RUN / "summary.json").read_text())["status"] == "failed"
    assert len(read_metrics(tmp_path / RUN / "metrics.jsonl")) == 7


@pytest.mark.parametrize("damage", ["garbage", "truncated", "bad_task_ids", "wrong_shape"])
def test_bad_demonstration_file_is_refused(tmp_path, damage, monkeypatch):
    monkeypatch.setenv("MTIRL_CACHE", str(tmp_path / "cache"))
    runner = CliRunner()
    args = ["run", "--iterations", "2", "--set", "run.demos=3", "--set", "run.envs_per_task=4",
            "--out", str(tmp_path / "out")]
    assert runner.invoke(app, args).exit_code == 0  # writes the cached demonstrations
    path = demo_path(Grid2(), 3, 0, "absorbing")
    if damage == "garbage":
        path.write_bytes(b"not a zip file at all")
    elif damage == "truncated":
        path.write_bytes(path.read_bytes()[:200])
    else:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
        if damage == "bad_task_ids":
            arrays["task"] = arrays["task"] + 5
        else:
            arrays["obs"] = arrays["obs"][..., :2].copy()
        with path.open("wb") as fh:
            np.savez(fh, **arrays)
    before = path.read_bytes()
    result = runner.invoke(app, args + ["--force"])
    assert result.exit_code == 2, result.output
    assert "demonstration file" in result.output and "Traceback" not in result.output
    assert path.read_bytes() == before, "the bad file is left for the user to inspect"


def test_resume_refuses_a_different_config(tmp_path):
    runner = CliRunner()
    base = ["run", "--iterations", "2", "--set", "run.envs_per_task=4", "--out", str(tmp_path)]
    assert runner.invoke(app, base).exit_code == 0
    before = (tmp_path / RUN / "metrics.jsonl").read_bytes()
    result = runner.invoke(app, base + ["--set", "beta=0.5", "--resume"])
    assert result.exit_code == 2 and "different config" in result.output
    result = runner.invoke(app, base + ["--set", "beta=0.5"])
    assert result.exit_code == 2 and "different config" in result.output
    assert (tmp_path / RUN / "metrics.jsonl").read_bytes() == before
    assert torch.load(tmp_path / RUN / "checkpoint.pt", weights_only=True)["loop"]["iteration"] == 2


def test_matrix_resumes_an_unfinished_cell(tmp_path, reference):
    from mtirl.matrix import Cell, Variant, run_matrix

    spec = resolve("sgail", "grid2", 0, SHORT, iterations=ITERS)

    def stop_at_4(it, row):
        if it == 4:
            os.kill(os.getpid(), signal.SIGTERM)

    with pytest.raises(Interrupted):
        execute(spec, tmp_path, progress=stop_at_4)
    cell = Cell(Variant("sgail", "sgail"), "grid2", 0, {**SHORT, "run.iterations": str(ITERS)})
    (result,) = run_matrix([cell], tmp_path, jobs=1)
    assert result["status"] == "complete"
    assert result["summary"]["recording_segments"] == 2  # continued, not restarted
    assert (tmp_path / RUN / "metrics.jsonl").read_bytes() == reference


@pytest.mark.parametrize("args, message", [
    (["--suite", "gridd"], "unknown suite 'gridd'. Did you mean "),
    (["--set", "run.demos=0"], "run.demos=0 is out of range"),
    (["--set", "run.envs_per_task=0"], "run.envs_per_task=0 is out of range"),
    (["--set", "generator.value_lr=-1"], "generator.value_lr=-1.0 is out of range"),
    (["--set", "beta=1.5"], "beta=1.5 is out of range"),
    (["--seed", "-1"], "seed must be in 0..4294967295, got -1"),
    (["--seed", "99999999999999999999"], "seed must be in 0..4294967295"),
    (["--set", "run.envs_per_task=100000000"], "lower run.envs_per_task or run.eval_trials"),
    (["--set", "run.eval_every=ten"], "run.eval_every='ten' is not an integer"),
    (["--set", "run.demo_file=/no/such/demos.npz"], "demonstration file /no/such/demos.npz does not exist"),
    (["--set", "run.demo_file=/tmp"], "demonstration file /tmp is a directory, not an .npz file"),
])
def test_bad_input_is_one_line_exit_2_and_writes_nothing(tmp_path, args, message):
    out = tmp_path / "out"
    result = CliRunner().invoke(app, ["run", "--iterations", "2", "--out", str(out), *args],
                                terminal_width=300)
    assert result.exit_code == 2, result.output
    assert message in result.output
    assert "Traceback" not in result.output and len(result.output.strip().splitlines()) == 1
    assert "delete" not in result.output  # never advice to delete what the user supplied
    assert not any(p.suffix in (".jsonl", ".pt", ".rrd") for p in out.rglob("*"))


def test_user_demonstration_file_is_used(tmp_path):
    runner = CliRunner()
    made = runner.invoke(app, ["demos", "--set", "run.demos=3"], terminal_width=300)
    path = made.output.split("demonstrations: ")[1].strip()
    result = runner.invoke(app, ["run", "--iterations", "2", "--set", "run.envs_per_task=4",
                                 "--set", f"run.demo_file={path}", "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    assert json.loads((tmp_path / RUN / "summary.json").read_text())["demos"] == path


def test_malformed_plugin_data_is_named(tmp_path, monkeypatch):
    from mtirl_tasks.grid2 import GridVectorEnv

    runner = CliRunner()
    args = ["run", "--iterations", "2", "--set", "run.envs_per_task=4", "--out", str(tmp_path)]
    monkeypatch.setattr(SGAIL, "update", lambda self, e, g: [1.0])
    result = runner.invoke(app, args, terminal_width=300)
    assert result.exit_code == 2
    assert "algorithm 'sgail' returned list from update()" in result.output
    monkeypatch.undo()
    real = GridVectorEnv.step
    monkeypatch.setattr(GridVectorEnv, "step",
                        lambda self, a: (real(self, a)[0][:, :1],) + real(self, a)[1:])
    result = runner.invoke(app, args + ["--force"], terminal_width=300)
    assert result.exit_code == 2
    assert "environment GridVectorEnv returned observations of shape" in result.output
