"""RerunRecorder: what it writes, read back with the Rerun SDK's own reader (RrdReader)."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import rerun as rr

import uuvnet
from uuvnet.app.recording import RerunRecorder, load_rrd, read_entities, reader, writer
from uuvnet.app.recording import style as recording
from uuvnet.app.replay import free_port, rerun_executable
from uuvnet.core.observe import TRANSIENT_KINDS, Event, RunSetup, UUVStatus

GREEN = np.array(recording.GREEN, dtype=np.uint8)
RED = np.array(recording.RED, dtype=np.uint8)
BLUE = np.array(recording.BLUE, dtype=np.uint8)
BROKEN = (int(UUVStatus.DEAD), int(UUVStatus.BEACON))

pytestmark = pytest.mark.filterwarnings("ignore:RRD file has no footer")


# ------------------------------------------------------------------ synthetic runs
class Synthetic:
    """A made-up run driven through the Observer hooks, keeping what it fed in."""

    def __init__(self, n: int = 6, ticks: int = 120, seed: int = 0, moving_spheres: int = 1):
        rng = np.random.default_rng(seed)
        self.n, self.dt = n, 0.3
        self.root = n - 1
        self.setup = RunSetup(
            scenario="synthetic",
            seed=seed,
            n_uuvs=n,
            root=self.root,
            dt_s=self.dt,
            workspace_m=(60.0, 60.0, 60.0),
            sphere_centers=rng.uniform(10, 50, (3, 3)),
            sphere_radii=rng.uniform(3, 6, 3),
            meshes=[(np.array([[0, 0, 0], [5, 0, 0], [0, 5, 0.0]]), np.array([[0, 1, 2]]))],
            moving_sphere_radii=np.full(moving_spheres, 2.0),
            initial_positions=rng.uniform(5, 55, (n, 3)),
        )
        self.times, self.positions, self.status, self.events = [], [], [], []
        self.moving_centers = []
        self.fault_t = {1: 9.0, 2: 12.0}  # uuv 1 dead at 9 s, uuv 2 a static beacon at 12 s
        self.rebuilt_t = 15.0
        self.ticks = ticks
        self.rng = rng
        self.messages: list[tuple[float, str, int, int]] = []
        self.tree_positions: dict[int, np.ndarray] = {}

    def event(self, obs: RerunRecorder, e: Event) -> None:
        self.events.append(e)
        if e.kind == "tree_built":  # where the fleet was last seen when the tree was built
            last = self.positions[-1] if self.positions else self.setup.initial_positions
            self.tree_positions[e.data["epoch"]] = last.copy()
        obs.on_event(e)

    def drive(self, obs: RerunRecorder) -> None:
        n = self.n
        obs.on_setup(self.setup)
        pos = self.setup.initial_positions.copy()
        self.event(obs, Event(0.0, "deployed", None, {"n": n, "root": self.root}))
        initial = [(i, i + 1) for i in range(n - 1)]
        self.event(
            obs,
            Event(0.9, "tree_built", self.root, {"epoch": 0, "root": self.root,
                                                 "edges": initial, "rebuilt": False}),
        )  # fmt: skip
        self.event(obs, Event(1.2, "start", self.root, {"epoch": 0}))
        status = np.zeros(n, dtype=int)
        faulted: set[int] = set()
        for k in range(1, self.ticks + 1):
            t = round(k * self.dt, 6)
            status = np.full(n, int(UUVStatus.MOVING)) if t > 1.2 else np.zeros(n, dtype=int)
            status[self.root] = int(UUVStatus.ARRIVED) if t > 1.2 else 0
            for u, tf in self.fault_t.items():
                if t >= tf:
                    status[u] = int(UUVStatus.DEAD if u == 1 else UUVStatus.BEACON)
                    if u not in faulted:
                        faulted.add(u)
                        kind = "dead" if u == 1 else "static_beacon"
                        self.event(obs, Event(tf, "fault", u, {"kind": kind}))
            if abs(t - self.rebuilt_t) < 1e-9:
                self.event(obs, Event(t, "fault_detected", 0, {"faulty": 1, "how": "ping"}))
                self.event(obs, Event(t, "rebuild", 0, {"epoch": 1, "root": self.root}))
                rebuilt = [(0, 3), (3, 4), (4, self.root)]
                self.event(
                    obs,
                    Event(t, "tree_built", self.root, {"epoch": 1, "root": self.root,
                                                       "edges": rebuilt, "rebuilt": True}),
                )  # fmt: skip
            step = self.rng.normal(0, 0.4, (n, 3)) * (status == UUVStatus.MOVING)[:, None]
            pos = pos + step
            if obs.wants_messages and k % 3 == 0:
                for s, r in ((0, 1), (3, 4)):
                    obs.on_message(t - 0.2, t - 0.19, "ping", s, r)
                    self.messages.append((t, "ping", s, r))
            centers = np.array([[t, 30.0, 30.0]])[: len(self.setup.moving_sphere_radii)]
            obs.on_tick(t, pos, status, centers)
            self.times.append(t)
            self.positions.append(pos.copy())
            self.status.append(status.copy())
            self.moving_centers.append(centers.copy())
        self.event(obs, Event(self.times[-1], "rendezvous", self.root, {}))
        obs.on_finish(None)
        self.times = np.array(self.times)
        self.positions = np.array(self.positions)
        self.status = np.array(self.status)


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    path = tmp_path_factory.mktemp("syn") / "synthetic.rrd"
    run = Synthetic()
    run.drive(RerunRecorder(path, show_messages=True, trail_s=6.0, chunk_ticks=25))
    return run, path, load_rrd(path)


# ---------------------------------------------------------------------- real runs
QUICK_FAULTS = {"faults.schedule": [{"time_s": 8.0, "kind": "dead", "count": 3}]}


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    path = tmp_path_factory.mktemp("quick") / "quick.rrd"
    result = uuvnet.run("quick", seed=1, observers=[RerunRecorder(path)])
    return result, path, load_rrd(path)


@pytest.fixture(scope="module")
def quick_fault(tmp_path_factory):
    path = tmp_path_factory.mktemp("quick_fault") / "fault.rrd"
    result = uuvnet.run("quick", seed=2, observers=[RerunRecorder(path)], overrides=QUICK_FAULTS)
    return result, path, load_rrd(path)


def _tick_index(rec_times: np.ndarray, t: float) -> int:
    k = int(np.argmin(np.abs(rec_times - t)))
    assert abs(rec_times[k] - t) < 1e-6, f"no recorded tick at t = {t}"
    return k


# --------------------------------------------------------------------------- tests
def test_synthetic_positions_equal_what_was_logged(synthetic):
    run, _, rec = synthetic
    # the set-up frame at t = 0 plus every tick
    assert len(rec.times) == len(run.times) + 1
    assert rec.times[0] == 0.0
    np.testing.assert_allclose(rec.positions[0], run.setup.initial_positions, atol=1e-4)
    for k in (0, 1, 24, 25, 26, 57, len(run.times) - 1):  # across chunk boundaries
        j = _tick_index(rec.times, run.times[k])
        np.testing.assert_allclose(rec.positions[j], run.positions[k], atol=1e-4)
        np.testing.assert_array_equal(rec.status[j], run.status[k])
    np.testing.assert_allclose(rec.times[1:], run.times, atol=1e-9)


def test_positions_read_with_plain_rrdreader(synthetic):
    """Independently of uuvnet's reader: scan the chunks of /world/uuvs by hand."""
    run, path, _ = synthetic
    want = {round(t, 6): p for t, p in zip(run.times, run.positions, strict=True)}
    seen = 0
    reader = rr.chunk.RrdReader(path)
    assert [s.kind for s in reader.recordings()] == ["recording"]
    for chunk in reader.stream().to_chunks():
        if str(chunk.entity_path) != "/world/uuvs" or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        if "Points3D:positions" not in batch.schema.names:
            continue
        t_ns = batch.column("sim_time").cast("int64").to_pylist()
        positions = batch.column("Points3D:positions").to_pylist()
        for t, p in zip(t_ns, positions, strict=True):
            key = round(t * 1e-9, 6)
            if key in want:
                np.testing.assert_allclose(np.array(p), want[key], atol=1e-4)
                seen += 1
    assert seen == len(run.times)


def test_colours_root_and_broken_after_fault(synthetic):
    run, _, rec = synthetic
    for k, t in enumerate(rec.times):
        for u in range(run.n):
            broken = u in run.fault_t and t >= run.fault_t[u]
            want = RED if broken else GREEN
            np.testing.assert_array_equal(rec.colors[k, u], want, err_msg=f"u{u} at t={t}")
            assert (rec.status[k, u] in BROKEN) == broken
    # the root: bigger point, and a box at its position on every tick
    assert np.all(rec.radii[:, run.root] > rec.radii[:, 0])
    np.testing.assert_allclose(rec.root_times, rec.times)
    np.testing.assert_allclose(rec.root_positions, rec.positions[:, run.root], atol=1e-4)
    assert set(rec.root_labels) == {f"root u{run.root}"}


def test_every_event_in_the_text_log(synthetic):
    run, _, rec = synthetic
    got = sorted((round(e["t"], 6), e["kind"], e["text"]) for e in rec.events)
    want = sorted((round(e.t, 6), e.kind, e.describe()) for e in run.events)
    assert got == want
    levels = {e["kind"]: e["level"] for e in rec.events}
    assert levels["fault"] == "WARN" and levels["deployed"] == "INFO"


def test_trees_initial_blue_rebuilt_red(synthetic, tmp_path):
    run, path, rec = synthetic
    trees = {tr["rebuilt"]: tr for tr in rec.trees}
    assert set(trees) == {False, True}
    built = {e.data["rebuilt"]: e for e in run.events if e.kind == "tree_built"}
    for rebuilt, tree in trees.items():
        e = built[rebuilt]
        assert tree["t"] == pytest.approx(e.t)
        assert tree["edges"] == e.data["edges"]
        assert tree["root"] == run.root and tree["epoch"] == e.data["epoch"]
        # segments join child and parent where they were when the tree was built
        pos = run.tree_positions[e.data["epoch"]]
        for (c, p), seg in zip(tree["edges"], tree["segments"], strict=True):
            np.testing.assert_allclose(seg, pos[[c, p]], atol=1e-4)
    ents = read_entities(path)
    for entity, colour in (("world/tree/initial", BLUE), ("world/tree/rebuilt", RED)):
        rows = [r for r in ents[entity] if r.get("LineStrips3D:colors") is not None]
        colours = reader._unpack_rgba(rows[0]["LineStrips3D:colors"])
        assert (colours == colour).all()


def test_trails_are_the_segments_each_uuv_moved(synthetic):
    run, _, rec = synthetic
    times, strips = rec.trails[0]
    moved_pairs = 0
    prev = run.setup.initial_positions
    by_t = {round(t, 6): s for t, s in zip(times, strips, strict=True)}
    for t, pos in zip(run.times, run.positions, strict=True):
        moved = np.linalg.norm(pos - prev, axis=1) > 1e-9
        moved_pairs += int(moved.sum())
        if moved.any():
            seg = by_t[round(t, 6)]
            np.testing.assert_allclose(seg[:, 0], prev[moved], atol=1e-4)
            np.testing.assert_allclose(seg[:, 1], pos[moved], atol=1e-4)
        prev = pos
    assert sum(len(s) for s in strips) == moved_pairs
    # every fading tier holds the same segments
    assert set(rec.trails) == set(range(recording.TRAIL_TIERS))
    for j in rec.trails:
        assert sum(len(s) for s in rec.trails[j][1]) == moved_pairs


def test_scalars_static_scene_and_messages(synthetic):
    run, _, rec = synthetic
    t, travelling = rec.stats["travelling"]
    np.testing.assert_allclose(t[1:], run.times)
    np.testing.assert_array_equal(travelling[1:], (run.status == UUVStatus.MOVING).sum(axis=1))
    np.testing.assert_array_equal(rec.stats["broken"][1][1:], np.isin(run.status, BROKEN).sum(1))
    np.testing.assert_allclose(rec.sphere_centers, run.setup.sphere_centers, atol=1e-4)
    np.testing.assert_allclose(rec.sphere_radii, run.setup.sphere_radii, atol=1e-4)
    assert len(rec.meshes) == 1 and rec.meshes[0][1].tolist() == [[0, 1, 2]]
    assert rec.meta["n_uuvs"] == run.n and rec.meta["scenario"] == "synthetic"
    # messages: one arrow per delivery, drawn on the tick it arrived in
    times, origins = rec.messages
    arrows = {round(t, 6): o for t, o in zip(times, origins, strict=True)}
    for t, _kind, s, _r in run.messages:
        k = _tick_index(rec.times, t)
        assert any(np.allclose(o, rec.positions[k, s], atol=1e-4) for o in arrows[round(t, 6)])
    assert sum(len(o) for o in origins) == len(run.messages)


def test_blueprint_lays_out_3d_log_and_plot(synthetic):
    _, path, _ = synthetic
    reader = rr.chunk.RrdReader(path)
    (bp,) = reader.blueprints()
    classes, ranges = set(), []
    for chunk in reader.stream(store=bp).to_chunks():
        batch = chunk.to_record_batch()
        if "ViewBlueprint:class_identifier" in batch.schema.names:
            classes.update(v[0] for v in batch.column("ViewBlueprint:class_identifier").to_pylist())
        if "VisibleTimeRanges:ranges" in batch.schema.names:
            ranges += [str(chunk.entity_path)]
    assert {"3D", "TextLog", "TimeSeries"} <= classes
    assert len(ranges) == recording.TRAIL_TIERS  # one fading window per trail tier


def test_rerun_cli_verifies_the_file(synthetic, quick):
    wrapper = Path(sys.executable).with_name("rerun")
    exe = str(wrapper) if wrapper.exists() else rerun_executable()
    for path in (synthetic[1], quick[1]):
        proc = subprocess.run([exe, "rrd", "verify", str(path)], capture_output=True, timeout=120)
        assert proc.returncode == 0, proc.stderr.decode()[-2000:]


def test_without_messages_no_arrows_and_no_message_hook(tmp_path):
    obs = RerunRecorder(tmp_path / "a.rrd", trail_s=0)
    assert obs.wants_messages is False
    Synthetic(ticks=20).drive(obs)
    rec = load_rrd(tmp_path / "a.rrd")
    assert rec.messages is None and rec.trails == {}
    assert "world/messages" not in rec.entity_paths


def test_recorder_refuses_misuse(tmp_path):
    with pytest.raises(ValueError, match="path, a live target"):
        RerunRecorder()
    with pytest.raises(ValueError, match="realtime_factor"):
        RerunRecorder(tmp_path / "x.rrd", realtime_factor=0)
    obs = RerunRecorder(tmp_path / "b.rrd")
    run = Synthetic(ticks=5)
    run.drive(obs)
    with pytest.raises(RuntimeError, match="one run"):
        obs.on_setup(run.setup)


def test_two_recorders_in_one_process_are_independent(tmp_path):
    a, b = Synthetic(seed=1, ticks=30), Synthetic(seed=2, ticks=40)
    ra, rb = RerunRecorder(tmp_path / "a.rrd"), RerunRecorder(tmp_path / "b.rrd")
    assert ra.rec.get_recording_id() != rb.rec.get_recording_id()
    a.drive(ra)
    b.drive(rb)
    la, lb = load_rrd(tmp_path / "a.rrd"), load_rrd(tmp_path / "b.rrd")
    assert len(la.times) == 31 and len(lb.times) == 41
    np.testing.assert_allclose(la.positions[-1], a.positions[-1], atol=1e-4)
    np.testing.assert_allclose(lb.positions[-1], b.positions[-1], atol=1e-4)


# ----------------------------------------------------------------- end to end
def test_quick_run_positions_equal_world_truth(quick):
    result, _, rec = quick
    assert result.success
    T = len(result.times)
    assert len(rec.times) == T + 1  # plus the deployed fleet at t = 0
    np.testing.assert_allclose(rec.positions[0], result.setup.initial_positions, atol=1e-4)
    for k in sorted({0, 1, T // 4, T // 2, (3 * T) // 4, T - 1}):
        j = _tick_index(rec.times, result.times[k])
        np.testing.assert_allclose(rec.positions[j], result.trajectory[k], atol=1e-4)
        np.testing.assert_array_equal(rec.status[j], result.status[k])
    moving = (result.status == UUVStatus.MOVING).sum(axis=1)
    np.testing.assert_array_equal(rec.stats["travelling"][1][1:], moving)


def test_quick_run_every_event_and_the_tree(quick):
    result, _, rec = quick
    # the recording holds every event; the run keeps all but the transient kinds
    got = sorted((round(e["t"], 6), e["kind"], e["text"]) for e in rec.events
                 if e["kind"] not in TRANSIENT_KINDS)  # fmt: skip
    want = sorted((round(e.t, 6), e.kind, e.describe()) for e in result.events)
    assert got == want
    kinds = {e["kind"] for e in rec.events}
    assert {"deployed", "tree_built", "start", "encounter", "arrived", "rendezvous"} <= kinds
    built = [e for e in result.events if e.kind == "tree_built"]
    assert [tr["edges"] for tr in rec.trees] == [e.data["edges"] for e in built]
    assert rec.meta["summary"]["rendezvous_time_s"] == pytest.approx(result.rendezvous_time_s)
    # the root is marked where the world has it
    k = rec.index_at(result.times[-1])
    root = result.summary["root"]
    np.testing.assert_allclose(rec.root_positions[-1], result.trajectory[-1][root], atol=1e-4)
    assert rec.radii[k, root] > np.median(rec.radii[k])


def test_quick_fault_run_broken_uuvs_red_after_their_fault(quick_fault):
    result, _, rec = quick_fault
    faults = {e.uuv: e.t for e in result.events if e.kind == "fault"}
    assert len(faults) == 3 and set(faults) == set(result.summary["faulty"])
    dt = result.setup.dt_s
    for u, tf in faults.items():
        after = rec.times > tf + dt / 2
        before = rec.times < tf - 1e-9
        assert after.any() and before.any()
        assert (rec.colors[after, u] == RED).all(), f"u{u} not red after its fault at {tf}"
        assert (rec.colors[before, u] == GREEN).all()
        assert np.isin(rec.status[after, u], BROKEN).all()
    healthy = [u for u in range(result.summary["n_uuvs"]) if u not in faults]
    assert (rec.colors[:, healthy] == GREEN).all()
    fault_lines = [e for e in rec.events if e["kind"] == "fault"]
    fault_times = sorted(round(t, 6) for t in faults.values())
    assert sorted(round(e["t"], 6) for e in fault_lines) == fault_times
    assert rec.stats["broken"][1][-1] == 3


# ---------------------------------------------------------------------- live mode
def _grpc_server(tmp_path: Path) -> tuple[subprocess.Popen, int, Path]:
    port = free_port()
    out = tmp_path / "live.rrd"
    proc = subprocess.Popen(
        [rerun_executable(), "--serve-grpc", "--bind", "127.0.0.1", "--port", str(port),
         "--save", str(out)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
    )  # fmt: skip
    return proc, port, out


def _wait_listening(port: int, proc: subprocess.Popen, timeout_s: float = 30.0) -> None:
    import socket

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        assert proc.poll() is None, "rerun --serve-grpc exited"
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout=0.1)
    raise TimeoutError(f"nothing listening on {port}")


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)


def test_live_stream_reaches_a_viewer_server_paced_by_realtime_factor(tmp_path):
    proc, port, out = _grpc_server(tmp_path)
    try:
        _wait_listening(port, proc)
        run = Synthetic(ticks=40)
        factor = 12.0
        obs = RerunRecorder(
            None, live=f"rerun+http://127.0.0.1:{port}/proxy", realtime_factor=factor
        )
        t0 = time.perf_counter()
        run.drive(obs)
        wall = time.perf_counter() - t0
        span = run.times[-1] - run.times[0]
        assert wall >= span / factor - 1e-3, (wall, span / factor)
        # the server writes what it receives: wait (bounded) until every tick arrived
        deadline = time.monotonic() + 30
        rec = None
        while time.monotonic() < deadline:
            try:
                rec = load_rrd(out)
                if len(rec.times) == len(run.times) + 1 and len(rec.events) == len(run.events):
                    break
            except (ValueError, OSError):
                pass
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(timeout=0.2)
        assert rec is not None and len(rec.times) == len(run.times) + 1
        np.testing.assert_allclose(rec.positions[1:], run.positions, atol=1e-4)
        assert len(rec.events) == len(run.events)
    finally:
        _stop(proc)


def test_live_web_starts_a_web_viewer_that_outlives_the_run(tmp_path, capfd):
    import urllib.request

    obs = RerunRecorder(tmp_path / "also.rrd", live="web")
    try:
        run = Synthetic(ticks=15)
        run.drive(obs)
        assert obs.live_viewer_pid is not None and obs.live_viewer_url is not None
        err = capfd.readouterr().err
        assert obs.live_viewer_url in err and f"kill -- -{obs.live_viewer_pid}" in err
        assert obs.live_url.startswith("rerun+http://127.0.0.1:")
        web_port = int(obs.live_viewer_url.split(":")[2].split("/")[0])
        with urllib.request.urlopen(f"http://127.0.0.1:{web_port}/", timeout=10) as resp:
            assert resp.status == 200  # still serving after on_finish
        # the file sink got the same stream
        assert len(load_rrd(tmp_path / "also.rrd").times) == len(run.times) + 1
    finally:
        if obs.live_viewer_pid is not None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(obs.live_viewer_pid, signal.SIGTERM)


def test_live_target_must_be_known():
    with pytest.raises(ValueError, match="live target"):
        RerunRecorder(live="somewhere")


def test_big_fleets_are_sent_in_smaller_chunks(tmp_path, monkeypatch):
    monkeypatch.setattr(writer, "MAX_BUFFERED_POINTS", 24)  # 6 UUVs: 4 ticks a chunk
    run = Synthetic(ticks=30)
    obs = RerunRecorder(tmp_path / "c.rrd")
    run.drive(obs)
    assert obs._chunk == 4
    chunks = [
        c
        for c in rr.chunk.RrdReader(tmp_path / "c.rrd").stream().to_chunks()
        if str(c.entity_path) == "/world/uuvs" and not c.is_static
    ]
    assert sum(c.num_rows for c in chunks) == 31
    rec = load_rrd(tmp_path / "c.rrd")
    np.testing.assert_allclose(rec.positions[1:], run.positions, atol=1e-4)
    moved = (np.linalg.norm(np.diff(rec.positions, axis=0), axis=2) > 1e-9).sum()
    assert sum(len(s) for s in rec.trails[0][1]) == moved  # no segment lost between chunks


def _eye(blueprint) -> tuple[np.ndarray, np.ndarray]:
    """The first camera's position and look target in a blueprint made by make_blueprint."""
    eye = blueprint.root_container.contents[0].properties["EyeControls3D"]
    pos = np.asarray(eye.position.as_arrow_array().to_pylist(), dtype=float).reshape(3)
    target = np.asarray(eye.look_target.as_arrow_array().to_pylist(), dtype=float).reshape(3)
    return pos, target


def test_first_camera_frames_the_fleet_not_the_box(tmp_path, monkeypatch):
    fleet = np.array([[90.0, 0.0, 100.0], [130.0, 60.0, 150.0], [110.0, 30.0, 120.0]])
    extent = float(np.linalg.norm(fleet.max(axis=0) - fleet.min(axis=0)))
    centre = (fleet.min(axis=0) + fleet.max(axis=0)) / 2

    def frames_fleet(bp) -> bool:
        pos, target = _eye(bp)
        return np.allclose(target, centre) and np.linalg.norm(pos - target) < 2.0 * extent

    assert frames_fleet(writer.make_blueprint(10.0, (200.0, 200.0, 200.0), fleet))
    # negative control: the workspace framing (no fleet given) fails the same check
    assert not frames_fleet(writer.make_blueprint(10.0, (200.0, 200.0, 200.0)))
    # the recorder hands the deployed fleet to the blueprint
    seen = {}
    real = writer.make_blueprint

    def spy(*args, **kwargs):
        seen["args"] = args
        return real(*args, **kwargs)

    monkeypatch.setattr(writer, "make_blueprint", spy)
    result = uuvnet.run("quick", seed=0, observers=[RerunRecorder(tmp_path / "r.rrd")])
    np.testing.assert_allclose(seen["args"][2], result.setup.initial_positions)
