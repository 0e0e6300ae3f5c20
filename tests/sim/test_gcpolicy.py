"""The run's garbage-collection policy: applied during the run, restored after, no effect
on results."""

from __future__ import annotations

import gc

import pytest

from uuvnet.app.scenarios import load_scenario_with_path
from uuvnet.core.observe import Observer
from uuvnet.sim.gcpolicy import RUN_THRESHOLDS, tuned_gc
from uuvnet.sim.simulation import Simulation


class GCProbe(Observer):
    """Reads the collector's settings at every tick."""

    def __init__(self) -> None:
        self.seen: set[tuple] = set()

    def on_tick(self, t, positions, status, centers) -> None:
        self.seen.add((gc.get_threshold(), gc.get_freeze_count() > 0))


def run(tune: bool):
    sc, path = load_scenario_with_path("quick")
    probe = GCProbe()
    result = Simulation(sc, 2, [probe], base_dir=path.parent, tune_gc=tune).run()
    return result, probe.seen


def test_the_run_ticks_under_the_tuned_collector_and_restores_it():
    before = gc.get_threshold()
    tuned, seen = run(True)
    assert seen == {(RUN_THRESHOLDS, True)}
    assert gc.get_threshold() == before and gc.get_freeze_count() == 0
    plain, seen_plain = run(False)  # negative control: the probe sees the defaults
    assert seen_plain == {(before, False)}
    assert tuned.summary["rendezvous_time_s"] == plain.summary["rendezvous_time_s"]
    assert (tuned.trajectory == plain.trajectory).all()


def test_tuned_gc_restores_the_collector_after_an_error():
    before = gc.get_threshold()
    with pytest.raises(RuntimeError), tuned_gc():
        assert gc.get_threshold() == RUN_THRESHOLDS
        raise RuntimeError("boom")
    assert gc.get_threshold() == before and gc.get_freeze_count() == 0
