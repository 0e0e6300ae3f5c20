"""Trajectory store: streamed to disk it equals the in-memory one and does not grow memory."""

from __future__ import annotations

import os
import tracemalloc

import numpy as np

import uuvnet
from uuvnet.app.scenarios import load_scenario_with_path
from uuvnet.sim import simulation as simulation_module
from uuvnet.sim.simulation import Simulation


def run_traced(stream: bool, tmp_path=None):
    sc, path = load_scenario_with_path("quick", {"fleet.n_uuvs": 40, "run.t_max_s": 60.0})
    sim = Simulation(sc, 3, base_dir=path.parent, stream_trajectory=stream, trajectory_dir=tmp_path)
    tracemalloc.start()
    result = sim.run()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return result, peak


def test_streamed_trajectory_equals_the_in_memory_one(tmp_path):
    mem = uuvnet.run("quick", seed=1, stream_trajectory=False)
    disk = uuvnet.run("quick", seed=1, stream_trajectory=True)
    assert isinstance(disk.trajectory, np.memmap) and not isinstance(mem.trajectory, np.memmap)
    assert np.array_equal(mem.times, disk.times)
    assert np.array_equal(mem.trajectory, disk.trajectory)
    assert np.array_equal(mem.status, disk.status)
    assert np.array_equal(mem.position_at(7.3), disk.position_at(7.3))
    a, b = mem.to_dict(with_trajectory=True), disk.to_dict(with_trajectory=True)
    assert {k for k in a if a[k] != b[k]} == {"wall_time_s"}


def test_streaming_keeps_the_trajectory_out_of_memory(tmp_path):
    """The in-memory run's peak holds the whole trajectory (the negative control); the
    streamed run's does not, and leaves no file behind."""
    run_traced(True, tmp_path)  # warm-up: imports and caches are not what we measure
    mem, peak_mem = run_traced(False)
    disk, peak_disk = run_traced(True, tmp_path)
    size = mem.trajectory.nbytes
    assert size > 150_000
    assert peak_mem - peak_disk > 0.8 * size
    assert np.array_equal(mem.trajectory, disk.trajectory)
    if os.name == "posix":
        assert list(tmp_path.iterdir()) == []


def test_the_projected_size_decides_by_default(monkeypatch):
    sc, path = load_scenario_with_path("quick")
    monkeypatch.setattr(simulation_module, "STREAM_ABOVE_BYTES", 1)
    assert Simulation(sc, 0, base_dir=path.parent).trajectory.on_disk
    assert not Simulation(sc, 0, base_dir=path.parent, record_trajectory=False).trajectory.on_disk
    monkeypatch.setattr(simulation_module, "STREAM_ABOVE_BYTES", 10**15)
    assert not Simulation(sc, 0, base_dir=path.parent).trajectory.on_disk
