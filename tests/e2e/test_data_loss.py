"""Nothing lost, nothing written outside the output folder: a matrix leaves a differing cell
alone, variant names stay inside --out, a folder of run files without config.json is refused,
compare does not overwrite a file, resume refuses lost rows, and a full disk ends a run with one
line and its last checkpoint whole."""

import errno
import json
import os
import time
from pathlib import Path

import pytest
import torch
from typer.testing import CliRunner

from mtirl.cli import app
from mtirl.runner import load_checkpoint

runner = CliRunner()
FAST = ["--set", "run.envs_per_task=4", "--set", "run.eval_trials=4",
        "--set", "run.eval_all_starts=false", "--set", "run.sinks="]
RUN = Path("grid2/sgail/seed0")


def snapshot(folder: Path) -> dict[str, bytes]:
    """Every file below `folder` (the lock file aside) and its bytes."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file() and p.name != ".lock"}


def one_line_error(result, code: int) -> str:
    assert result.exit_code == code, result.output
    assert "Traceback" not in result.output
    lines = [ln for ln in result.output.splitlines() if ln.strip()]
    assert any(ln.startswith("error:") for ln in lines), result.output
    return result.output


def test_matrix_leaves_a_cell_of_another_configuration_alone(tmp_path):
    base = ["matrix", "--suites", "grid2", "--jobs", "1", "--out", str(tmp_path), *FAST]
    first = runner.invoke(app, [*base, "--algos", "sgail,gail", "--seeds", "0-1",
                                "--iterations", "3"])
    assert first.exit_code == 0, first.output
    before = snapshot(tmp_path / "grid2/sgail/seed0")
    again = runner.invoke(app, [*base, "--algos", "sgail", "--seeds", "0", "--iterations", "2"])
    assert again.exit_code == 2, again.output
    assert "left alone" in again.output and "--force" in again.output
    assert "run.iterations: 3 -> 2" in again.output  # the note names what differs
    assert snapshot(tmp_path / "grid2/sgail/seed0") == before  # the 3-iteration run is whole
    index = {e["dir"]: e for e in json.loads((tmp_path / "matrix.json").read_text())}
    assert index["grid2/sgail/seed0"]["status"] == "complete"
    forced = runner.invoke(app, [*base, "--algos", "sgail", "--seeds", "0", "--iterations", "2",
                                 "--force"])
    assert forced.exit_code == 0, forced.output
    rows = (tmp_path / RUN / "metrics.jsonl").read_text().splitlines()
    assert len(rows) == 2


@pytest.mark.parametrize("name", ["../../../escaped", "/abs/path", "a/b", "..", ".hidden"])
def test_variant_names_are_one_safe_folder_name(tmp_path, name):
    victim = tmp_path / "victim"
    victim.mkdir()
    (victim / "metrics.jsonl").write_text('{"iteration": 0}\n')
    name = name.replace("/abs/path", str(victim))
    spec = tmp_path / "m.toml"
    spec.write_text(f'[matrix]\nsuites = ["grid2"]\n\n[variants."{name}"]\nalgo = "sgail"\n')
    out = tmp_path / "deep" / "er" / "out"
    result = runner.invoke(app, ["matrix", "--file", str(spec), "--out", str(out), "--jobs", "1",
                                 "--iterations", "1", *FAST])
    assert "not a safe folder name" in one_line_error(result, 2)
    assert not out.exists() and not (tmp_path / "escaped").exists()
    assert (victim / "metrics.jsonl").read_text() == '{"iteration": 0}\n'


def test_a_folder_of_run_files_without_config_is_refused(tmp_path):
    folder = tmp_path / RUN
    folder.mkdir(parents=True)
    for name in ("metrics.jsonl", "checkpoint.pt", "recording.rrd"):
        (folder / name).write_bytes(b"precious " + name.encode())
    before = snapshot(folder)
    args = ["run", "--algo", "sgail", "--suite", "grid2", "--iterations", "1", "--out",
            str(tmp_path), *FAST]
    assert "without a config.json" in one_line_error(runner.invoke(app, args), 2)
    assert snapshot(folder) == before
    assert runner.invoke(app, [*args, "--force"]).exit_code == 0


def test_compare_does_not_overwrite_a_file(tmp_path):
    run = runner.invoke(app, ["run", "--algo", "sgail", "--suite", "grid2", "--iterations", "1",
                              "--out", str(tmp_path / "m"), *FAST])
    assert run.exit_code == 0, run.output
    target = tmp_path / "notes.txt"
    target.write_text("my notes")
    result = runner.invoke(app, ["compare", str(tmp_path / "m"), "--out", str(target)])
    assert "exists" in one_line_error(result, 2)
    assert target.read_text() == "my notes"
    forced = runner.invoke(app, ["compare", str(tmp_path / "m"), "--out", str(target), "--force"])
    assert forced.exit_code == 0 and target.read_bytes()[:4] != b"my n"


def stop_after_checkpoint(monkeypatch, iteration: int) -> None:
    """Make the next run stop (Ctrl-C) right after writing its checkpoint at `iteration`."""
    import mtirl.runner

    real = mtirl.runner.save_checkpoint

    def save_then_stop(path, algo, state, generators):
        real(path, algo, state, generators)
        if state.iteration == iteration:
            raise KeyboardInterrupt

    monkeypatch.setattr(mtirl.runner, "save_checkpoint", save_then_stop)


@pytest.fixture()
def interrupted_run(tmp_path, monkeypatch):
    """A 5-iteration run stopped right after its checkpoint at iteration 3 (rows 0-2): the
    folder --resume finds after a kill."""
    args = ["run", "--algo", "sgail", "--suite", "grid2", "--iterations", "5", "--out",
            str(tmp_path), "--set", "run.checkpoint_every=3", *FAST]
    with monkeypatch.context() as m:
        stop_after_checkpoint(m, 3)
        assert runner.invoke(app, args).exit_code == 130
    folder = tmp_path / RUN
    assert load_checkpoint(folder / "checkpoint.pt")["loop"]["iteration"] == 3
    assert len((folder / "metrics.jsonl").read_text().splitlines()) == 3
    return args, folder


@pytest.mark.parametrize("damage", ["deleted", "corrupt middle row", "row missing"])
def test_resume_refuses_when_rows_are_lost(interrupted_run, damage):
    args, folder = interrupted_run
    metrics = folder / "metrics.jsonl"
    rows = metrics.read_text().splitlines()
    if damage == "deleted":
        metrics.unlink()
    elif damage == "corrupt middle row":
        metrics.write_text("\n".join([rows[0], rows[1][:20], rows[2]]) + "\n")
    else:
        metrics.write_text("\n".join([rows[0], rows[2]]) + "\n")
    before = snapshot(folder)
    result = runner.invoke(app, [*args, "--resume"])
    out = one_line_error(result, 2)
    assert "metrics.jsonl" in out and "--force" in out
    assert snapshot(folder) == before


def test_resume_still_cuts_a_torn_last_row(interrupted_run):
    args, folder = interrupted_run
    metrics = folder / "metrics.jsonl"
    metrics.write_text(metrics.read_text() + '{"iteration": 3, "env_st')  # killed mid-row
    result = runner.invoke(app, [*args, "--resume"])
    assert result.exit_code == 0, result.output
    its = [json.loads(r)["iteration"] for r in metrics.read_text().splitlines()]
    assert its == [0, 1, 2, 3, 4]


def test_a_full_disk_ends_the_run_with_one_line_and_the_checkpoint_whole(tmp_path, monkeypatch):
    """The disk fills up after the checkpoint of iteration 2: the run stops within seconds with
    exit code 1 and one line, the checkpoint of iteration 2 loads, summary.json is whole (or
    absent) and no temporary file is left."""
    real = os.statvfs
    calls = {"n": 0}

    class Full:
        f_bavail, f_frsize = 100, 4096  # 400 KiB

    def statvfs(path):
        calls["n"] += 1
        return Full() if calls["n"] > 3 else real(path)

    monkeypatch.setattr(os, "statvfs", statvfs)
    args = ["run", "--algo", "sgail", "--suite", "grid2", "--iterations", "8", "--out",
            str(tmp_path), "--set", "run.checkpoint_every=2", "--set", "run.envs_per_task=4",
            "--set", "run.eval_all_starts=false", "--set", "run.eval_trials=4"]
    start = time.perf_counter()
    result = runner.invoke(app, args)
    assert time.perf_counter() - start < 60
    out = one_line_error(result, 1)
    assert "No space left" in out or "left on the disk" in out
    folder = tmp_path / RUN
    assert load_checkpoint(folder / "checkpoint.pt")["loop"]["iteration"] == 2
    if (folder / "summary.json").exists():
        assert json.loads((folder / "summary.json").read_text())["status"] == "failed"
    assert not list(folder.glob("*.tmp")) and not list(folder.glob(".*.tmp"))


def _fill(folder: Path) -> None:
    """Write zeros into `folder` until its file system says it is full."""
    chunk = bytes(1 << 20)
    with open(folder / "filler", "wb", buffering=0) as fh:
        try:
            while True:
                fh.write(chunk)
        except OSError as exc:
            assert exc.errno == errno.ENOSPC, exc
    with open(folder / "filler2", "wb", buffering=0) as fh:  # the last partial MiB
        try:
            while True:
                fh.write(bytes(4096))
        except OSError:
            pass


def test_a_real_full_disk_stops_a_recording_run_in_one_line(tmpfs):
    """The same on a real file system (a 64 MiB tmpfs) filled up while a run with its Rerun
    recording is going, in a subprocess: exit 1 within a minute, one line, the last checkpoint
    loads, every metrics row is whole, summary.json is whole or absent, no temporary file."""
    import subprocess
    import sys

    fs = tmpfs(64)
    folder = fs / RUN
    proc = subprocess.Popen(
        [sys.executable, "-m", "mtirl.cli", "run", "--algo", "sgail", "--suite", "grid2",
         "--iterations", "5000", "--out", str(fs), "--set", "run.checkpoint_every=2",
         "--set", "run.envs_per_task=4", "--set", "run.eval_trials=4",
         "--set", "run.eval_all_starts=false"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 300
        while not ((folder / "checkpoint.pt").exists() and (folder / "metrics.jsonl").exists()
                   and len((folder / "metrics.jsonl").read_text().splitlines()) >= 4):
            assert proc.poll() is None, proc.stderr.read()
            assert time.monotonic() < deadline, "the run never wrote its first checkpoint"
            time.sleep(0.2)
        _fill(fs)
        filled = time.monotonic()
        _, err = proc.communicate(timeout=60)
        print(f"stopped {time.monotonic() - filled:.1f} s after the disk filled")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 1, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:"), err
    assert "No space left" in lines[0] or "left on the disk" in lines[0], lines[0]
    (fs / "filler").unlink()
    assert load_checkpoint(folder / "checkpoint.pt")["loop"]["iteration"] >= 2
    rows = [json.loads(r) for r in (folder / "metrics.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in rows] == list(range(len(rows)))
    if (folder / "summary.json").exists():
        assert json.loads((folder / "summary.json").read_text())["status"] == "failed"
    assert not [p.name for p in folder.iterdir() if p.name.endswith(".tmp")]


def test_a_failed_checkpoint_write_keeps_the_previous_one(tmp_path, monkeypatch):
    real = torch.save
    calls = {"n": 0}

    def save(obj, f, *a, **k):
        calls["n"] += 1
        if calls["n"] == 2:
            f.write(b"half a checkpoint")
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(obj, f, *a, **k)

    monkeypatch.setattr(torch, "save", save)
    args = ["run", "--algo", "sgail", "--suite", "grid2", "--iterations", "6", "--out",
            str(tmp_path), "--set", "run.checkpoint_every=2", *FAST]
    out = one_line_error(runner.invoke(app, args), 1)
    assert "No space left on device" in out
    folder = tmp_path / RUN
    assert load_checkpoint(folder / "checkpoint.pt")["loop"]["iteration"] == 2
    assert not [p.name for p in folder.iterdir() if p.name.endswith(".tmp")]
    assert json.loads((folder / "summary.json").read_text())["status"] == "failed"


def test_a_killed_segment_gets_its_end_back_on_resume(tmp_path, monkeypatch):
    """A segment cut before its end (as SIGKILL leaves it) is rewritten whole when the run
    resumes: `rerun rrd verify` passes on every segment afterwards."""
    import struct
    import subprocess

    from mtirl.record import has_end
    from mtirl.review import _rerun

    args = ["run", "--algo", "sgail", "--suite", "grid2", "--iterations", "4", "--out",
            str(tmp_path), "--set", "run.checkpoint_every=2", "--set", "run.envs_per_task=4",
            "--set", "run.eval_trials=4", "--set", "run.eval_all_starts=false"]
    with monkeypatch.context() as m:
        stop_after_checkpoint(m, 2)
        assert runner.invoke(app, args).exit_code == 130
    first = tmp_path / RUN / "recording.rrd"
    data = first.read_bytes()
    off = 12
    while struct.unpack_from("<Q", data, off)[0] != 0:  # up to the end-of-stream message
        off += 16 + struct.unpack_from("<QQ", data, off)[1]
    first.write_bytes(data[:off])
    assert not has_end(first)
    assert runner.invoke(app, [*args, "--resume"]).exit_code == 0
    for seg in sorted((tmp_path / RUN).glob("recording*.rrd")):
        assert has_end(seg), seg
        done = subprocess.run([*_rerun(), "rrd", "verify", str(seg)], capture_output=True,
                              text=True, timeout=120)
        assert done.returncode == 0, done.stderr


def test_name_gives_a_variant_its_own_folder(tmp_path):
    """A run with other --set values is refused in the plain run's folder (with --name named as
    the way out) and lands beside it under --name; a name must be one safe folder name."""
    base = ["run", "--algo", "sgail", "--suite", "grid2", "--iterations", "1", "--out",
            str(tmp_path), *FAST]
    assert runner.invoke(app, base).exit_code == 0
    before = snapshot(tmp_path / RUN)
    refused = runner.invoke(app, [*base, "--set", "beta=0"])
    assert refused.exit_code == 2 and "--name" in refused.output, refused.output
    named = runner.invoke(app, [*base, "--set", "beta=0", "--name", "sgail-beta0"])
    assert named.exit_code == 0, named.output
    config = json.loads((tmp_path / "grid2/sgail-beta0/seed0/config.json").read_text())
    assert config["label"] == "sgail-beta0" and config["algo"] == "sgail"
    assert snapshot(tmp_path / RUN) == before
    bad = runner.invoke(app, [*base, "--name", "../escaped"])
    assert bad.exit_code == 2 and "safe folder name" in bad.output
    assert not (tmp_path.parent / "escaped").exists()
