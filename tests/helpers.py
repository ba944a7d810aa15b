"""Helpers shared by the end-to-end tests (importable as ``helpers``: pytest puts this folder,
the one with the root conftest.py, on sys.path)."""

import subprocess
import sys


def cli(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    """``mtirl ARGS`` in a fresh interpreter, its output captured as text."""
    return subprocess.run([sys.executable, "-m", "mtirl.cli", *args], capture_output=True,
                          text=True, timeout=timeout)


def assert_one_line(done: subprocess.CompletedProcess, code: int, *words: str) -> None:
    """`done` exited with `code` after one line on stderr, ``error: ...``, holding `words`."""
    assert done.returncode == code, done.stderr
    lines = [ln for ln in done.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:"), done.stderr
    for w in words:
        assert w in lines[0], lines[0]


def random_episode(env, steps: int, reset_seed: int) -> list:
    """Every array a vector env gives over `steps` uniform random actions in [-1, 1] (generator
    seed 0) after ``reset(seed=reset_seed)``: the reset's observation and positions, then each
    step's observation, reward, flags, positions and success. Two envs that step alike give equal
    lists."""
    import numpy as np

    rng = np.random.default_rng(0)
    obs, info = env.reset(seed=reset_seed)
    out = [obs, info["position"]]
    shape = (env.num_envs, env.single_action_space.shape[0])
    for _ in range(steps):
        obs, r, term, trunc, info = env.step(rng.uniform(-1, 1, shape).astype(np.float32))
        out += [obs, r, term, trunc, info["position"], info["success"]]
    return out
