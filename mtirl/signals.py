"""SIGINT and SIGTERM as a flag a loop checks at its own boundaries (a run's iterations, a
matrix's cells) instead of an exception at an arbitrary line."""

from __future__ import annotations

import signal
import threading
from typing import Any


class StopFlag:
    """SIGINT/SIGTERM set a flag the loop checks after each iteration (``signum``: the first
    signal that came); a second SIGINT raises KeyboardInterrupt at once. A SIGTERM after the
    first signal changes nothing (a matrix asks its workers to stop with one, which may come
    beside the Ctrl-C that reached them through the process group). Handlers are installed
    only in the main thread."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self._old: dict[int, Any] = {}

    def __enter__(self) -> StopFlag:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum: int, frame: Any) -> None:
        if self.signum is None:
            self.signum = signum
        elif signum == signal.SIGINT:
            raise KeyboardInterrupt

    def __exit__(self, *exc: Any) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)
