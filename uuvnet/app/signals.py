"""Process lifetime: SIGTERM handled like Ctrl-C, and helper processes (pool workers, the
``rerun`` server) that end with the process that started them."""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
from collections.abc import Iterator

__all__ = [
    "end_with_parent",
    "sigterm_deferred",
    "sigterm_as_interrupt",
    "tie_child_to_parent",
]

#: ``prctl`` option that sends a signal to this process when its parent dies (Linux).
PR_SET_PDEATHSIG = 1
#: How often the portable watchdog looks whether the parent is still there (s).
WATCHDOG_PERIOD_S = 0.5


def _raise_interrupt(signum: int, frame: object) -> None:
    # once: a second SIGTERM must not break the clean-up the first one started
    signal.signal(signum, signal.SIG_IGN)
    raise KeyboardInterrupt(f"signal {signum}")


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """Within the block SIGTERM raises KeyboardInterrupt, so ``kill PID`` cleans up (stops
    workers, servers, writes what is done) exactly like Ctrl-C. Main thread only."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


@contextlib.contextmanager
def sigterm_deferred() -> Iterator[None]:
    """Within the block SIGTERM is only noted, and raised as KeyboardInterrupt when the
    block ends: for work that an exception would leave half done (a dask cluster whose
    workers are starting cannot be closed cleanly). Main thread only; no-op elsewhere."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending: list[int] = []

    def note(signum: int, frame: object) -> None:
        pending.append(signum)

    old = signal.signal(signal.SIGTERM, note)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)
    if pending and old is not signal.SIG_IGN:
        if callable(old):
            old(pending[0], None)  # the handler the block replaced (sigterm_as_interrupt)
        else:
            os.kill(os.getpid(), signal.SIGTERM)  # the default: end now, as it would have


def end_with_parent() -> None:
    """Make this (child) process end when its parent dies, even by SIGKILL: on Linux the
    kernel sends SIGKILL (``prctl(PR_SET_PDEATHSIG)``); elsewhere a daemon thread polls
    the parent id and exits when the process has been re-parented."""
    parent = os.getppid()
    if sys.platform.startswith("linux"):
        import ctypes

        try:
            libc = ctypes.CDLL(None, use_errno=True)
            if libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) == 0:
                if os.getppid() != parent:  # the parent died before prctl took effect
                    os._exit(1)
                return
        except (OSError, AttributeError):
            pass  # no prctl: fall back to the watchdog

    def watch() -> None:
        while not threading.Event().wait(WATCHDOG_PERIOD_S):
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="uuvnet-parent-watchdog", daemon=True).start()


def _set_parent_death_signal() -> None:
    """In a forked child before exec: SIGKILL me when my parent dies (survives exec)."""
    import ctypes

    ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)


def tie_child_to_parent() -> dict[str, object]:
    """``subprocess.Popen`` keyword arguments for a helper binary (the rerun server) that
    must not outlive this process even when it is SIGKILLed: its own process group (so
    ``stop`` can signal all of it) and, on Linux, a parent-death signal set before exec.
    The kernel sends it when the *thread* that started the child ends: start helpers
    from a thread that lives as long as they should."""
    kwargs: dict[str, object] = {"start_new_session": True}
    if sys.platform.startswith("linux"):
        kwargs["preexec_fn"] = _set_parent_death_signal
    return kwargs
