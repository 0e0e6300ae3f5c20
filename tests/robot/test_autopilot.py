"""The onboard autopilot law: eqs 10-17 row by row as the scalar path, rows independent."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uuvnet.physics.frames import sensor_offsets
from uuvnet.physics.gradient import GradientEstimator
from uuvnet.robot.autopilot import BUDGET, FOLLOW, LOST, REACHED, AutopilotLaw, step_rows
from uuvnet.robot.ports import Body
from uuvnet.robot.requests import AUTOPILOT

OFFSETS = sensor_offsets(1.0)


def fleet(k: int, seed: int) -> dict:
    """k autopilot rows with their own readings, P_e, gains, layouts and budgets."""
    rng = np.random.default_rng(seed)
    drs = rng.choice([0.5, 1.0, 2.0], k)
    laws = [
        AutopilotLaw.from_offsets(sensor_offsets(dr), beta, s_max, 4)
        for dr, beta, s_max in zip(drs, rng.uniform(1, 20, k), rng.uniform(0.5, 3, k), strict=True)
    ]
    return {
        "readings": rng.normal(80.0, 4.0, (k, 6)),
        "detected": rng.random(k) > 0.15,
        "p_e_db": rng.normal(84.0, 3.0, k),
        "pinv": np.stack([law.pinv for law in laws]),
        "row_sums": np.stack([law.row_sums for law in laws]),
        "beta": np.array([law.beta for law in laws]),
        "s_max": np.array([law.s_max for law in laws]),
        "budget_left": rng.choice([-1, 0, 1, 5], k),
        "_laws": laws,
        "_drs": drs,
    }


def run(rows: dict, law=step_rows):
    return law(**{k: v for k, v in rows.items() if not k.startswith("_")})


def test_each_row_is_the_scalar_gradient_estimator_bit_for_bit():
    """Reference: GradientEstimator.step (the pre-autopilot per-tick path), one row at a
    time with that row's own layout and gains."""
    rows = fleet(400, seed=1)
    code, heading, speed, p_mean = run(rows)
    for r, (law, dr) in enumerate(zip(rows["_laws"], rows["_drs"], strict=True)):
        est = GradientEstimator(sensor_offsets(dr), law.beta, law.s_max)
        h, s, p = est.step(rows["readings"][r], float(rows["p_e_db"][r]))
        assert tuple(heading[r].tolist()) == h and speed[r] == s and p_mean[r] == p
        expect = (
            LOST if not rows["detected"][r]
            else REACHED if p > rows["p_e_db"][r]
            else BUDGET if rows["budget_left"][r] == 0
            else FOLLOW
        )  # fmt: skip
        assert code[r] == expect
    assert set(code.tolist()) == {FOLLOW, REACHED, LOST, BUDGET}  # every branch exercised


def test_eq17_speed_by_hand():
    """Readings all equal but sensor 1 (+x): g = (P1 - mean-free) / (2 dr) along x; the
    speed is beta (P_e - P) capped at s_max and 0 above P_e."""
    law = AutopilotLaw.from_offsets(OFFSETS, beta=0.5, s_max=2.0, memory=1)
    r = np.full((3, 6), 70.0)
    r[:, 0] += 1.2  # sensor 1 at +x dr
    p = 70.0 + 1.2 / 6
    code, heading, speed, p_mean = step_rows(
        r, [True] * 3, [p + 1.0, p + 10.0, p - 1.0], law.pinv, law.row_sums, 0.5, 2.0, -1
    )
    np.testing.assert_allclose(p_mean, p)
    np.testing.assert_allclose(heading, [[1.0, 0.0, 0.0]] * 3, atol=1e-12)
    np.testing.assert_allclose(speed, [0.5, 2.0, 0.0])
    assert code.tolist() == [FOLLOW, FOLLOW, REACHED]


def row_independent(law, rows: dict, r: int, other: int, rng) -> bool:
    """Perturb row ``other`` in every input (readings, P_e, gains, layout, budget,
    detection): does row ``r``'s output stay bit-identical?"""
    before = [np.copy(x[r]) for x in run(rows, law)]
    moved = {k: (np.copy(v) if isinstance(v, np.ndarray) else v) for k, v in rows.items()}
    moved["readings"][other] += rng.normal(0.0, 30.0, 6)
    moved["p_e_db"][other] += 25.0
    moved["pinv"][other] *= 3.0
    moved["row_sums"][other] *= 3.0
    moved["beta"][other] *= 7.0
    moved["s_max"][other] += 5.0
    moved["budget_left"][other] = 0 if moved["budget_left"][other] else 3
    moved["detected"][other] = not moved["detected"][other]
    after = [x[r] for x in run(moved, law)]
    return all(np.array_equal(a, b) for a, b in zip(before, after, strict=True))


@settings(max_examples=40, deadline=None)
@given(st.integers(2, 40), st.integers(0, 10_000), st.data())
def test_a_row_depends_on_its_own_uuv_only(k, seed, data):
    rows = fleet(k, seed)
    r = data.draw(st.integers(0, k - 1))
    other = data.draw(st.integers(0, k - 1).filter(lambda x: x != r))
    assert row_independent(step_rows, rows, r, other, np.random.default_rng(seed))


def _fleet_mean_normalised(readings, **kw):
    """A planted cross-row leak: readings normalised by the fleet's mean reading."""
    r = np.asarray(readings, dtype=float)
    return step_rows(r - r.mean() + 80.0, **kw)


def _fleet_max_speed(readings, **kw):
    """A planted cross-row leak: speeds scaled so the fastest row runs at its s_max."""
    code, heading, speed, p_mean = step_rows(readings, **kw)
    return code, heading, speed / max(float(speed.max()), 1e-9) * kw["s_max"], p_mean


@pytest.mark.parametrize("leak", [_fleet_mean_normalised, _fleet_max_speed])
def test_negative_control_a_planted_cross_row_leak_is_caught(leak):
    rng = np.random.default_rng(5)
    caught = 0
    for seed in range(10):
        rows = fleet(12, seed)
        rows["detected"][:] = True
        rows["budget_left"][:] = -1
        caught += not row_independent(leak, rows, 0, 1 + seed % 11, rng)
    assert caught >= 8


def test_body_hands_over_and_takes_back():
    """autopilot() engages (one pending hand-over for the world), command() and halt()
    take control back; the engagement holds this UUV's own law only, and the request
    to yield is the plain AUTOPILOT marker (no runtime object)."""
    body = Body(3, 100.0)
    law = AutopilotLaw.from_offsets(OFFSETS, 10.0, 2.0, 5)
    request = body.autopilot(7, 91.5, law, budget=4)
    assert body.engaged and body.changed and request is AUTOPILOT
    e = body.take_engagement()
    assert tuple(e) == (7, 91.5, law, 4)
    assert body.take_engagement() is None  # taken once
    assert not law.pinv.flags.writeable and not law.row_sums.flags.writeable
    body.changed = False
    body.command((1.0, 0.0, 0.0), 1.0)
    assert not body.engaged and body.changed
    body.autopilot(7, 91.5, law)
    body.halt()
    assert not body.engaged and body.take_engagement() is None and body.speed == 0.0
