"""Garbage collection tuned for a run's object churn (measured: ``tools/bench.py --only gc``).

A run allocates many short-lived objects per tick (SimPy events, messages, readings)
while the long-lived set (agents, bodies, mailboxes, caches) is built before the first
tick. With CPython's default thresholds (700, 10, 10) the collector keeps re-scanning
that long-lived set: at 1000 UUVs it took 12-15 % of a run's wall time in our
measurements (``docs/findings.md``, performance). Freezing the objects alive after set-up
(:func:`gc.freeze`) takes them out of every scan, and a larger first threshold makes
collections rare; reference cycles are still collected, peak memory did not change.
"""

from __future__ import annotations

import gc
from collections.abc import Iterator
from contextlib import contextmanager

#: collector thresholds during a run (first generation: allocations between scans)
RUN_THRESHOLDS = (50_000, 20, 100)


@contextmanager
def tuned_gc(enabled: bool = True) -> Iterator[None]:
    """Within the block: objects alive now frozen, :data:`RUN_THRESHOLDS`; restored after."""
    if not enabled:
        yield
        return
    old = gc.get_threshold()
    # a full collection, although it scans every object of the process (tens of ms): with
    # the young generations only, the previous runs' cycles in a batch worker were frozen
    # with the new run's set-up and never freed (a worker's peak RSS 102 -> 228 MB)
    gc.collect()
    gc.freeze()
    gc.set_threshold(*RUN_THRESHOLDS)
    try:
        yield
    finally:
        gc.set_threshold(*old)
        gc.unfreeze()
