"""One writer per run folder: an advisory lock file holding the owner's pid.

The lock is ``<run folder>/.lock``, held with ``fcntl.flock`` for as long as the run writes the
folder. The operating system releases a flock when its process dies, however it dies, so a lock
file left behind by a killed run is stale by construction: the next run takes it over (and says
nothing, since nothing was lost). The pid written into the file only serves the message a second
writer gets.
"""

from __future__ import annotations

import fcntl
import os
from pathlib import Path
from types import TracebackType

from mtirl.errors import RunDirError

LOCK_NAME = ".lock"


class RunLockedError(RunDirError):
    """Another live process is writing this run folder."""


def _owner(path: Path) -> str:
    try:
        text = path.read_text().strip()
    except OSError:
        return "unknown"
    return text if text.isdigit() else "unknown"


class RunLock:
    """Context manager: hold ``<folder>/.lock`` or raise :class:`RunLockedError` at once."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.path = folder / LOCK_NAME
        self._fd: int | None = None

    def acquire(self) -> RunLock:
        self.folder.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise RunLockedError(
                f"{self.folder} is being written by another mtirl process (pid "
                f"{_owner(self.path)}); wait for it to finish or choose another --out") from None
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is None:
            return
        try:
            os.ftruncate(self._fd, 0)
            fcntl.flock(self._fd, fcntl.LOCK_UN)
        finally:
            os.close(self._fd)
            self._fd = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def __enter__(self) -> RunLock:
        return self.acquire()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.release()
