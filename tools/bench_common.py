"""What both benchmark scripts share: the scale rule (a box and sphere count for N UUVs),
peak memory, a wall budget for a run, and the per-tick timer."""

from __future__ import annotations

import math
import resource
import sys
import time
from collections.abc import Callable
from typing import Any

#: The paper's obstacle density: 200^3 m^3 per 100 spheres.
M3_PER_SPHERE = 200.0**3 / 100


def box_for(n: int) -> tuple[float, int]:
    """Cube side (m) and sphere count for ``n`` UUVs at the paper's sphere density."""
    side = 200.0 * math.sqrt(max(n, 50) / 50.0)
    return round(side, 1), max(1, round(side**3 / M3_PER_SPHERE))


def scale_overrides(n: int, t_max: float | None) -> dict[str, Any]:
    side, spheres = box_for(n)
    ov: dict[str, Any] = {
        "fleet.n_uuvs": n,
        "workspace.size_m": [side, side, side],
        "obstacles.n_spheres": spheres,
    }
    if t_max is not None:
        ov["run.t_max_s"] = t_max
    return ov


def maxrss_mb(who: int = resource.RUSAGE_SELF) -> float:
    """Peak resident set size in MB (Linux reports kB, macOS bytes)."""
    r = resource.getrusage(who).ru_maxrss
    return r / (1024.0 * 1024.0) if sys.platform == "darwin" else r / 1024.0


class BudgetExceeded(Exception):
    """Raised from inside a tick when a case has used its wall-clock budget."""


class TickTimer:
    """Wraps ``world.tick`` (on the instance) and every tick hook with timers; keeps the
    per-tick durations so costs can be compared over the same simulated window."""

    def __init__(self, world: Any, deadline: float | None) -> None:
        self.samples: list[tuple[float, float, float, float]] = []  # t, tick, hooks, clock
        self.hook_s = 0.0
        self.start = time.perf_counter()
        self.deadline = deadline
        tick = world.tick
        env = world.env
        clock = time.perf_counter

        def timed_tick() -> None:
            h0 = self.hook_s
            t0 = clock()
            tick()
            t1 = clock()
            self.samples.append((env.now, t1 - t0, self.hook_s - h0, t1))
            if self.deadline is not None and t1 > self.deadline:
                raise BudgetExceeded

        def timed_hook(hook: Callable[[float], None]) -> Callable[[float], None]:
            def run(t: float) -> None:
                t0 = clock()
                hook(t)
                self.hook_s += clock() - t0

            return run

        world.tick = timed_tick
        world.tick_hooks[:] = [timed_hook(h) for h in world.tick_hooks]

    @property
    def n(self) -> int:
        return len(self.samples)

    @property
    def tick_s(self) -> float:
        return sum(s[1] for s in self.samples)

    def figures(self, window_s: float | None = None) -> dict[str, Any]:
        """Mean us per tick (whole run, and over simulated t <= window_s)."""
        out: dict[str, Any] = {"ticks_timed": self.n}
        for suffix, rows in (
            ("", self.samples),
            ("_window", [s for s in self.samples if window_s and s[0] <= window_s + 1e-9]),
        ):
            if rows:
                tick = sum(r[1] for r in rows) / len(rows)
                hook = sum(r[2] for r in rows) / len(rows)
                out[f"tick_us{suffix}"] = 1e6 * tick
                out[f"world_tick_us{suffix}"] = 1e6 * (tick - hook)
                out[f"hooks_tick_us{suffix}"] = 1e6 * hook
                if suffix:  # the whole run's figures come from the run's own clock
                    wall = rows[-1][3] - self.start
                    out[f"other_us_per_tick{suffix}"] = 1e6 * (wall / len(rows) - tick)
                    out[f"sim_per_wall{suffix}"] = rows[-1][0] / wall if wall > 0 else None
        out["window_s"] = window_s
        out["window_complete"] = bool(window_s and self.samples and self.samples[-1][0] >= window_s)
        return out


# --------------------------------------------------------------------------- child side
