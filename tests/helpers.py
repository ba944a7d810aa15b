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
