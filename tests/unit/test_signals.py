"""StopFlag: the first SIGINT or SIGTERM is noted, a second SIGINT interrupts at once, and a
SIGTERM after the first signal (a matrix's request to its workers, beside the Ctrl-C the
process group delivered) changes nothing."""

import os
import signal
import time

import pytest

from mtirl.signals import StopFlag


def _deliver(sig: int) -> None:
    os.kill(os.getpid(), sig)
    time.sleep(0.01)  # the handler runs in this (the main) thread at the next bytecode


def test_the_first_signal_is_kept_and_a_later_sigterm_changes_nothing() -> None:
    with StopFlag() as stop:
        _deliver(signal.SIGINT)
        _deliver(signal.SIGTERM)
        assert stop.signum == signal.SIGINT
    with StopFlag() as stop:
        _deliver(signal.SIGTERM)
        _deliver(signal.SIGTERM)
        assert stop.signum == signal.SIGTERM


def test_a_second_sigint_interrupts_at_once() -> None:
    with StopFlag() as stop, pytest.raises(KeyboardInterrupt):
        _deliver(signal.SIGTERM)
        assert stop.signum == signal.SIGTERM
        _deliver(signal.SIGINT)


def test_the_handlers_are_given_back() -> None:
    before = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    with StopFlag():
        pass
    assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)) == before
