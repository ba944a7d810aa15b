import fcntl
import os
import shutil
import tempfile

import pytest
import torch

# 60 iterations of the default S-GAIL config: it reaches the success bar around there (99% from
# every start at iteration 59 when the tests using it were written)
SGAIL_60 = ("sgail", "grid2", 0, {"run.eval_every": "59", "run.sinks": ""}, 60)
# two small iterations: a run folder with a checkpoint, for what needs no good reward
TINY = ("sgail", "grid2", 0, {"run.sinks": "", "run.envs_per_task": "8", "run.eval_trials": "4",
                              "run.eval_all_starts": "false"}, 2)


@pytest.fixture(autouse=True)
def _isolated_cache(tmp_path_factory, monkeypatch):
    """Demonstrations are cached in a per-session temporary folder, never in the user's home."""
    monkeypatch.setenv("MTIRL_CACHE", str(tmp_path_factory.getbasetemp() / "cache"))
    torch.set_num_threads(1)


def pytest_configure(config):
    os.environ.setdefault("MTIRL_CACHE", "")
    worker = os.environ.get("PYTEST_XDIST_WORKER")
    if worker:
        # each worker (pytest -n) its own temporary directory, its subprocesses' too: the tests
        # that check what a maze build leaves there must not see another worker's build
        path = tempfile.mkdtemp(prefix=f"mtirl-{worker}-")
        os.environ["TMPDIR"] = path
        tempfile.tempdir = None  # read TMPDIR again
        config.stash[_WORKER_TMP] = path


def pytest_unconfigure(config):
    path = config.stash.get(_WORKER_TMP, None)
    if path:
        shutil.rmtree(path, ignore_errors=True)


_WORKER_TMP = pytest.StashKey[str]()


def _shared_base(tmp_path_factory):
    """This session's temporary folder, shared by all workers under ``pytest -n`` (each worker
    has its own base folder inside it)."""
    base = tmp_path_factory.getbasetemp()
    return base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base


def _trained_run(tmp_path_factory, algo, suite, seed, overrides, iterations):
    """Train the run once per test session (once for all workers) and return its folder."""
    from mtirl.runner import execute, resolve, run_dir, stored_config

    base = _shared_base(tmp_path_factory)
    spec = resolve(algo, suite, seed, overrides, iterations=iterations)
    out = base / "shared-runs" / f"{algo}-{iterations}"
    path = run_dir(out, spec)
    out.mkdir(parents=True, exist_ok=True)
    with (out.parent / f"{out.name}.lock").open("w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # the first worker trains, the others wait and reuse
        if not ((path / "summary.json").exists() and stored_config(path) == spec.resolved()):
            with pytest.MonkeyPatch.context() as mp:  # the autouse cache fixture is per test
                mp.setenv("MTIRL_CACHE", str(base / "cache"))
                execute(spec, out, force=True)
    return path


@pytest.fixture(scope="session")
def sgail_run(tmp_path_factory):
    """An S-GAIL grid2 run good enough to reach the bar (60 iterations)."""
    return _trained_run(tmp_path_factory, *SGAIL_60)


@pytest.fixture(scope="session")
def tiny_run(tmp_path_factory):
    """A 2-iteration S-GAIL grid2 run: a folder with a checkpoint, no good reward."""
    return _trained_run(tmp_path_factory, *TINY)


@pytest.fixture(scope="session")
def tiny_args():
    """The (algo, suite, seed, overrides, iterations) of :func:`tiny_run`."""
    return TINY


@pytest.fixture(scope="session")
def trained_run(tmp_path_factory):
    """trained_run(algo, suite, seed, overrides, iterations) -> the folder of that run, trained
    once per session."""
    return lambda *args: _trained_run(tmp_path_factory, *args)


@pytest.fixture(scope="session", autouse=True)
def _no_maze_files_left():
    """gymnasium-robotics writes each maze it builds to the temporary directory; after the whole
    session none of those files (nor the suite's private folders for them) may remain."""
    import glob
    import tempfile

    def maze_files():
        root = tempfile.gettempdir()
        return set(glob.glob(os.path.join(root, "ant_maze*.xml"))
                   + glob.glob(os.path.join(root, "mtirl-maze-*")))

    before = maze_files()
    yield
    left = maze_files() - before
    assert not left, f"files left in the temporary directory: {sorted(left)}"


@pytest.fixture
def tmpfs(tmp_path):
    """A factory of small real file systems: ``tmpfs(size_mib, read_only=False)`` mounts a tmpfs
    in a new folder under tmp_path and returns that folder (unmounted after the test). Skips where
    mounting is not allowed (not root, or a container without the capability)."""
    import shutil
    import subprocess

    mounted = []

    def make(size_mib: int, read_only: bool = False):
        where = tmp_path / f"fs{len(mounted)}"
        where.mkdir()
        opts = f"size={size_mib}m" + (",ro" if read_only else "")
        if shutil.which("mount") is None or subprocess.run(
                ["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(where)],
                capture_output=True).returncode != 0:
            pytest.skip("cannot mount a tmpfs here (needs root and the mount capability)")
        mounted.append(where)
        return where

    yield make
    for where in reversed(mounted):
        subprocess.run(["umount", "-l", str(where)], capture_output=True)
