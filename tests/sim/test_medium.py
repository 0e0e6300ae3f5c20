"""The medium (uuvnet.sim.medium): who hears whom in the world's truth, and its caches."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from test_world import make_world, random_world

import uuvnet.sim.medium as medium_mod
from uuvnet.acoustics import channel as channel_mod
from uuvnet.acoustics.channel import AcousticChannel
from uuvnet.app.scenarios import load_scenario_with_path
from uuvnet.core.config import ChannelConfig, Scenario
from uuvnet.physics.signal import SignalModel
from uuvnet.robot.messages import HopCount
from uuvnet.sim.medium import Medium
from uuvnet.sim.simulation import Simulation
from uuvnet.sim.world import World

# ------------------------------------------------------------ the world's medium


def test_the_channel_is_given_the_worlds_medium_and_the_world_answers_no_hearing():
    scenario, path = load_scenario_with_path("quick")
    sim = Simulation(scenario, 0, base_dir=path.parent)
    medium = sim.world.medium
    assert sim.channel.medium is medium and isinstance(medium, channel_mod.Medium)
    assert medium.positions is sim.world.positions
    for name in ("audience", "reach", "power_db", "los_blocked", "hearing_range"):
        assert not hasattr(World, name), name  # the world holds truth, the medium hearing


def test_positions_are_the_worlds_even_when_it_replaces_its_array():
    """A moving obstacle's push-out gives the world a new positions array: the medium
    reads the world's attribute, never a copy it kept."""
    env, world, _ = make_world(np.array([[50.0, 50.0, 50.0], [55.0, 50.0, 50.0]]))
    world.positions = world.positions + 1.0
    assert world.medium.positions is world.positions
    assert world.medium.reach(0, 1, 100.0) == pytest.approx(5.0)


# ------------------------------------------------------------ audience: a brute-force reference


def _reference(world, p0_db: float, centers, radii, mesh):
    """Who hears whom, brute force: all pair distances (numpy), the noise-free eq 5 power
    on its decreasing branch at the detection floor, line of sight by trimesh ray casts
    against icospheres. Returns (loud, blocked, judged, d), each (N, N); ``judged`` leaves
    out the pairs whose segment passes too close to a sphere's surface to tell (the
    icosphere is inscribed in the true sphere)."""
    pos = world.positions
    n = len(pos)
    d = np.linalg.norm(pos[None] - pos[:, None], axis=2)
    sig = world.signal
    loud = (d <= sig.turning_distance_m) & (sig.mean_power(d, p0_db) >= world.detect_floor_db)
    np.fill_diagonal(loud, False)
    i, j = np.nonzero(np.triu(loud))
    blocked = np.zeros((n, n), dtype=bool)
    judged = np.ones((n, n), dtype=bool)
    if i.size:
        a, b = pos[i], pos[j]
        vec = b - a
        length = np.linalg.norm(vec, axis=1)
        locs, ray, _ = mesh.ray.intersects_location(a, vec / length[:, None])
        hit = np.zeros(i.size, dtype=bool)
        for loc, k in zip(locs, ray, strict=True):
            hit[k] |= np.linalg.norm(loc - a[k]) <= length[k]
        blocked[i, j] = blocked[j, i] = hit
        t = np.einsum("kij,ij->ki", centers[:, None] - a[None], vec) / length**2
        closest = a[None] + np.clip(t, 0, 1)[..., None] * vec[None]
        gap = np.abs(np.linalg.norm(closest - centers[:, None], axis=2) - radii[:, None])
        judged[i, j] = judged[j, i] = gap.min(axis=0) > 0.02 * radii.max()
    return loud, blocked, judged, d


def _audience_vs_reference(world, rng, centers, radii, steps: int = 5) -> tuple[int, int]:
    """Ask every sender's audience (at two powers), compare it with the reference, move a
    few UUVs for three ticks, again; returns (judged pairs heard, loud pairs blocked)."""
    mesh = trimesh.util.concatenate(
        [
            trimesh.creation.icosphere(subdivisions=3, radius=r).apply_translation(c)
            for c, r in zip(centers, radii, strict=True)
        ]
    )
    n = world.n
    heard_seen = blocked_seen = 0
    for step in range(steps):
        for p0 in (100.0, 110.0):
            loud, blocked, judged, d = _reference(world, p0, centers, radii, mesh)
            hears = loud & ~blocked
            for s in range(n):
                ids, dists = world.medium.audience(s, p0)
                assert (np.diff(ids) > 0).all()  # sorted, each once
                got = np.zeros(n, dtype=bool)
                got[ids] = True
                ok = judged[s]
                np.testing.assert_array_equal(got[ok], hears[s][ok], err_msg=f"{step} {s}")
                np.testing.assert_allclose(dists, d[s, ids], rtol=0, atol=1e-9)
                heard_seen += int((got & ok).sum())
            blocked_seen += int((loud & blocked & judged).sum()) // 2
        for m in rng.choice(n, size=8, replace=False):
            world.bodies[m].command(rng.normal(size=3), 2.0)
        for _ in range(3):
            world.tick()
        for m in range(n):
            world.bodies[m].halt()
    return heard_seen, blocked_seen


def test_audience_equals_a_brute_force_reference_after_every_motion():
    rng, centers, radii, _, world = random_world(5, 10, (2, 5), 40, (30, 70))
    heard_seen, blocked_seen = _audience_vs_reference(world, rng, centers, radii)
    assert heard_seen > 2000 and blocked_seen > 100  # both rules are exercised


def test_negative_control_an_audience_kept_over_motion_is_caught(monkeypatch):
    """If the world's motion did not make the medium forget its audiences, the
    comparison above fails (a mover's distances, at least, are stale)."""
    monkeypatch.setattr(Medium, "moved", lambda self: None)
    rng, centers, radii, _, world = random_world(5, 10, (2, 5), 40, (30, 70))
    with pytest.raises(AssertionError):
        _audience_vs_reference(world, rng, centers, radii)


def test_audience_is_cached_until_the_world_moves():
    """Between two motion steps the same answer (one object); a tick in which nobody
    moves keeps it; a tick with a mover forgets it."""
    pos = np.array([[50.0, 50.0, 50.0], [55.0, 50.0, 50.0], [50.0, 56.0, 50.0]])
    env, world, _ = make_world(pos)
    first = world.medium.audience(0, 100.0)
    assert world.medium.audience(0, 100.0) is first
    world.tick()  # nobody moves
    assert world.medium.audience(0, 100.0) is first
    world.bodies[2].command(np.array([0.0, 1.0, 0.0]), 2.0)
    world.tick()
    again = world.medium.audience(0, 100.0)
    assert again is not first and again[0].tolist() == first[0].tolist() == [1, 2]
    assert again[1][1] == pytest.approx(6.6)  # u2 moved 0.6 m away


def test_audience_range_matches_the_detection_floor():
    floor = 80.45 - 3.0
    signal = SignalModel(Scenario().signal)
    r = signal.range_for_power(floor)
    pos = np.array([[50.0, 50.0, 50.0], [50.0 + r - 0.05, 50, 50], [50.0 + r + 0.05, 50, 50]])
    env, world, _ = make_world(pos)
    ids, _ = world.medium.audience(0, 100.0)
    assert ids.tolist() == [1]
    ids, _ = world.medium.audience(0, 110.0)  # raising P0 grows the range (section 4.3)
    assert ids.tolist() == [1, 2]


def test_reach_agrees_with_audience_for_every_pair():
    *_, world = random_world(5, 10, (2, 5), 40, (30, 70))
    medium = world.medium
    for s in range(40):
        ids, dists = medium.audience(s, 100.0)
        heard = dict(zip(ids.tolist(), dists.tolist(), strict=True))
        for r in range(40):
            d = medium.reach(s, r, 100.0)
            assert (d is not None) == (r in heard)
            if d is not None:
                assert d == pytest.approx(heard[r])


# ------------------------------------------------------------ transmit power


def test_the_audience_follows_the_beacon_power_not_the_message_field():
    """A message that lies about its P0 reaches the same audience; raising the power
    through the body (the beacon's physical state) grows it (section 4.3)."""
    signal = SignalModel(Scenario().signal)
    floor = 80.45 - 3.0
    r = signal.range_for_power(floor)
    pos = np.array([[50.0, 50.0, 50.0], [50.0 + r - 1.0, 50, 50], [50.0 + r + 5.0, 50, 50]])
    env, world, _ = make_world(pos)
    medium = world.medium
    channel = AcousticChannel(env, ChannelConfig(), medium, np.random.default_rng(0))
    modems = [channel.modem(i) for i in range(3)]

    def heard_by(p0_field: float) -> list[int]:
        for m in modems:
            m.inbox.items.clear()
        t = env.now
        env.timeout(0.0).callbacks.append(
            lambda _ev: modems[0].send(HopCount(sender=0, epoch=0, p0_db=p0_field, hops=0))
        )
        env.run(until=t + 1.0)
        return [i for i, m in enumerate(modems) if m.inbox.items]

    assert medium.power_db(0) == 100.0
    assert heard_by(100.0) == [1]
    assert heard_by(200.0) == [1]  # the lie changes nothing
    world.bodies[0].set_power(110.0)
    assert medium.power_db(0) == 110.0 and world.p0[0] == 110.0
    assert heard_by(100.0) == [1, 2]  # the physical power decides, even when under-stated


# ------------------------------------------------------------ line of sight (same answers)


def test_cached_line_of_sight_equals_a_fresh_test_after_motion():
    rng, _, _, _, world = random_world(11, 20, (2, 6), 30, (10, 90))
    i, j = np.triu_indices(30, 1)
    for step in range(12):
        movers = rng.choice(30, size=5, replace=False)
        for m in movers:
            world.bodies[m].command(rng.normal(size=3), 2.0)
        world.tick()
        for m in movers:
            world.bodies[m].halt()
        cached = world.medium.los_blocked(i, j)
        fresh = world.obstacles.segment_blocked(world.positions[i], world.positions[j])
        np.testing.assert_array_equal(cached, fresh, err_msg=f"step {step}")
    assert len(world.medium._los) <= i.size  # each pair cached at most once


def _reach_vs_fresh(world, rng) -> int:
    """Move a few UUVs, then compare reach (one-pair cache) and los_blocked (batch
    cache) with a fresh segment test for every pair; returns the blocked pairs seen."""
    n = world.n
    medium = world.medium
    i, j = np.triu_indices(n, 1)
    blocked_seen = 0
    for step in range(8):
        for m in rng.choice(n, size=4, replace=False):
            world.bodies[m].command(rng.normal(size=3), 2.0)
        world.tick()
        for m in range(n):
            world.bodies[m].halt()
        world.tick()
        fresh = world.obstacles.segment_blocked(world.positions[i], world.positions[j])
        # half the pairs through the batch cache first, so reach reads their entries
        half = slice(0, i.size, 2)
        np.testing.assert_array_equal(medium.los_blocked(i[half], j[half]), fresh[half])
        for a, b, blocked in zip(i.tolist(), j.tolist(), fresh.tolist(), strict=True):
            d = float(np.linalg.norm(world.positions[a] - world.positions[b]))
            in_range = d <= medium.hearing_range(world.detect_floor_db, 100.0) and (
                world.signal.mean_power(d, 100.0) >= world.detect_floor_db
            )
            got = medium.reach(a, b, 100.0)
            assert (got is not None) == (in_range and not blocked), (step, a, b)
            blocked_seen += blocked and in_range
        np.testing.assert_array_equal(medium.los_blocked(i, j), fresh)
    return blocked_seen


def test_one_pair_and_batch_line_of_sight_caches_agree_with_a_fresh_test():
    rng, *_, world = random_world(7, 25, (3, 7), 24, (25, 75))
    assert _reach_vs_fresh(world, rng) > 20  # occlusion does happen in this field


def test_line_of_sight_cache_check_catches_a_wrong_missing_code(monkeypatch):
    """Negative control: if a pair never tested read as 'tested at tick 0, clear', the
    comparison above fails."""
    monkeypatch.setattr(medium_mod, "_LOS_MISSING", 0)
    rng, *_, world = random_world(7, 25, (3, 7), 24, (25, 75))
    with pytest.raises(AssertionError):
        _reach_vs_fresh(world, rng)
