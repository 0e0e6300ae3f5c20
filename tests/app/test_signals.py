"""Process lifetime (uuvnet.app.signals): SIGTERM as Ctrl-C, once; SIGTERM deferred while
work that an exception would leave half done (a dask cluster starting) runs."""

from __future__ import annotations

import os
import signal
import threading

import pytest

from uuvnet.app.signals import sigterm_as_interrupt, sigterm_deferred

#: The handlers are installed in the main thread only (elsewhere SIGTERM would end pytest).
pytestmark = pytest.mark.skipif(
    threading.current_thread() is not threading.main_thread(), reason="main thread only"
)


def test_sigterm_is_an_interrupt_and_a_second_one_is_ignored() -> None:
    before = signal.getsignal(signal.SIGTERM)
    with sigterm_as_interrupt():
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGTERM)
        os.kill(os.getpid(), signal.SIGTERM)  # while cleaning up: no second interrupt
    assert signal.getsignal(signal.SIGTERM) == before  # the old handler back


def test_sigterm_waits_for_the_end_of_a_deferred_block() -> None:
    """Inside sigterm_deferred the signal is only noted: the block runs to its end and
    the interrupt comes after it; without the deferral it comes at once (the control)."""
    reached_end = []
    with sigterm_as_interrupt(), pytest.raises(KeyboardInterrupt), sigterm_deferred():
        os.kill(os.getpid(), signal.SIGTERM)
        for _ in range(1000):  # bytecode runs: a handler would have run by now
            pass
        reached_end.append(True)
    assert reached_end == [True]
    interrupted_at = []
    with sigterm_as_interrupt(), pytest.raises(KeyboardInterrupt):
        try:
            os.kill(os.getpid(), signal.SIGTERM)
            for _ in range(1000):
                pass
            reached_end.append(False)
        finally:
            interrupted_at.append(len(reached_end))
    assert reached_end == [True] and interrupted_at == [1]


def test_a_deferred_block_without_sigterm_raises_nothing() -> None:
    with sigterm_as_interrupt():
        with sigterm_deferred():
            pass
        assert signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL  # the interrupt back
