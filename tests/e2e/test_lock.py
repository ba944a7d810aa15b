"""One writer per run folder: a second ``mtirl run`` is refused while the first writes, and two
``mtirl matrix`` invocations on one folder share out the cells (real subprocesses)."""

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mtirl.lock import RunLock
from mtirl.matrix import Cell, Variant, cell_dir, run_cell, write_index
from mtirl.runner import execute, resolve

SHORT = {"run.envs_per_task": "4", "run.eval_trials": "4", "run.eval_every": "5",
         "run.eval_all_starts": "false", "run.checkpoint_every": "5"}
LONG_ITERS = 120  # the first run must outlast the second's start-up (a few seconds): 40
# iterations of these settings now train in about 3.7 s, which a loaded machine's start-up can
# outlast; 120 take about 11 s
CELL_ITERS = 20


@pytest.fixture
def warm_cache(tmp_path_factory):
    """Demonstrations cached before any subprocess starts, so none of them generates the file."""
    execute(resolve("bc", "grid2", 0, SHORT, iterations=1), tmp_path_factory.mktemp("warm"))


def _env() -> dict[str, str]:
    return {**os.environ, "COLUMNS": "200"}  # MTIRL_CACHE comes from the autouse fixture


def _sets(overrides: dict[str, str]) -> list[str]:
    return [arg for k, v in overrides.items() for arg in ("--set", f"{k}={v}")]


def _run(out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "mtirl.cli", "run", "--algo", "sgail", "--seed", "0",
            "--iterations", str(LONG_ITERS), "--out", str(out), *_sets(SHORT), *extra]


def _rows(path: Path) -> list[int]:
    return [json.loads(line)["iteration"] for line in path.read_text().splitlines()]


def test_second_writer_is_refused_with_one_line_and_the_first_run_completes(tmp_path, warm_cache):
    run = tmp_path / "grid2" / "sgail" / "seed0"
    first = subprocess.Popen(_run(tmp_path), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True, env=_env())
    try:
        deadline = time.time() + 120
        while time.time() < deadline and first.poll() is None:
            if (run / "metrics.jsonl").exists() and (run / "metrics.jsonl").read_text():
                break
            time.sleep(0.05)
        assert first.poll() is None, "the first run ended before the second could start"
        second = subprocess.run(_run(tmp_path, "--force"), capture_output=True, text=True,
                                timeout=120, env=_env())
        first_still_running = first.poll() is None
        _, first_err = first.communicate(timeout=300)
    finally:
        if first.poll() is None:
            first.kill()
    assert second.returncode == 2, f"the second writer was not refused: {second.stderr}"
    assert first_still_running, "the refusal came only after the first run had ended"
    lines = second.stderr.strip().splitlines()
    assert len(lines) == 1, second.stderr
    assert lines[0].startswith("error: ") and "being written by another mtirl process" in lines[0]
    assert f"(pid {first.pid})" in lines[0]
    assert first.returncode == 0, first_err
    summary = json.loads((run / "summary.json").read_text())
    assert summary["status"] == "complete" and summary["completed_iterations"] == LONG_ITERS
    assert _rows(run / "metrics.jsonl") == list(range(LONG_ITERS))
    assert json.loads((run / "config.json").read_text())["run"]["iterations"] == LONG_ITERS


# Runs the real CLI with `execute` wrapped to log, per invocation, every iteration it runs and
# every cell it found busy; with --jobs 1 the cells run in this process, so the wrapper sees them.
LAUNCHER = """
import sys
from pathlib import Path
import mtirl.runner as runner
from mtirl.lock import RunLockedError

log = Path(sys.argv.pop(1))
real = runner.execute

def write(line):
    with log.open("a") as fh:
        fh.write(line + "\\n")

def execute(spec, out, **kw):
    cell = f"{spec.suite}/{spec.name}/seed{spec.seed}"
    try:
        return real(spec, out, progress=lambda it, row: write(f"{cell} {it}"), **kw)
    except RunLockedError:
        write(f"{cell} busy")
        raise

runner.execute = execute
sys.argv[0] = "mtirl"
from mtirl.cli import main
main()
"""


def _read_log(path: Path) -> tuple[dict[str, list[int]], set[str]]:
    ran: dict[str, list[int]] = {}
    busy: set[str] = set()
    for line in path.read_text().splitlines() if path.exists() else []:
        cell, what = line.split()
        if what == "busy":
            busy.add(cell)
        else:
            ran.setdefault(cell, []).append(int(what))
    return ran, busy


def test_two_matrix_invocations_share_the_cells_and_never_run_one_twice(tmp_path, warm_cache):
    out = tmp_path / "m"
    logs = [tmp_path / "a.log", tmp_path / "b.log"]
    args = ["matrix", "--algos", "bc,sgail", "--suites", "grid2", "--seeds", "0-1", "--jobs", "1",
            "--out", str(out), *_sets({**SHORT, "run.iterations": str(CELL_ITERS)})]
    procs = [subprocess.Popen([sys.executable, "-c", LAUNCHER, str(log), *args],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env())
             for log in logs]
    try:
        done = [p.communicate(timeout=600) for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
    for p, (_, err) in zip(procs, done):
        assert p.returncode == 0, err
    (ran_a, busy_a), (ran_b, busy_b) = _read_log(logs[0]), _read_log(logs[1])
    cells = {f"grid2/{a}/seed{s}" for a in ("bc", "sgail") for s in (0, 1)}
    assert set(ran_a) | set(ran_b) == cells
    assert not set(ran_a) & set(ran_b), f"cells run by both: {sorted(set(ran_a) & set(ran_b))}"
    for cell in cells:
        assert (ran_a | ran_b)[cell] == list(range(CELL_ITERS)), cell
    # the invocations met: one found a cell the other was running (else nothing was shared)
    assert busy_a | busy_b
    assert not (busy_a & set(ran_a)) and not (busy_b & set(ran_b))
    for cell in cells:
        folder = out / cell
        assert _rows(folder / "metrics.jsonl") == list(range(CELL_ITERS)), cell
        assert json.loads((folder / "summary.json").read_text())["status"] == "complete"
        assert not (folder / "error.txt").exists(), (folder / "error.txt").read_text()
    index = json.loads((out / "matrix.json").read_text())
    assert sorted(e["dir"] for e in index) == sorted(cells)
    assert {e["status"] for e in index} == {"complete"}


CELL = Cell(Variant("bc", "bc"), "grid2", 0, {**SHORT, "run.iterations": "2"})


def test_a_locked_cell_is_busy_and_its_folder_is_left_alone(tmp_path, warm_cache):
    folder = cell_dir(tmp_path, CELL)
    with RunLock(folder):  # as another process's run would hold it
        result = run_cell(CELL, tmp_path)
    assert result["status"] == "busy"
    assert result["note"].startswith("running elsewhere: ") and f"pid {os.getpid()}" in result["note"]
    assert sorted(p.name for p in folder.iterdir()) == [".lock"]  # no error.txt, no config
    assert run_cell(CELL, tmp_path)["status"] == "complete"  # free again, it runs


def _index(out: Path) -> dict[str, dict]:
    return {e["dir"]: e for e in json.loads((out / "matrix.json").read_text())}


def test_busy_cells_never_overwrite_another_invocations_record(tmp_path):
    cells = [Cell(Variant("bc", "bc"), "grid2", s, {}) for s in range(3)]
    dirs = [str(cell_dir(tmp_path, c).relative_to(tmp_path)) for c in cells]
    # the other invocation's record: seed0 failed, seed1 and seed2 complete
    write_index(tmp_path, cells, [{"cell": cells[0].label, "status": "failed", "error": "boom"},
                                  {"cell": cells[1].label, "status": "complete"},
                                  {"cell": cells[2].label, "status": "complete"}])
    # seed0: let go without finishing (empty lock file); seed1: finished (summary says so);
    # seed2: its lock names a live process (this one), so it is still running elsewhere
    for cell, text in zip(cells, ("", "", f"{os.getpid()}\n")):
        cell_dir(tmp_path, cell).mkdir(parents=True)
        (cell_dir(tmp_path, cell) / ".lock").write_text(text)
    (cell_dir(tmp_path, cells[1]) / "summary.json").write_text(json.dumps({"status": "complete"}))
    write_index(tmp_path, cells, [{"cell": c.label, "status": "busy"} for c in cells])
    index = _index(tmp_path)
    assert (index[dirs[0]]["status"], index[dirs[0]]["error"]) == ("failed", "boom")
    assert index[dirs[1]]["status"] == "complete"
    assert (index[dirs[2]]["status"], index[dirs[2]]["note"]) == ("busy", "running elsewhere")
    assert not list(tmp_path.glob("matrix.json.*.tmp"))
