"""``mtirl matrix --executor ray``: the same outcomes and files as the local pool, on a Ray started
for the matrix and on a real two-node cluster on loopback (both ways results travel)."""

import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from mtirl.cli import app
from mtirl.lock import RunLock
from mtirl.matrix import cell_dir, cells_of, load_matrix_file, parse_seeds, ray_cell, run_matrix
from mtirl.runner import Interrupted, execute, resolve

# one worker runs them all, one after another: each starts its own Ray (or a two-node cluster)
pytestmark = pytest.mark.xdist_group("ray")
runner = CliRunner()
SHORT = {"run.iterations": "3", "run.envs_per_task": "4", "run.eval_trials": "4",
         "run.checkpoint_every": "1"}
BAD = "grid2/bc-no-demos"
MATRIX = """
[matrix]
suites = ["grid2"]
seeds = "0-1"
set = {short}

[variants.bc]
algo = "bc"

[variants.sgail]
algo = "sgail"
"""
# fails at run time, on the worker: resolve() accepts any path, loading the file refuses it
FAILING = """
[variants.bc-no-demos]
algo = "bc"
set = { "run.demo_file" = "/nonexistent/demos.npz" }
"""


def _matrix_file(folder: Path, failing: bool) -> Path:
    short = "{ " + ", ".join(f'"{k}" = "{v}"' for k, v in SHORT.items()) + " }"
    path = folder / ("with-failing.toml" if failing else "m.toml")
    path.write_text(MATRIX.format(short=short) + (FAILING if failing else ""))
    return path


def _cells(path: Path):
    variants, suites, seeds, common = load_matrix_file(path)
    return cells_of(variants, suites, parse_seeds(seeds), common)


def _metrics(out: Path, cell) -> bytes:
    return (cell_dir(out, cell) / "metrics.jsonl").read_bytes()


def _index(out: Path) -> dict[str, dict]:
    return {e["dir"]: e for e in json.loads((out / "matrix.json").read_text())}


@pytest.fixture(scope="module")
def ray_auth(tmp_path_factory):
    """Ray, and a token of this module's own for Ray's token authentication (Ray >= 2.5x), so
    that nothing is read from or written to ~/.ray."""
    pytest.importorskip("ray", reason="Ray is not installed (pip install 'mtirl[ray]')")
    token = tmp_path_factory.mktemp("ray-auth") / "token"
    token.write_text(secrets.token_hex(32))
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("RAY_AUTH_TOKEN_PATH", str(token))
        mp.delenv("RAY_ADDRESS", raising=False)
        yield token


@pytest.fixture(scope="module")
def reference(tmp_path_factory, ray_auth):
    """The local pool's folders of the matrix's good cells (the test's demonstration cache)."""
    base = tmp_path_factory.getbasetemp()
    out = tmp_path_factory.mktemp("local-pool")
    cells = _cells(_matrix_file(out, failing=False))
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MTIRL_CACHE", str(base / "cache"))
        results = run_matrix(cells, out, jobs=1)
    assert {r["status"] for r in results} == {"complete"}
    return out, cells


def test_without_ray_the_ray_executor_is_a_one_line_error(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    result = runner.invoke(app, ["matrix", "--algos", "bc", "--executor", "ray",
                                 "--out", str(tmp_path / "m")], terminal_width=300)
    assert result.exit_code == 2, result.output
    assert result.output.strip().splitlines() == [
        "error: --executor ray needs Ray, which is not installed: pip install 'mtirl[ray]'"]
    assert not (tmp_path / "m").exists()


def test_ray_options_need_the_ray_executor(tmp_path):
    result = runner.invoke(app, ["matrix", "--algos", "bc", "--address", "127.0.0.1:1",
                                 "--out", str(tmp_path / "m")], terminal_width=300)
    assert result.exit_code == 2 and "--address go with --executor ray" in result.output


def test_a_worker_that_does_not_see_the_marker_runs_nothing(tmp_path):
    cell = _cells(_matrix_file(tmp_path, failing=False))[0]
    out = tmp_path / "m"
    out.mkdir()
    (out / ".ray-marker-x").write_text("another invocation's token")
    assert ray_cell(cell, str(out), (".ray-marker-x", "token"), None) == {"status": "not-shared"}
    assert sorted(p.name for p in out.iterdir()) == [".ray-marker-x"]


@pytest.mark.slow
def test_local_ray_gives_the_local_pools_files_isolates_a_failure_and_skips_on_rerun(
        tmp_path, ray_auth, reference):
    ref, good = reference
    out = tmp_path / "m"
    args = ["matrix", "--file", str(_matrix_file(tmp_path, failing=True)), "--executor", "ray",
            "--out", str(out)]
    result = runner.invoke(app, args, terminal_width=300)
    assert result.exit_code == 1, result.output
    assert f"failed {BAD}/seed0: MtirlError: demonstration file /nonexistent/demos.npz does " \
           "not exist" in result.output
    for cell in good:
        assert _metrics(out, cell) == _metrics(ref, cell), cell.label
    for seed in (0, 1):
        err = (out / BAD / f"seed{seed}" / "error.txt").read_text()
        assert err.startswith("MtirlError: demonstration file") and "Traceback" in err
    index = _index(out)
    assert {d: e["status"] for d, e in index.items()} == {
        **{f"grid2/{v}/seed{s}": "complete" for v in ("bc", "sgail") for s in (0, 1)},
        f"{BAD}/seed0": "failed", f"{BAD}/seed1": "failed"}
    assert not list(out.glob(".ray-marker-*"))  # the shared-folder marker is removed

    # the finished cells again: every one skipped by the driver, so no Ray is even started
    before = {c.label: (cell_dir(out, c) / "metrics.jsonl").stat().st_mtime_ns for c in good}
    again = runner.invoke(app, ["matrix", "--file", str(_matrix_file(tmp_path, failing=False)),
                                "--executor", "ray", "--out", str(out)], terminal_width=300)
    assert again.exit_code == 0, again.output
    assert "4/4 done (4 skipped)" in again.output, again.output
    assert {c.label: (cell_dir(out, c) / "metrics.jsonl").stat().st_mtime_ns for c in good} == before


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _ray_node(log: Path, *args: str) -> subprocess.Popen:
    """`ray start ... --block` in a session of its own: ending it ends its node."""
    ray = Path(sys.executable).with_name("ray")
    with log.open("w") as fh:
        return subprocess.Popen([str(ray), "start", "--num-cpus=1", "--disable-usage-stats",
                                 "--block", *args], stdout=fh, stderr=subprocess.STDOUT,
                                start_new_session=True)


def _wait_started(proc: subprocess.Popen, log: Path, timeout: float = 90) -> None:
    deadline = time.time() + timeout
    while "Ray runtime started" not in log.read_text():
        assert proc.poll() is None and time.time() < deadline, log.read_text()[-3000:]
        time.sleep(0.2)


def _stop(procs: list[subprocess.Popen]) -> None:
    for p in procs:
        if p.poll() is None:
            p.terminate()
    for p in procs:
        try:
            p.wait(timeout=30)
        except subprocess.TimeoutExpired:
            pass
        try:  # its own session: whatever of its node is left shares its group id
            os.killpg(p.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


@pytest.mark.slow
def test_two_node_cluster_copies_results_through_the_object_store_and_resumes(
        tmp_path, ray_auth, reference):
    ref, good = reference
    out = tmp_path / "m"
    by_label = {c.label: c for c in good}
    resumed, busy = by_label["grid2/sgail/seed0"], by_label["grid2/bc/seed1"]
    # an interrupted cell in the driver's folder: stopped by SIGINT after its first iteration
    spec = resolve(resumed.variant.algo, resumed.suite, resumed.seed, resumed.overrides)
    with pytest.raises(Interrupted):
        execute(spec.with_label(resumed.variant.name), out,
                progress=lambda it, row: signal.raise_signal(signal.SIGINT) if it == 0 else None)
    assert json.loads((cell_dir(out, resumed) / "summary.json").read_text())["status"] == "interrupted"

    port = _free_port()
    procs: list[subprocess.Popen] = []
    temp = tempfile.mkdtemp(prefix="mtirl-ray-")  # short: Ray's socket paths must fit 107 bytes
    try:
        head_log, node_log = tmp_path / "head.log", tmp_path / "node.log"
        procs.append(_ray_node(head_log, "--head", f"--port={port}", "--node-ip-address=127.0.0.1",
                               f"--temp-dir={temp}", "--include-dashboard=false"))
        _wait_started(procs[0], head_log)
        procs.append(_ray_node(node_log, f"--address=127.0.0.1:{port}",
                               "--node-ip-address=127.0.0.1"))
        _wait_started(procs[1], node_log)
        with RunLock(cell_dir(out, busy)):  # as another invocation running this cell would
            result = runner.invoke(app, [
                "matrix", "--file", str(_matrix_file(tmp_path, failing=False)), "--executor", "ray",
                "--address", f"127.0.0.1:{port}", "--transfer", "copy", "--cpus-per-run", "1",
                "--out", str(out)], terminal_width=300)
            assert result.exit_code == 0, result.output
            assert "1 running elsewhere" in result.output, result.output
            index = _index(out)
    finally:
        _stop(procs)
        shutil.rmtree(temp, ignore_errors=True)
    assert index["grid2/bc/seed1"]["status"] == "busy"
    assert sorted(p.name for p in cell_dir(out, busy).iterdir()) == [".lock"]
    for cell in good:
        if cell is not busy:
            assert _metrics(out, cell) == _metrics(ref, cell), cell.label
            summary = json.loads((cell_dir(out, cell) / "summary.json").read_text())
            assert summary["status"] == "complete" and index[str(cell_dir(out, cell).relative_to(out))][
                "status"] == "complete"
            assert summary["run_dir"] == str(cell_dir(out, cell).resolve())  # not the worker's
            names = sorted(p.name for p in cell_dir(out, cell).iterdir())
            # the resumed cell wrote a second recording segment beside the first one it was sent
            segment = ["recording.2.rrd"] if cell is resumed else []
            assert names == [".lock", "checkpoint.pt", "config.json", "metrics.jsonl",
                             *segment, "recording.rrd", "summary.json", "timing.jsonl"], names
    assert json.loads((cell_dir(out, resumed) / "summary.json").read_text())["recording_segments"] == 2


def test_an_address_nothing_listens_on_fails_in_one_line_within_seconds(tmp_path):
    pytest.importorskip("ray", reason="Ray is not installed (pip install 'mtirl[ray]')")
    with socket.socket() as probe:  # free a moment ago: nothing listens there
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    start = time.monotonic()
    done = subprocess.run([sys.executable, "-m", "mtirl.cli", "matrix", "--algos", "sgail",
                           "--iterations", "1", "--executor", "ray", "--address",
                           f"127.0.0.1:{port}", "--out", str(tmp_path)],
                          capture_output=True, text=True, timeout=120)
    assert time.monotonic() - start < 60
    assert done.returncode == 2, done.stderr
    lines = [ln for ln in done.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "could not reach the Ray cluster" in lines[0], done.stderr
