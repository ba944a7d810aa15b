"""Files written whole or not at all: a temporary file beside the target, then a rename, so that
a reader (or a run resumed after a crash or a full disk) never sees half a file, and nothing of
the attempt stays behind when the write fails."""

from __future__ import annotations

import errno
import os
from collections.abc import Callable
from pathlib import Path
from typing import IO


def atomic_write(path: Path, write: Callable[[IO[bytes]], object]) -> None:
    """Write `path` by calling `write(fh)` on a temporary file beside it, then rename it over
    `path`; on any error the temporary file is removed and `path` is left as it was."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")  # two writers never share one
    try:
        with open(tmp, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write_text(path: Path, text: str) -> None:
    """:func:`atomic_write` of UTF-8 text."""
    atomic_write(path, lambda fh: fh.write(text.encode("utf-8")))


DISK_MARGIN = 32 * 1024 * 1024
"""Free bytes below which a run stops rather than record on (see :func:`check_free_space`)."""


def check_free_space(path: Path, margin: int = DISK_MARGIN) -> None:
    """Raise ``OSError(ENOSPC)`` when the file system of `path` has fewer than `margin` bytes
    free for an unprivileged writer.

    The Rerun recording is written by the SDK's own thread, which reports no write error: on a
    full disk its ``save`` and ``flush`` wait for ever. A run asks first, every iteration, and
    stops with one line while its files (the last checkpoint among them) are still whole."""
    try:
        st = os.statvfs(path)
    except OSError:
        return  # a file system that cannot say: nothing to judge by
    free = st.f_bavail * st.f_frsize
    if free < margin:
        raise OSError(errno.ENOSPC, f"only {free // 1024} KiB left on the disk (less than "
                      f"{margin // (1024 * 1024)} MiB); stopping before the recording's writer "
                      "blocks", str(path))
