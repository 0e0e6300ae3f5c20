"""World physics: eq 8/16 motion, reactive avoidance, the vectorised sense pass, audience."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.stats
import simpy
import trimesh

from uuvnet.acoustics.channel import AcousticChannel
from uuvnet.core.config import ChannelConfig, Scenario
from uuvnet.physics.frames import rotation, sensor_offsets
from uuvnet.physics.obstacles import ObstacleField, SphereSet
from uuvnet.physics.signal import SignalModel, thresholds
from uuvnet.robot.messages import HopCount
from uuvnet.sim.world import World


def make_world(positions, spheres=(), sigma=1.0, attitudes=None, seed=0):
    scenario = Scenario.model_validate(
        {"workspace": {"size_m": [100, 100, 100]}, "signal": {"sigma_db": sigma}}
    )
    env = simpy.Environment()
    centers = np.array([s[0] for s in spheres], float).reshape(-1, 3)
    radii = np.array([s[1] for s in spheres], float)
    field = ObstacleField([SphereSet(centers, radii)] if len(radii) else [])
    signal = SignalModel(scenario.signal)
    th = thresholds(signal, scenario.fleet)
    n = len(positions)
    att = np.zeros((n, 3)) if attitudes is None else np.asarray(attitudes, float)
    world = World(
        env,
        scenario,
        np.asarray(positions, float),
        att,
        field,
        signal,
        detect_floor_db=th.p_thres_db - 3.0,
        rng=np.random.default_rng(seed),
    )
    return env, world, signal


def random_world(seed, n_spheres, r_range, n_uuvs, box):
    """A world of random spheres in [20, 80]^3 and UUVs uniform in ``box`` (lo, hi)."""
    rng = np.random.default_rng(seed)
    centers = rng.uniform(20, 80, (n_spheres, 3))
    radii = rng.uniform(*r_range, n_spheres)
    pos = rng.uniform(*box, (n_uuvs, 3))
    env, world, _ = make_world(pos, spheres=list(zip(map(tuple, centers), radii, strict=True)))
    return rng, centers, radii, pos, world


def test_motion_follows_eq8_and_eq16_rotation():
    rng = np.random.default_rng(3)
    att = rng.uniform(-np.pi, np.pi, (4, 3)) * [1, 0.5, 1]
    pos = np.array([[20, 20, 20], [40, 40, 40], [60, 60, 60], [80, 20, 50]], float)
    env, world, _ = make_world(pos, attitudes=att)
    body_dirs = rng.normal(size=(4, 3))
    body_dirs /= np.linalg.norm(body_dirs, axis=1, keepdims=True)
    speeds = [0.5, 1.0, 2.0, 5.0]  # the last one must be clipped to s_max = 2
    for i in range(4):
        world.bodies[i].command(body_dirs[i], speeds[i])
    world.tick()
    for i in range(4):
        expected = pos[i] + rotation(*att[i]) @ body_dirs[i] * min(speeds[i], 2.0) * 0.3
        np.testing.assert_allclose(world.positions[i], expected, atol=1e-12)
    assert world.moving.all()
    np.testing.assert_allclose(world.path_length, np.minimum(speeds, 2.0) * 0.3)


def test_reactive_avoidance_never_enters_a_sphere_and_counts_contacts():
    pos = np.array([[10.0, 50.0, 50.0]])
    env, world, _ = make_world(pos, spheres=[((20.0, 50.0, 50.0), 5.0)])
    world.bodies[0].command(np.array([1.0, 0.02, 0.0]), 2.0)  # straight into the sphere
    for _ in range(60):
        world.tick()
        assert np.linalg.norm(world.positions[0] - [20, 50, 50]) >= 5.0 - 1e-9
    assert world.contacts[0] > 0
    assert world.penetrations == 0


def test_sense_readings_are_eq5_at_each_rotated_sensor():
    att = np.array([[0.3, -0.4, 1.1], [0.0, 0.0, 0.0]])
    pos = np.array([[50.0, 50.0, 50.0], [54.0, 52.0, 49.0]])
    env, world, signal = make_world(pos, sigma=0.0, attitudes=att)
    event = world.bodies[0].sense((1,))
    world.tick()
    assert event.triggered
    readings = world.bodies[0].latest[1]
    sensors = pos[0] + (rotation(*att[0]) @ sensor_offsets(1.0).T).T
    d = np.linalg.norm(sensors - pos[1], axis=1)
    expected = 100 - 20 * np.log10(d) + 0.05 * (d - 1)
    np.testing.assert_allclose(readings, expected, atol=1e-9)


def test_noise_is_independent_per_sensor_and_sample():
    pos = np.array([[50.0, 50.0, 50.0], [55.0, 50.0, 50.0]])
    env, world, signal = make_world(pos, sigma=1.0)
    samples = []
    for _ in range(400):
        ev = world.bodies[0].sense((1,))
        world.tick()
        assert ev.triggered
        samples.append(world.bodies[0].latest[1])
    samples = np.array(samples)
    resid = samples - samples.mean(axis=0)
    assert abs(resid.std() - 1.0) < 0.06
    corr = np.corrcoef(resid.T)
    assert np.abs(corr[~np.eye(6, dtype=bool)]).max() < 0.2


def test_occluded_emitter_is_not_detected_and_not_in_audience():
    pos = np.array([[40.0, 50.0, 50.0], [48.0, 50.0, 50.0], [40.0, 56.0, 50.0]])
    env, world, _ = make_world(pos, spheres=[((44.0, 50.0, 50.0), 1.5)])
    ev = world.bodies[0].sense(None)
    world.tick()
    assert ev.triggered and set(world.bodies[0].latest) == {
        2
    }  # u1 hidden behind the sphere, u2 in the clear
    ids, d = world.audience(0, 100.0)
    assert ids.tolist() == [2]
    np.testing.assert_allclose(d, [6.0])


def test_audience_range_matches_the_detection_floor():
    floor = 80.45 - 3.0
    signal = SignalModel(Scenario().signal)
    r = signal.range_for_power(floor)
    pos = np.array([[50.0, 50.0, 50.0], [50.0 + r - 0.05, 50, 50], [50.0 + r + 0.05, 50, 50]])
    env, world, _ = make_world(pos)
    ids, _ = world.audience(0, 100.0)
    assert ids.tolist() == [1]
    ids, _ = world.audience(0, 110.0)  # raising P0 grows the range (section 4.3)
    assert ids.tolist() == [1, 2]


def test_dead_uuv_stops_emitting_static_beacon_keeps_emitting():
    pos = np.array([[50.0, 50.0, 50.0], [55.0, 50.0, 50.0], [50.0, 55.0, 50.0]])
    env, world, _ = make_world(pos)
    world.break_uuv(1, "dead")
    world.break_uuv(2, "static_beacon")
    ev = world.bodies[0].sense(None)
    world.tick()
    assert ev.triggered and set(world.bodies[0].latest) == {2}
    world.bodies[2].command(np.array([1.0, 0, 0]), 1.0)
    world.tick()
    np.testing.assert_allclose(world.positions[2], pos[2])


def test_analytic_occlusion_agrees_with_trimesh_ray_casts_in_the_world():
    _, centers, radii, pos, world = random_world(7, 15, (2, 6), 60, (10, 90))
    meshes = [
        trimesh.creation.icosphere(subdivisions=4, radius=r).apply_translation(c)
        for c, r in zip(centers, radii, strict=True)
    ]
    merged = trimesh.util.concatenate(meshes)
    a = np.repeat(pos[:1], 59, axis=0)
    b = pos[1:]
    ours = world.obstacles.segment_blocked(a, b)
    vec = b - a
    length = np.linalg.norm(vec, axis=1)
    locs, idx, _ = merged.ray.intersects_location(a, vec / length[:, None])
    theirs = np.zeros(59, bool)
    for loc, i in zip(locs, idx, strict=True):
        if np.linalg.norm(loc - a[i]) <= length[i]:
            theirs[i] = True
    # exclude grazing segments (the icosphere is inscribed in the true sphere)
    t = np.clip(np.einsum("kij,ij->ki", centers[:, None] - a[None], vec) / length**2, 0, 1)
    closest = a[None] + t[..., None] * vec[None]
    gap = np.abs(np.linalg.norm(closest - centers[:, None], axis=2) - radii[:, None]).min(0)
    clear = gap > 0.02 * radii.max()
    assert clear.sum() > 40
    np.testing.assert_array_equal(ours[clear], theirs[clear])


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
        cached = world.los_blocked(i, j)
        fresh = world.obstacles.segment_blocked(world.positions[i], world.positions[j])
        np.testing.assert_array_equal(cached, fresh, err_msg=f"step {step}")
    assert len(world._los) <= i.size  # each pair cached at most once


def test_reach_agrees_with_audience_for_every_pair():
    *_, world = random_world(5, 10, (2, 5), 40, (30, 70))
    for s in range(40):
        ids, dists = world.audience(s, 100.0)
        heard = dict(zip(ids.tolist(), dists.tolist(), strict=True))
        for r in range(40):
            d = world.reach(s, r, 100.0)
            assert (d is not None) == (r in heard)
            if d is not None:
                assert d == pytest.approx(heard[r])


# ------------------------------------------------------------ detection per sample (eq 6)


def detection_rate(world, emitter: int, samples: int) -> float:
    hits = 0
    for _ in range(samples):
        world.bodies[0].sense((emitter,))
        world.tick()
        hits += emitter in world.bodies[0].latest
    return hits / samples


def test_an_emitter_at_the_floor_is_detected_in_the_share_of_samples_eq6_predicts():
    """Detection is decided per sample on the noisy six-sensor mean (eq 6) against the
    floor; the predicted share is the normal tail of that mean (sigma / sqrt 6)."""
    scenario = Scenario()
    signal = SignalModel(scenario.signal)
    floor = thresholds(signal, scenario.fleet).p_thres_db - 3.0
    for shift_db, samples in ((0.0, 600), (0.3, 600), (-0.5, 600)):
        r = signal.range_for_power(floor + shift_db)
        pos = np.array([[50.0, 50.0, 50.0], [50.0 + r, 50.0, 50.0]])
        env, world, _ = make_world(pos, sigma=1.0, seed=int(10 * shift_db) + 7)
        sensors = pos[0] + sensor_offsets(1.0)  # attitudes are zero: body = world frame
        mean = signal.mean_power(np.linalg.norm(sensors - pos[1], axis=1)).mean()
        p = float(scipy.stats.norm.sf(floor, loc=mean, scale=1.0 / np.sqrt(6)))
        rate = detection_rate(world, 1, samples)
        assert 0.05 < p < 0.95  # partly heard: neither always nor never
        assert abs(rate - p) < 4 * np.sqrt(p * (1 - p) / samples), (shift_db, rate, p)


def test_noise_free_detection_is_the_floor_exactly():
    """Negative control of the noise: with sigma = 0 the same rule is a hard range."""
    scenario = Scenario()
    signal = SignalModel(scenario.signal)
    floor = thresholds(signal, scenario.fleet).p_thres_db - 3.0
    r = signal.range_for_power(floor)
    pos = np.array([[50.0, 50.0, 50.0], [50.0 + r - 0.05, 50, 50], [50.0 + r + 0.05, 50, 50]])
    env, world, _ = make_world(pos, sigma=0.0)
    assert detection_rate(world, 1, 20) == 1.0
    assert detection_rate(world, 2, 20) == 0.0


def test_a_loud_occluded_emitter_is_never_detected():
    """Line of sight stays a hard cut (model §2), however loud the emitter."""
    pos = np.array([[40.0, 50.0, 50.0], [48.0, 50.0, 50.0]])
    env, world, _ = make_world(pos, spheres=[((44.0, 50.0, 50.0), 1.5)], sigma=3.0)
    world.bodies[1].set_power(140.0)
    assert detection_rate(world, 1, 200) == 0.0
    env, world, _ = make_world(pos, sigma=3.0)  # the same pair in the clear
    assert detection_rate(world, 1, 20) == 1.0


def test_requests_before_one_tick_merge_and_fire_one_event_per_uuv():
    pos = np.array([[50.0, 50.0, 50.0], [55.0, 50.0, 50.0], [50.0, 56.0, 50.0]])
    env, world, _ = make_world(pos, sigma=0.0)
    first = world.bodies[0].sense((1,))
    second = world.bodies[0].sense((2,))
    other = world.bodies[1].sense((0,))
    assert first is second and other is not first  # u1's request is its own event
    world.tick()
    assert first.triggered and other.triggered
    assert set(world.bodies[0].latest) == {1, 2} and set(world.bodies[1].latest) == {0}
    assert world.bodies[2].take_request() is None  # u2 asked for nothing


# ------------------------------------------------------------ transmit power (Medium)


def test_the_audience_follows_the_beacon_power_not_the_message_field():
    """A message that lies about its P0 reaches the same audience; raising the power
    through the body (the beacon's physical state) grows it (section 4.3)."""
    signal = SignalModel(Scenario().signal)
    floor = 80.45 - 3.0
    r = signal.range_for_power(floor)
    pos = np.array([[50.0, 50.0, 50.0], [50.0 + r - 1.0, 50, 50], [50.0 + r + 5.0, 50, 50]])
    env, world, _ = make_world(pos)
    channel = AcousticChannel(env, ChannelConfig(), world, np.random.default_rng(0))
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

    assert world.power_db(0) == 100.0
    assert heard_by(100.0) == [1]
    assert heard_by(200.0) == [1]  # the lie changes nothing
    world.bodies[0].set_power(110.0)
    assert world.power_db(0) == 110.0
    assert heard_by(100.0) == [1, 2]  # the physical power decides, even when under-stated


# ------------------------------------------------------------ fast paths (same answers)


def _reach_vs_fresh(world, rng) -> int:
    """Move a few UUVs, then compare reach (one-pair cache) and los_blocked (batch
    cache) with a fresh segment test for every pair; returns the blocked pairs seen."""
    n = world.n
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
        np.testing.assert_array_equal(world.los_blocked(i[half], j[half]), fresh[half])
        for a, b, blocked in zip(i.tolist(), j.tolist(), fresh.tolist(), strict=True):
            d = float(np.linalg.norm(world.positions[a] - world.positions[b]))
            in_range = d <= world.hearing_range(world.detect_floor_db, 100.0) and (
                world.signal.mean_power(d, 100.0) >= world.detect_floor_db
            )
            got = world.reach(a, b, 100.0)
            assert (got is not None) == (in_range and not blocked), (step, a, b)
            blocked_seen += blocked and in_range
        np.testing.assert_array_equal(world.los_blocked(i, j), fresh)
    return blocked_seen


def test_one_pair_and_batch_line_of_sight_caches_agree_with_a_fresh_test():
    rng, *_, world = random_world(7, 25, (3, 7), 24, (25, 75))
    assert _reach_vs_fresh(world, rng) > 20  # occlusion does happen in this field


def test_line_of_sight_cache_check_catches_a_wrong_missing_code(monkeypatch):
    """Negative control: if a pair never tested read as 'tested at tick 0, clear', the
    comparison above fails."""
    import uuvnet.sim.world as world_mod

    monkeypatch.setattr(world_mod, "_LOS_MISSING", 0)
    rng, *_, world = random_world(7, 25, (3, 7), 24, (25, 75))
    with pytest.raises(AssertionError):
        _reach_vs_fresh(world, rng)


def _near(world, r: int, e: int) -> bool:
    """World._sample's cull: within the decreasing-branch range of the cull floor."""
    from uuvnet.physics.links import heard_range

    d = float(np.linalg.norm(world.positions[e] - world.positions[r]))
    p0 = world.p0[e]
    floor = world.cull_floor_db
    return d <= heard_range(world.signal, floor, p0) and world.signal.mean_power(d, p0) >= floor


def _reference_sample(world, recv, emit, rng):
    """Eq 5 at the six rotated sensors, pair by pair (no grouping), with the draws of
    World._sample (one normal per sensor of each surviving pair, in pair order)."""
    pos, rot, off = world.positions, world.rot, world.offsets
    keep = [
        k
        for k, (r, e) in enumerate(zip(recv, emit, strict=True))
        if r != e and _near(world, r, e) and not world.los_blocked(np.array([r]), np.array([e]))[0]
    ]
    out = np.zeros((len(recv), len(off)))
    noise = rng.normal(0.0, world.signal.sigma_db, size=(len(keep), len(off)))
    for row, k in enumerate(keep):
        r, e = recv[k], emit[k]
        sensors = pos[r] + off @ rot[r].T
        d = np.linalg.norm(sensors - pos[e], axis=1)
        out[k] = world.signal.mean_power(d, world.p0[e]) + noise[row]
    return out


@pytest.mark.parametrize("grouping_pairs", [0, 10**9])  # always grouped, never
def test_sample_groups_sensor_positions_by_receiver_without_mixing_rows(
    grouping_pairs, monkeypatch
):
    """Readings of a batch with repeated, unsorted receivers equal a pair-by-pair
    evaluation with the same draws; a receiver's rows never use another's sensors."""
    import uuvnet.sim.world as world_mod

    monkeypatch.setattr(world_mod, "SENSOR_GROUPING_PAIRS", grouping_pairs)
    rng = np.random.default_rng(2)
    att = rng.uniform(-np.pi, np.pi, (8, 3)) * [1, 0.5, 1]
    pos = rng.uniform(44, 56, (8, 3))
    env, world, _ = make_world(pos, attitudes=att, seed=9)
    recv = np.array([3, 3, 3, 0, 0, 5, 3, 3, 1, 1, 1, 7, 7, 0], dtype=np.int64)
    emit = np.array([0, 1, 2, 4, 5, 6, 7, 3, 2, 0, 1, 6, 5, 3], dtype=np.int64)
    readings, detected = world._sample(recv, emit)
    expect = _reference_sample(world, recv.tolist(), emit.tolist(), np.random.default_rng(9))
    np.testing.assert_allclose(readings, expect, rtol=0, atol=1e-9)
    assert not detected[recv == emit].any() and detected.sum() >= 6
    # negative control: the receivers' sensors swapped between two receivers differ
    world2 = make_world(pos, attitudes=att[[1, 0, *range(2, 8)]], seed=9)[1]
    swapped, _ = world2._sample(recv, emit)
    assert np.abs(swapped - expect).max() > 1e-3
