"""A local matrix stops when told: SIGTERM or Ctrl-C checkpoints the running cells, starts no
new one, leaves no process behind and exits 143 or 130; the same command then finishes it."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

FAST = ["--set", "run.envs_per_task=4", "--set", "run.eval_trials=4",
        "--set", "run.eval_all_starts=false", "--set", "run.sinks=",
        "--set", "run.checkpoint_every=2"]


def matrix(out: Path, jobs: int) -> list[str]:
    return [sys.executable, "-m", "mtirl.cli", "matrix", "--algos", "sgail", "--suites", "grid2",
            "--seeds", "0-1", "--iterations", "16", "--jobs", str(jobs), "--out", str(out), *FAST]


def children(pid: int) -> set[int]:
    """Every descendant of `pid` (from /proc)."""
    kids: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            kids.setdefault(ppid, []).append(int(entry.name))
    out, todo = set(), [pid]
    while todo:
        for k in kids.get(todo.pop(), []):
            out.add(k)
            todo.append(k)
    return out


def alive(pid: int) -> bool:
    try:
        state = (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def wait_for_rows(path: Path, rows: int, proc: subprocess.Popen, timeout: float = 240) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if path.exists() and len(path.read_text().splitlines()) >= rows:
            return
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.1)
    raise AssertionError(f"{path} never reached {rows} rows")


@pytest.mark.slow
@pytest.mark.parametrize("jobs, sig, group, code", [
    (1, signal.SIGTERM, False, 143),
    (2, signal.SIGTERM, False, 143),
    (2, signal.SIGINT, True, 130),
])
def test_a_signal_stops_the_matrix_and_a_rerun_finishes_it(tmp_path, jobs, sig, group, code):
    proc = subprocess.Popen(matrix(tmp_path, jobs), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    wait_for_rows(tmp_path / "grid2/sgail/seed0/metrics.jsonl", 3, proc)
    workers = children(proc.pid)
    (os.killpg if group else os.kill)(proc.pid, sig)  # Ctrl-C reaches the whole group
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == code, err
    assert "Traceback" not in err and "interrupted" in err
    time.sleep(0.5)
    assert not [p for p in workers if alive(p)], "a worker outlived the matrix"
    summary = json.loads((tmp_path / "grid2/sgail/seed0/summary.json").read_text())
    assert summary["status"] == "interrupted"
    assert (tmp_path / "grid2/sgail/seed0/checkpoint.pt").exists()
    assert not (tmp_path / "grid2/sgail/seed1").exists() or jobs > 1  # one at a time: not begun
    again = subprocess.run(matrix(tmp_path, jobs), capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr
    for seed in range(2):
        folder = tmp_path / f"grid2/sgail/seed{seed}"
        assert json.loads((folder / "summary.json").read_text())["status"] == "complete"
        its = [json.loads(r)["iteration"] for r in (folder / "metrics.jsonl").read_text().splitlines()]
        assert its == list(range(16)) and not (folder / "error.txt").exists()
