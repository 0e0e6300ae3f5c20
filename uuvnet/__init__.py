"""uuvnet: distributed 3D rendezvous of UUVs from amplitude-only acoustic measurements.

>>> import uuvnet
>>> result = uuvnet.run("quick", seed=1)
>>> result.success
True
"""

from __future__ import annotations

import numbers
from pathlib import Path
from typing import TYPE_CHECKING, Any

from uuvnet.core.version import __version__

if TYPE_CHECKING:
    import pandas as pd

    from uuvnet.core.config import Scenario
    from uuvnet.core.observe import Observer
    from uuvnet.sim.results import RunResult


def run(
    scenario: str | Path | Scenario,
    seed: int | None = None,
    observers: list[Observer] | tuple[Observer, ...] = (),
    overrides: dict[str, Any] | None = None,
    record_trajectory: bool = True,
    world: str | Path | None = None,
    stream_trajectory: bool | None = None,
    allow_import: bool = False,
    driver: str = "simpy",
) -> RunResult:
    """Run one scenario (a name in ``scenarios/``, a TOML path or a Scenario) once.

    ``world``: on this world file (docs/world-file.md) instead of the seed's world;
    ``stream_trajectory``: keep the trajectory on disk as it grows (True), in memory
    (False), or by its projected size (None); ``allow_import``: honour channel import
    paths ``"package.module:Name"`` (they run code; docs/channel.md, "Trust");
    ``driver``: ``"simpy"`` or ``"asyncio"`` (in virtual time: the same result).
    """
    return _simulation(
        scenario, seed, observers, overrides, record_trajectory, world, stream_trajectory,
        allow_import, driver,
    ).run()  # fmt: skip


async def arun(
    scenario: str | Path | Scenario,
    seed: int | None = None,
    observers: list[Observer] | tuple[Observer, ...] = (),
    overrides: dict[str, Any] | None = None,
    record_trajectory: bool = True,
    world: str | Path | None = None,
    stream_trajectory: bool | None = None,
    allow_import: bool = False,
    realtime: bool = False,
    speed: float = 1.0,
) -> RunResult:
    """:func:`run` on the running asyncio loop, every UUV an asyncio task: in virtual
    time (the same result as :func:`run`), or with ``realtime`` at ``speed`` simulated
    seconds per wall second. Cancelling the task stops the run between two instants; the
    result then holds what ran (``summary["interrupted"]``).

    >>> import asyncio, uuvnet
    >>> asyncio.run(uuvnet.arun("quick", seed=1)).success
    True
    """
    if not (isinstance(speed, numbers.Real) and speed > 0):
        raise ValueError(f"speed = {speed!r}: must be a number > 0")
    sim = _simulation(
        scenario, seed, observers, overrides, record_trajectory, world, stream_trajectory,
        allow_import, "asyncio",
    )  # fmt: skip
    return await sim.arun(realtime=bool(realtime), speed=float(speed))


def _simulation(
    scenario, seed, observers, overrides, record_trajectory, world, stream_trajectory,
    allow_import, driver,
):  # fmt: skip
    from uuvnet.acoustics.registry import import_permission
    from uuvnet.app.scenarios import load_scenario_with_path
    from uuvnet.core.config import MAX_SEED, Scenario
    from uuvnet.sim.simulation import Simulation
    from uuvnet.sim.world_file import read_world

    ok = isinstance(seed, numbers.Integral) and not isinstance(seed, bool)
    if seed is not None and not (ok and 0 <= int(seed) <= MAX_SEED):
        raise ValueError(f"seed = {seed!r}: must be an integer in [0, 2^63 - 1 = {MAX_SEED}]")
    base_dir = None
    if not isinstance(scenario, Scenario):
        scenario, path = load_scenario_with_path(scenario, overrides, allow_import)
        base_dir = path.parent
    elif overrides:
        raise ValueError("overrides apply to scenario files; pass a modified Scenario instead")
    with import_permission(allow_import):
        return Simulation(
            scenario,
            seed,
            observers,
            base_dir=base_dir,
            record_trajectory=record_trajectory,
            world=None if world is None else read_world(world, scenario),
            stream_trajectory=stream_trajectory,
            driver=driver,
        )


def load(path: str | Path) -> pd.DataFrame:
    """Results as a pandas DataFrame, one row per run: a run's JSON (``uuvnet run --json``),
    an ``mc`` JSONL file, a ``.parquet`` table or a sweep folder (the swept keys as
    columns). See docs/batch.md."""
    from uuvnet.app.batch.load import load as load_results

    return load_results(path)


def load_events(path: str | Path) -> pd.DataFrame:
    """The event list of a run's JSON, an ``mc`` JSONL file or a sweep folder as a pandas
    DataFrame, one row per event (with its run's ``seed`` and swept keys)."""
    from uuvnet.app.batch.load import load_events as load_event_list

    return load_event_list(path)


__all__ = ["__version__", "arun", "load", "load_events", "run"]
