"""Algorithm 2's steering (uuvnet/robot/steering.py) without SimPy: the gradient law
against the signal model's own geometry, the backtrack memory and the search plan."""

from __future__ import annotations

import numpy as np
import pytest

from uuvnet.app.scenarios import load_scenario_with_path
from uuvnet.physics import frames
from uuvnet.physics.signal import SignalModel
from uuvnet.robot.steering import Backtrack, Steering, search_plan


def _readings(model: SignalModel, me: np.ndarray, emitter: np.ndarray, offsets, p0=100.0):
    """Noise-free mean power at the six sensors (body = world frame here), eq 5."""
    d = np.linalg.norm(me + offsets - emitter, axis=1)
    return np.asarray(model.mean_power(d, p0), dtype=float)


@pytest.mark.parametrize("where", [(8.0, 0.0, 0.0), (3.0, -4.0, 2.0), (-2.0, 1.0, -6.0)])
def test_steer_points_at_the_emitter_and_stops_above_p_e(where):
    scenario = load_scenario_with_path("paper")[0]
    model = SignalModel(scenario.signal)
    offsets = frames.sensor_offsets(1.0)
    steering = Steering(offsets, beta=scenario.motion.beta, s_max=2.0)
    emitter = np.array(where)
    far = steering.steer(_readings(model, np.zeros(3), emitter, offsets), p_e_db=200.0)
    unit = emitter / np.linalg.norm(emitter)
    assert np.dot(far.direction, unit) > 0.95  # the gradient points at the emitter
    assert far.speed > 0 and not far.above
    near = steering.steer(_readings(model, np.zeros(3), emitter, offsets), p_e_db=0.0)
    assert near.above and near.speed == 0.0  # eq 17: above P_e, stand still


def test_backtrack_undoes_the_last_moves_in_reverse_within_its_memory():
    b = Backtrack(3)
    for k in range(5):
        b.record((1.0, float(k), 0.0), 1.0)
    b.record((0.0, 0.0, 1.0), 0.0)  # standing still is no move
    assert len(b) == 3
    assert [b.undo() for _ in range(4)] == [
        ((-1.0, -4.0, -0.0), 1.0), ((-1.0, -3.0, -0.0), 1.0), ((-1.0, -2.0, -0.0), 1.0), None,
    ]  # fmt: skip


def test_search_plan_goes_out_and_back_along_the_six_axes():
    offsets = frames.sensor_offsets(1.0)
    legs = search_plan(offsets, 2.0)
    assert len(legs) == 3 * 6 * 2 and {s for _, s, _ in legs} == {1.0}
    assert [t for _, _, t in legs[::12]] == [2, 4, 8]
    disp = [np.asarray(d) * s * t for d, s, t in legs]
    for out, back in zip(disp[::2], disp[1::2], strict=True):
        np.testing.assert_allclose(out + back, 0.0)  # each sweep returns to its start
    dirs = {tuple(np.round(d, 9)) for d, _, _ in legs[:12:2]}
    assert dirs == {tuple(np.round(o / np.linalg.norm(o), 9)) for o in offsets}
