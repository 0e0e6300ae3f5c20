"""A live progress line for one run on a terminal: simulated time and UUVs arrived.

:class:`RunProgress` is an :class:`~uuvnet.core.observe.Observer`: the simulation calls it
on every tick, and it redraws at most once every :data:`REFRESH_S` wall seconds (a
clock read per tick otherwise), so it costs the run nothing measurable. It draws only
when its console is a terminal: in a log or a pipe it writes nothing.

>>> with run_progress(Console(stderr=True)) as bar:  # doctest: +SKIP
...     Simulation(sc, observers=bar.observers("paper seed 0", sc)).run()
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
from rich.console import Console
from rich.progress import Progress, TaskID, TextColumn, TimeElapsedColumn

from uuvnet.core.config import Scenario
from uuvnet.core.observe import Observer, RunSetup, UUVStatus

#: Wall seconds between two redraws of the line, at least.
REFRESH_S = 0.25


class RunProgress(Observer):
    """One run's line: ``t`` simulated (of the limit) and UUVs arrived, redrawn at most
    every ``refresh_s`` wall seconds and once more at the end."""

    def __init__(self, bar: Progress, task: TaskID, refresh_s: float = REFRESH_S) -> None:
        self.bar = bar
        self.task = task
        self.refresh_s = float(refresh_s)
        self.n = 0
        self._next = 0.0  # wall clock (monotonic) of the next redraw

    def on_setup(self, setup: RunSetup) -> None:
        self.n = int(setup.n_uuvs)
        self.bar.update(self.task, n=self.n, visible=True)
        self.bar.refresh()
        self._next = time.monotonic() + self.refresh_s

    def on_tick(
        self,
        t: float,
        positions: np.ndarray,
        status: np.ndarray,
        moving_sphere_centers: np.ndarray,
    ) -> None:
        now = time.monotonic()
        if now < self._next:
            return
        self._next = now + self.refresh_s
        arrived = int(np.count_nonzero(status == UUVStatus.ARRIVED))
        self.bar.update(self.task, completed=t, arrived=arrived)
        self.bar.refresh()

    def on_finish(self, result: Any) -> None:
        s = result.summary
        self.bar.update(self.task, completed=float(s["sim_time_s"]), arrived=int(s["n_arrived"]))
        self.bar.refresh()


class ProgressLines:
    """The live lines of one command (one per run), drawn on ``console`` only when it is
    a terminal."""

    def __init__(self, bar: Progress) -> None:
        self.bar = bar

    def observers(self, label: str, scenario: Scenario) -> list[Observer]:
        """The observers for a run called ``label`` (none when the lines are off)."""
        if self.bar.disable:
            return []
        task = self.bar.add_task(
            label, total=scenario.run.t_max_s, arrived=0, n=scenario.fleet.n_uuvs, visible=False
        )
        return [RunProgress(self.bar, task)]


@contextmanager
def run_progress(console: Console, enabled: bool = True) -> Iterator[ProgressLines]:
    """Progress lines on ``console`` while the block runs; off unless ``enabled`` and the
    console is a terminal (never a line in a log)."""
    bar = Progress(
        TextColumn("{task.description}"),
        TextColumn("t = {task.completed:.1f} s simulated (limit {task.total:g} s)"),
        TextColumn("{task.fields[arrived]}/{task.fields[n]} UUVs arrived"),
        TimeElapsedColumn(),
        console=console,
        auto_refresh=False,  # redrawn by the observer, from the simulation's thread
        disable=not (enabled and console.is_terminal),
    )
    with bar:
        yield ProgressLines(bar)
