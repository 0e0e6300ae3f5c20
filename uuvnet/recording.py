"""Record a run in Rerun (.rrd files or a live viewer) and read recordings back.

:class:`RerunRecorder` is an :class:`~uuvnet.observe.Observer`. It buffers every tick in
numpy and sends it with Rerun's columnar API (``send_columns``) in chunks, so recording
stays cheap; a live recorder flushes often so the viewer follows the run. Every recorder
has its own :class:`rerun.RecordingStream`, so one process can record many runs.

:func:`load_rrd` reads a recording back with the SDK's own reader
(``rerun.chunk.RrdReader``) into numpy arrays; tests and :mod:`uuvnet.plotting` use it.
See ``docs/recording.md`` for the entity paths, colours and timelines.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.compute  # noqa: F401  (rerun imports it lazily on the first AnnotationContext)
import rerun as rr
import rerun.blueprint as rrb

from uuvnet.observe import Event, Observer, RunSetup, UUVStatus

TIMELINE = "sim_time"
APPLICATION_ID = "uuvnet"

# Entity paths.
WORLD = "world"
UUVS = "world/uuvs"
ROOT = "world/root"
TRAILS = "world/trails"
TREE_INITIAL = "world/tree/initial"
TREE_REBUILT = "world/tree/rebuilt"
MESSAGES = "world/messages"
SPHERES = "world/obstacles/spheres"
MESHES = "world/obstacles/meshes"
MOVING = "world/obstacles/moving"
WORKSPACE = "world/workspace"
EVENTS = "events"
STATS = "stats"
META = "meta"

# Colours (RGBA, sRGB).
GREEN = (30, 190, 50, 255)  # healthy UUV
RED = (225, 30, 30, 255)  # broken UUV (DEAD or BEACON); rebuilt tree
BLUE = (30, 80, 235, 255)  # initial tree
ROOT_COLOR = (255, 170, 0, 255)  # box around the root
SPHERE_COLOR = (120, 135, 160, 140)
MESH_COLOR = (140, 120, 100, 255)
MOVING_COLOR = (170, 110, 200, 255)
WORKSPACE_COLOR = (150, 150, 150, 255)
BACKGROUND = (250, 250, 250, 255)
ARRIVED_SERIES = (0, 140, 170, 255)  # teal, so green in the viewer means a UUV

STATUS_COLORS = np.array(
    [GREEN, GREEN, GREEN, RED, RED], dtype=np.uint8
)  # indexed by UUVStatus code
BROKEN = (int(UUVStatus.DEAD), int(UUVStatus.BEACON))

EVENT_LEVELS = {
    "fault": "WARN",
    "fault_detected": "WARN",
    "stop": "WARN",
    "rebuild": "WARN",
    "power_raised": "WARN",
    "theorem1_violation": "ERROR",
    "timeout": "ERROR",
}

TRAIL_TIERS = 3  # trails fade in this many steps towards the background colour
MAX_BUFFERED_POINTS = 250_000  # UUV positions buffered before a columnar send


def uuv_palette(n: int) -> np.ndarray:
    """``n`` distinct RGBA colours (uint8, (n, 4)), one per UUV, for trails and paths.

    Hues step by the golden angle (neighbouring ids far apart), two brightness levels.
    """
    i = np.arange(n)
    h = (i * 0.6180339887 + 0.05) % 1.0
    s = np.full(n, 0.85)
    v = np.where(i % 2 == 0, 0.9, 0.65)
    k = np.stack([(5 + h * 6) % 6, (3 + h * 6) % 6, (1 + h * 6) % 6], axis=1)
    rgb = v[:, None] - v[:, None] * s[:, None] * np.clip(np.minimum(k, 4 - k), 0, 1)
    rgba = np.concatenate([rgb, np.ones((n, 1))], axis=1)
    return np.round(rgba * 255).astype(np.uint8)


def _fade(colors: np.ndarray, f: float) -> np.ndarray:
    """Blend RGBA colours towards the background by ``f`` in [0, 1]."""
    bg = np.asarray(BACKGROUND, dtype=float)
    out = colors.astype(float) * (1.0 - f) + bg * f
    out[:, 3] = 255
    return np.round(out).astype(np.uint8)


def _box_strips(size: tuple[float, float, float]) -> list[np.ndarray]:
    """The 12 edges of the box [0, size] as line strips."""
    sx, sy, sz = size
    c = np.array([[x, y, z] for x in (0, sx) for y in (0, sy) for z in (0, sz)], dtype=float)
    strips = []
    for i in range(8):
        for j in range(i + 1, 8):
            if np.count_nonzero(c[i] != c[j]) == 1:
                strips.append(np.stack([c[i], c[j]]))
    return strips


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def make_blueprint(
    trail_s: float = 10.0, workspace_m: tuple[float, float, float] | None = None
) -> rrb.Blueprint:
    """The default layout: 3D view, event log and a plot of UUVs still travelling.

    Trails are per-tick segments; each trail tier is shown over its own window of the
    last ``trail_s`` seconds (a visible-time-range override), newest tier darkest. With
    ``workspace_m`` the camera starts above the box's south-west corner, looking at its
    centre.
    """
    overrides: dict[str, Any] = {}
    if trail_s > 0:
        step = trail_s / TRAIL_TIERS
        for j in range(TRAIL_TIERS):
            overrides[f"{TRAILS}/{j}"] = rrb.VisibleTimeRanges(
                timeline=TIMELINE,
                start=rrb.TimeRangeBoundary.cursor_relative(seconds=-(j + 1) * step),
                end=rrb.TimeRangeBoundary.cursor_relative(seconds=-j * step),
            )
    eye = None
    if workspace_m is not None:
        w = np.asarray(workspace_m, dtype=float)
        center = w / 2.0
        eye = rrb.EyeControls3D(
            position=center + w * np.array([-1.2, -1.0, -1.0]),  # -z is up (NED)
            look_target=center,
            eye_up=[0.0, 0.0, -1.0],
        )
    view3d = rrb.Spatial3DView(
        name="fleet",
        origin=f"/{WORLD}",
        background=BACKGROUND[:3],
        overrides=overrides or None,
        eye_controls=eye,
    )
    log_columns = rrb.TextLogColumns(
        text_log_columns=[
            rrb.components.TextLogColumn("LogLevel"),
            rrb.components.TextLogColumn("Body"),
            rrb.components.TextLogColumn("EntityPath", visible=False),
        ]
    )
    side = rrb.Vertical(
        rrb.TextLogView(name="events", origin=f"/{EVENTS}", columns=log_columns),
        rrb.TimeSeriesView(name="UUVs", origin=f"/{STATS}"),
        row_shares=[3, 2],
    )
    return rrb.Blueprint(rrb.Horizontal(view3d, side, column_shares=[3, 1]))


class RerunRecorder(Observer):
    """Record a run to an .rrd file and/or stream it live to a Rerun viewer.

    Parameters
    ----------
    path:
        The .rrd file to write (``None``: no file, live only).
    live:
        ``None`` (no live viewer); ``"spawn"``: start the native viewer and stream to it
        (with no display, a web viewer on 127.0.0.1 instead, as ``"web"``); ``"web"``:
        start ``rerun --serve-web`` on 127.0.0.1, print its URL, stream to it (the server
        outlives the run); or the gRPC URL ``rerun+http://HOST:PORT/proxy`` of a viewer
        or ``rerun --serve-web`` / ``--serve-grpc`` server already running.
    show_messages:
        Also draw every delivered message as an arrow (sender to receiver) at the tick it
        was delivered in. Makes the simulation call :meth:`on_message`, which costs time.
    trail_s:
        Length of the fading trails in simulation seconds (0 turns trails off).
    realtime_factor:
        With a live viewer, pace the run on the wall clock: one simulation second takes
        ``1 / realtime_factor`` wall seconds (``None``: as fast as possible).
    uuv_radius_m:
        Radius of the UUV points (the root's box is about twice as large).
    chunk_ticks:
        Ticks buffered before a columnar send (fewer for big fleets, so that at most
        :data:`MAX_BUFFERED_POINTS` positions wait; a live recorder sends every
        ``live_flush_s`` wall seconds).
    recording_name:
        Name shown in the viewer (default ``"<scenario> seed <seed>"``).

    Attributes set when live: ``live_url`` (the gRPC URL streamed to) and, for the web
    viewer, ``live_viewer_url`` (the page to open) and ``live_viewer_pid`` (its process
    group, which outlives the run).
    """

    def __init__(
        self,
        path: str | Path | None = None,
        *,
        live: str | None = None,
        show_messages: bool = False,
        trail_s: float = 10.0,
        realtime_factor: float | None = None,
        uuv_radius_m: float = 0.6,
        chunk_ticks: int = 1000,
        live_flush_s: float = 0.1,
        recording_name: str | None = None,
    ) -> None:
        if path is None and live is None:
            raise ValueError("RerunRecorder needs a path, a live target, or both")
        if live is not None and live not in ("spawn", "web") and "://" not in live:
            raise ValueError(
                f"live target {live!r}: expected 'spawn', 'web' or rerun+http://HOST:PORT/proxy"
            )
        if realtime_factor is not None and not realtime_factor > 0:
            raise ValueError(f"realtime_factor must be > 0, got {realtime_factor}")
        if trail_s < 0:
            raise ValueError(f"trail_s must be >= 0, got {trail_s}")
        self.path = None if path is None else Path(path)
        self.live = live
        self.show_messages = bool(show_messages)
        self.wants_messages = self.show_messages
        self.trail_s = float(trail_s)
        self.realtime_factor = realtime_factor
        self.uuv_radius_m = float(uuv_radius_m)
        self.chunk_ticks = max(1, int(chunk_ticks))
        self.live_flush_s = float(live_flush_s)
        self.recording_name = recording_name
        self.live_url: str | None = None  # where the live stream goes
        self.live_viewer_url: str | None = None  # web viewer page, for live "web"
        self.live_viewer_pid: int | None = None  # its process (group) id
        self.rec = rr.RecordingStream(APPLICATION_ID, recording_id=uuid.uuid4())
        self._setup: RunSetup | None = None
        self._finished = False
        self._reset_buffers()
        self._last_positions: np.ndarray | None = None
        self._root = -1
        self._n_ticks = 0
        self._wall0: float | None = None
        self._sim0 = 0.0
        self._last_flush_wall = 0.0
        self._message_kinds: dict[str, int] = {}
        self._prev_pos: np.ndarray | None = None

    # ----------------------------------------------------------------- buffers
    def _reset_buffers(self) -> None:
        self._t: list[float] = []
        self._pos: list[np.ndarray] = []
        self._status: list[np.ndarray] = []
        self._roots: list[int] = []
        self._moving: list[np.ndarray] = []
        self._msgs: list[list[tuple[int, int, int]]] = []
        self._events: list[tuple[float, str, str, str]] = []
        self._pending_msgs: list[tuple[int, int, int]] = []

    def _open_sinks(self, blueprint: rrb.Blueprint) -> None:
        sinks: list[Any] = []
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            sinks.append(rr.FileSink(str(self.path)))
        if self.live is not None:
            self.live_url = self._start_viewer(self.live)
            sinks.append(rr.GrpcSink(self.live_url))
        self.rec.set_sinks(*sinks)
        # active and default: a live viewer that already knows the application switches too
        self.rec.send_blueprint(blueprint, make_active=True, make_default=True)

    def _start_viewer(self, live: str) -> str:
        """The gRPC URL to stream to; starts a viewer for ``"spawn"`` and ``"web"``."""
        from uuvnet.replay import WebViewerServer, free_port, has_display, rerun_executable

        if live == "spawn" and has_display():
            port = free_port()
            rr.spawn(
                port=port, connect=False, executable_path=rerun_executable(), recording=self.rec
            )
            return f"rerun+http://127.0.0.1:{port}/proxy"
        if live in ("spawn", "web"):
            # no display (or asked for): a web viewer on 127.0.0.1 that outlives the run
            server = WebViewerServer(None, log=subprocess.DEVNULL).start()
            self.live_viewer_url = server.url
            self.live_viewer_pid = server.pid
            print(
                f"Live Rerun web viewer: {server.url}\n"
                f"(it keeps running after the run; stop it with: kill -- -{server.pid})",
                file=sys.stderr,
                flush=True,
            )
            return server.grpc_url
        if not live.startswith(("rerun://", "rerun+http://", "rerun+https://")):
            raise ValueError(
                f"live target {live!r}: expected 'spawn', 'web' or a gRPC URL "
                "rerun+http://HOST:PORT/proxy"
            )
        return live

    # ------------------------------------------------------------------- hooks
    def on_setup(self, setup: RunSetup) -> None:
        """Open the sinks, send the blueprint and the static scene."""
        if self._setup is not None or self._finished:
            raise RuntimeError("a RerunRecorder records one run; make a new one per run")
        self._setup = setup
        self._root = int(setup.root)
        self._palette = uuv_palette(setup.n_uuvs)
        # big fleets send smaller chunks: at most about MAX_BUFFERED_POINTS positions buffered
        self._chunk = max(1, min(self.chunk_ticks, MAX_BUFFERED_POINTS // max(1, setup.n_uuvs)))
        self._open_sinks(make_blueprint(self.trail_s, setup.workspace_m))
        rec = self.rec
        name = self.recording_name or f"{setup.scenario} seed {setup.seed}"
        rec.send_recording_name(name)

        rec.log(WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_DOWN, static=True)  # NED
        rec.log(
            META,
            rr.AnyValues(
                scenario=setup.scenario,
                seed=int(setup.seed),
                n_uuvs=int(setup.n_uuvs),
                root=int(setup.root),
                dt_s=float(setup.dt_s),
                workspace_m=np.asarray(setup.workspace_m, dtype=float),
            ),
            static=True,
        )
        rec.log(
            WORKSPACE,
            rr.LineStrips3D(_box_strips(setup.workspace_m), colors=WORKSPACE_COLOR, radii=0.15),
            static=True,
        )
        if len(setup.sphere_radii):
            r = np.asarray(setup.sphere_radii, dtype=float)
            rec.log(
                SPHERES,
                rr.Ellipsoids3D(
                    centers=np.asarray(setup.sphere_centers, dtype=float),
                    half_sizes=np.repeat(r[:, None], 3, axis=1),
                    colors=SPHERE_COLOR,
                    fill_mode=rr.components.FillMode.TransparentFillMajorWireframe,
                ),
                static=True,
            )
        for i, (vertices, faces) in enumerate(setup.meshes):
            rec.log(
                f"{MESHES}/{i}",
                rr.Mesh3D(
                    vertex_positions=np.asarray(vertices, dtype=np.float32),
                    triangle_indices=np.asarray(faces, dtype=np.uint32),
                    albedo_factor=MESH_COLOR,
                ),
                static=True,
            )
        self._n_moving = len(setup.moving_sphere_radii)
        if self._n_moving:
            r = np.asarray(setup.moving_sphere_radii, dtype=float)
            rec.log(
                MOVING,
                rr.Ellipsoids3D.from_fields(
                    half_sizes=np.repeat(r[:, None], 3, axis=1),
                    colors=MOVING_COLOR,
                    fill_mode=rr.components.FillMode.Solid,
                ),
                static=True,
            )
        rec.log(
            UUVS,
            rr.AnnotationContext(
                [
                    rr.AnnotationInfo(id=int(s), label=s.name, color=STATUS_COLORS[s])
                    for s in UUVStatus
                ]
            ),
            static=True,
        )
        rec.log(
            UUVS,
            rr.Points3D.from_fields(
                labels=[f"u{i}" for i in range(setup.n_uuvs)], show_labels=False
            ),
            static=True,
        )
        for name_, color in (("travelling", BLUE), ("broken", RED), ("arrived", ARRIVED_SERIES)):
            rec.log(f"{STATS}/{name_}", rr.SeriesLines(names=name_, colors=color), static=True)

        # the deployed fleet at t = 0 (overwritten if the first tick is at t = 0)
        n = setup.n_uuvs
        pos0 = np.asarray(setup.initial_positions, dtype=float)
        centers0 = np.zeros((self._n_moving, 3))
        self._append(0.0, pos0, np.zeros(n, dtype=np.int8), centers0)

    def _append(
        self, t: float, positions: np.ndarray, status: np.ndarray, centers: np.ndarray
    ) -> None:
        self._t.append(float(t))
        self._pos.append(np.array(positions, dtype=float, copy=True))
        self._status.append(np.array(status, dtype=np.int8, copy=True))
        self._roots.append(self._root)
        if self._n_moving:
            self._moving.append(np.array(centers, dtype=float, copy=True))
        self._msgs.append(self._pending_msgs)
        self._pending_msgs = []
        self._last_positions = self._pos[-1]
        self._n_ticks += 1

    def on_tick(
        self,
        t: float,
        positions: np.ndarray,
        status: np.ndarray,
        moving_sphere_centers: np.ndarray,
    ) -> None:
        """Buffer one tick; send a chunk when the buffer is full (or often when live)."""
        if self._setup is None:
            raise RuntimeError("on_tick before on_setup")
        if self._n_ticks == 1 and self._t and abs(t - self._t[-1]) < 1e-12:
            # the simulation reports t = 0 itself: replace the set-up frame
            self._t.pop()
            self._pos.pop()
            self._status.pop()
            self._roots.pop()
            if self._n_moving:
                self._moving.pop()
            self._pending_msgs = self._msgs.pop() + self._pending_msgs
            self._n_ticks -= 1
        self._append(t, positions, status, moving_sphere_centers)
        if self.live is not None:
            self._pace(t)
            now = time.perf_counter()
            if now - self._last_flush_wall >= self.live_flush_s:
                self._flush()
                self._last_flush_wall = now
        elif len(self._t) >= self._chunk:
            self._flush()

    def _pace(self, t: float) -> None:
        """Hold the run back to ``realtime_factor`` x wall-clock speed (live only)."""
        if self.realtime_factor is None:
            return
        now = time.perf_counter()
        if self._wall0 is None:
            self._wall0, self._sim0 = now, t
            return
        target = self._wall0 + (t - self._sim0) / self.realtime_factor
        if target > now:
            time.sleep(target - now)

    def on_event(self, event: Event) -> None:
        """Buffer the event's log line; draw trees and track the root."""
        if self._setup is None:
            raise RuntimeError("on_event before on_setup")
        level = EVENT_LEVELS.get(event.kind, "INFO")
        self._events.append((float(event.t), event.kind, event.describe(), level))
        if event.kind in ("tree_built", "rebuild") and event.data.get("root") is not None:
            self._root = int(event.data["root"])
        if event.kind == "tree_built":
            self._log_tree(event)
        if len(self._events) >= self.chunk_ticks:
            self._flush_events()

    def on_message(
        self, t_sent: float, t_arrival: float, kind: str, sender: int, receiver: int
    ) -> None:
        """Remember a delivered message for the next tick's arrows."""
        if not self.show_messages:
            return
        k = self._message_kinds.setdefault(kind, len(self._message_kinds))
        self._pending_msgs.append((k, int(sender), int(receiver)))

    def on_finish(self, result: Any) -> None:
        """Send everything still buffered and close the file / connection."""
        if self._finished:
            return
        self._flush()
        if result is not None and getattr(result, "summary", None) is not None:
            summary = json.dumps(_plain(result.summary), indent=1, default=str)
            self.rec.log(f"{META}/summary", rr.TextDocument(summary), static=True)
        self.close()

    def close(self) -> None:
        """Flush and close the sinks (``on_finish`` calls this)."""
        if self._finished:
            return
        self._finished = True
        self._flush()
        self.rec.flush()
        self.rec.disconnect()

    # ----------------------------------------------------------------- sending
    def _log_tree(self, event: Event) -> None:
        edges = [(int(c), int(p)) for c, p in event.data.get("edges", [])]
        pos = self._last_positions
        if pos is None:
            return
        rebuilt = bool(event.data.get("rebuilt", False))
        path = TREE_REBUILT if rebuilt else TREE_INITIAL
        color = RED if rebuilt else BLUE
        child = np.array([c for c, _ in edges], dtype=np.int64)
        parent = np.array([p for _, p in edges], dtype=np.int64)
        strips = np.stack([pos[child], pos[parent]], axis=1) if edges else np.zeros((0, 2, 3))
        index = [rr.TimeColumn(TIMELINE, duration=[float(event.t)])]
        self.rec.send_columns(
            path,
            indexes=index,
            columns=rr.LineStrips3D.columns(
                strips=strips,
                colors=np.tile(np.array(color, np.uint8), (len(edges), 1)),
                radii=np.full(len(edges), 0.12, np.float32),
            ).partition([len(edges)]),
        )
        self.rec.send_columns(
            path,
            indexes=index,
            columns=rr.AnyValues.columns(child=child, parent=parent).partition([len(edges)]),
        )
        self.rec.send_columns(
            path,
            indexes=index,
            columns=rr.AnyValues.columns(
                root=np.array([int(event.data.get("root", self._root))]),
                epoch=np.array([int(event.data.get("epoch", 0))]),
            ),
        )

    def _flush_events(self) -> None:
        if not self._events:
            return
        by_kind: dict[str, list[tuple[float, str, str]]] = {}
        for t, kind, text, level in self._events:
            by_kind.setdefault(kind, []).append((t, text, level))
        for kind, rows in by_kind.items():
            self.rec.send_columns(
                f"{EVENTS}/{kind}",
                indexes=[rr.TimeColumn(TIMELINE, duration=[r[0] for r in rows])],
                columns=rr.TextLog.columns(text=[r[1] for r in rows], level=[r[2] for r in rows]),
            )
        self._events = []

    def _flush(self) -> None:
        """Send the buffered ticks as columns (one call per entity)."""
        self._flush_events()
        if not self._t or self._setup is None:
            return
        rec = self.rec
        times = np.asarray(self._t)
        T = len(times)
        pos = np.stack(self._pos)  # (T, N, 3)
        status = np.stack(self._status).astype(np.int64)  # (T, N)
        roots = np.asarray(self._roots)
        N = pos.shape[1]
        index = [rr.TimeColumn(TIMELINE, duration=times)]

        colors = STATUS_COLORS[status].reshape(-1, 4)
        radii = np.full((T, N), self.uuv_radius_m, dtype=np.float32)
        has_root = (roots >= 0) & (roots < N)
        radii[np.nonzero(has_root)[0], roots[has_root]] *= 1.4
        rec.send_columns(
            UUVS,
            indexes=index,
            columns=rr.Points3D.columns(
                positions=pos.reshape(-1, 3),
                colors=colors,
                radii=radii.reshape(-1),
                class_ids=status.reshape(-1).astype(np.uint16),
            ).partition(np.full(T, N)),
        )

        root_rows = np.nonzero(has_root)[0]
        if len(root_rows):
            rec.send_columns(
                ROOT,
                indexes=[rr.TimeColumn(TIMELINE, duration=times[root_rows])],
                columns=rr.Boxes3D.columns(
                    centers=pos[root_rows, roots[root_rows]],
                    half_sizes=np.full((len(root_rows), 3), 2.0 * self.uuv_radius_m),
                    colors=np.tile(np.array(ROOT_COLOR, np.uint8), (len(root_rows), 1)),
                    radii=np.full(len(root_rows), 0.08, np.float32),
                    fill_mode=[rr.components.FillMode.MajorWireframe] * len(root_rows),
                    labels=[f"root u{r}" for r in roots[root_rows]],
                ),
            )

        rec.send_columns(
            f"{STATS}/travelling",
            indexes=index,
            columns=rr.Scalars.columns(scalars=(status == UUVStatus.MOVING).sum(axis=1)),
        )
        rec.send_columns(
            f"{STATS}/broken",
            indexes=index,
            columns=rr.Scalars.columns(scalars=np.isin(status, BROKEN).sum(axis=1)),
        )
        rec.send_columns(
            f"{STATS}/arrived",
            indexes=index,
            columns=rr.Scalars.columns(scalars=(status == UUVStatus.ARRIVED).sum(axis=1)),
        )

        if self.trail_s > 0:
            self._send_trails(times, pos)
        if self._n_moving:
            rec.send_columns(
                MOVING,
                indexes=index,
                columns=rr.Ellipsoids3D.columns(
                    centers=np.stack(self._moving).reshape(-1, 3)
                ).partition(np.full(T, self._n_moving)),
            )
        if self.show_messages:
            self._send_messages(times, pos)

        # keep the last tick: trails of the next chunk start from it
        self._prev_pos = pos[-1]
        self._t, self._pos, self._status = [], [], []
        self._roots, self._moving, self._msgs = [], [], []

    def _send_trails(self, times: np.ndarray, pos: np.ndarray) -> None:
        """One segment per UUV that moved in a tick, per fading tier."""
        if self._prev_pos is None:  # first chunk: segments between its own ticks
            prev, cur, seg_t = pos[:-1], pos[1:], times[1:]
        else:  # later chunks start from the last tick of the previous one
            prev, cur, seg_t = np.concatenate([self._prev_pos[None], pos[:-1]]), pos, times
        if len(seg_t) == 0:
            return
        moved = np.linalg.norm(cur - prev, axis=2) > 1e-9  # (T', N)
        counts = moved.sum(axis=1)
        keep = counts > 0
        if not keep.any():
            return
        tt, uu = np.nonzero(moved)
        strips = np.stack([prev[tt, uu], cur[tt, uu]], axis=1)  # (S, 2, 3)
        for j in range(TRAIL_TIERS):
            colors = _fade(self._palette, 0.8 * j / TRAIL_TIERS)[uu]
            self.rec.send_columns(
                f"{TRAILS}/{j}",
                indexes=[rr.TimeColumn(TIMELINE, duration=seg_t[keep])],
                columns=rr.LineStrips3D.columns(
                    strips=strips,
                    colors=colors,
                    radii=np.full(len(uu), 0.1, np.float32),
                ).partition(counts[keep]),
            )

    def _send_messages(self, times: np.ndarray, pos: np.ndarray) -> None:
        counts = np.array([len(m) for m in self._msgs])
        rows = [(k, m) for k, msgs in enumerate(self._msgs) for m in msgs]
        if rows:
            tick = np.array([r[0] for r in rows])
            msg = np.array([r[1] for r in rows], dtype=np.int64)  # (M, 3) kind, sender, receiver
            origins = pos[tick, msg[:, 1]]
            vectors = pos[tick, msg[:, 2]] - origins
        else:
            origins = vectors = np.zeros((0, 3))
            msg = np.zeros((0, 3), dtype=np.int64)
        self.rec.log(
            MESSAGES,
            rr.AnnotationContext(
                [rr.AnnotationInfo(id=k, label=name) for name, k in self._message_kinds.items()]
            ),
            static=True,
        )
        # every tick gets a (possibly empty) batch, so old arrows disappear
        self.rec.send_columns(
            MESSAGES,
            indexes=[rr.TimeColumn(TIMELINE, duration=times)],
            columns=rr.Arrows3D.columns(
                origins=origins,
                vectors=vectors,
                class_ids=msg[:, 0].astype(np.uint16),
                colors=_kind_colors(msg[:, 0]),
                radii=np.full(len(msg), 0.05, np.float32),
            ).partition(counts),
        )


KIND_COLORS = np.array(
    [
        (31, 119, 180, 255),
        (255, 127, 14, 255),
        (44, 160, 44, 255),
        (214, 39, 40, 255),
        (148, 103, 189, 255),
        (140, 86, 75, 255),
        (227, 119, 194, 255),
        (127, 127, 127, 255),
        (188, 189, 34, 255),
        (23, 190, 207, 255),
    ],
    dtype=np.uint8,
)  # matplotlib's tab10


def _kind_colors(kinds: np.ndarray) -> np.ndarray:
    return KIND_COLORS[np.asarray(kinds, dtype=np.int64) % len(KIND_COLORS)].reshape(-1, 4)


def _plain(value: Any) -> Any:
    from uuvnet.results import _jsonable

    return _jsonable(value)


# ------------------------------------------------------------------- reading back
@dataclass
class Recording:
    """A recording read back from an .rrd file (arrays ordered by simulation time)."""

    times: np.ndarray  # (T,) seconds
    positions: np.ndarray  # (T, N, 3) float32 as stored
    colors: np.ndarray  # (T, N, 4) uint8 RGBA
    status: np.ndarray  # (T, N) UUVStatus codes (the points' class ids)
    radii: np.ndarray  # (T, N)
    root_times: np.ndarray  # (R,) ticks with a root box
    root_positions: np.ndarray  # (R, 3)
    root_labels: list[str]
    events: list[dict[str, Any]]  # {"t", "kind", "text", "level"} sorted by t
    trees: list[dict[str, Any]]  # {"t", "rebuilt", "segments" (E,2,3), "edges", "root"}
    sphere_centers: np.ndarray  # (S, 3)
    sphere_radii: np.ndarray  # (S,)
    meshes: list[tuple[np.ndarray, np.ndarray]]
    meta: dict[str, Any]
    stats: dict[str, tuple[np.ndarray, np.ndarray]]  # name -> (times, values)
    trails: dict[int, tuple[np.ndarray, list[np.ndarray]]] = field(default_factory=dict)
    messages: tuple[np.ndarray, list[np.ndarray]] | None = None  # times, origins per tick
    entity_paths: list[str] = field(default_factory=list)

    def index_at(self, t: float) -> int:
        """Index of the last recorded tick at or before ``t``."""
        k = int(np.searchsorted(self.times, t + 1e-9, side="right")) - 1
        return max(k, 0)


def _ns_to_s(col: Any) -> np.ndarray:
    import pyarrow as pa

    return np.asarray(col.cast(pa.int64()).to_numpy(zero_copy_only=False), dtype=float) * 1e-9


def _to_py(arr: Any) -> Any:
    """An Arrow array as numpy (fixed-size lists become a trailing axis, lists a list)."""
    import pyarrow as pa

    t = arr.type
    if pa.types.is_fixed_size_list(t):
        inner = np.asarray(_to_py(arr.flatten()))
        return inner.reshape(len(arr), t.list_size, *inner.shape[1:])
    if pa.types.is_list(t) or pa.types.is_large_list(t):
        offsets = np.asarray(arr.offsets.to_numpy())
        inner = _to_py(arr.values)
        valid = np.asarray(arr.is_valid().to_numpy(zero_copy_only=False))
        rows = []
        for i in range(len(arr)):
            if not valid[i]:
                rows.append(None)
                continue
            piece = inner[offsets[i] : offsets[i + 1]]
            rows.append(np.asarray(piece) if isinstance(piece, list) and piece else piece)
        return rows
    if pa.types.is_string(t) or pa.types.is_large_string(t):
        return np.array(arr.to_pylist(), dtype=object)
    return np.asarray(arr.to_numpy(zero_copy_only=False))


def _rows(col: Any) -> list[Any]:
    """One value per row of a component (list) column; ``None`` where the row is null."""
    import pyarrow as pa

    if isinstance(col, pa.ChunkedArray):
        col = col.combine_chunks()
    return list(_to_py(col))


def _unpack_rgba(packed: np.ndarray) -> np.ndarray:
    p = np.asarray(packed, dtype=np.uint32)
    return np.stack([(p >> 24) & 255, (p >> 16) & 255, (p >> 8) & 255, p & 255], axis=-1).astype(
        np.uint8
    )


def read_entities(path: str | Path) -> dict[str, list[dict[str, Any]]]:
    """Every row of every chunk in the recording, by entity path (static rows: ``t=None``).

    Each row is ``{"t": seconds | None, component: ndarray | None, ...}`` with the
    component columns named as Rerun names them (e.g. ``"Points3D:positions"``).
    """
    reader = rr.chunk.RrdReader(str(path))
    out: dict[str, list[dict[str, Any]]] = {}
    for chunk in reader.stream().to_chunks():
        batch = chunk.to_record_batch()
        names = batch.schema.names
        times = _ns_to_s(batch.column(TIMELINE)) if TIMELINE in names else None
        comps = {}
        for name in names:
            if name in (TIMELINE, "log_time", "log_tick") or name.startswith("rerun."):
                continue
            comps[name] = _rows(batch.column(name))
        entity = str(chunk.entity_path).lstrip("/")
        rows = out.setdefault(entity, [])
        for i in range(chunk.num_rows):
            row: dict[str, Any] = {"t": None if times is None else float(times[i])}
            for name, values in comps.items():
                row[name] = values[i]
            rows.append(row)
    for rows in out.values():
        rows.sort(key=lambda r: -math.inf if r["t"] is None else r["t"])
    return out


def _latest(rows: list[dict[str, Any]], component: str) -> Any:
    val = None
    for r in rows:
        if r.get(component) is not None:
            val = r[component]
    return val


def load_rrd(path: str | Path) -> Recording:
    """Read a uuvnet recording back with ``rerun.chunk.RrdReader``."""
    ents = read_entities(path)

    def temporal(entity: str, component: str) -> list[tuple[float, np.ndarray]]:
        return [
            (r["t"], r[component])
            for r in ents.get(entity, [])
            if r["t"] is not None and r.get(component) is not None
        ]

    pos_rows = temporal(UUVS, "Points3D:positions")
    if not pos_rows:
        raise ValueError(f"{path}: no UUV positions at /{UUVS}; is this a uuvnet recording?")
    times = np.array([t for t, _ in pos_rows])
    positions = np.stack([p for _, p in pos_rows]).astype(np.float32)
    T, N = positions.shape[:2]

    def per_tick(component: str, fill: Any, dtype: Any) -> np.ndarray:
        rows = dict(temporal(UUVS, component))
        return np.stack([np.asarray(rows.get(t, np.full(N, fill)), dtype=dtype) for t in times])

    colors = _unpack_rgba(per_tick("Points3D:colors", 0, np.uint32))
    status = per_tick("Points3D:class_ids", 0, np.int64)
    radii = per_tick("Points3D:radii", np.nan, np.float32)

    root = temporal(ROOT, "Boxes3D:centers")
    root_labels = [
        str(v[0]) for _, v in temporal(ROOT, "Boxes3D:labels") if v is not None and len(v)
    ]

    events: list[dict[str, Any]] = []
    for entity, rows in ents.items():
        if not entity.startswith(EVENTS + "/"):
            continue
        for r in rows:
            if r.get("TextLog:text") is None:
                continue
            level = r.get("TextLog:level")
            events.append(
                {
                    "t": r["t"],
                    "kind": entity[len(EVENTS) + 1 :],
                    "text": str(r["TextLog:text"][0]),
                    "level": None if level is None else str(level[0]),
                }
            )
    events.sort(key=lambda e: (e["t"], e["kind"]))

    trees: list[dict[str, Any]] = []
    for entity, rebuilt in ((TREE_INITIAL, False), (TREE_REBUILT, True)):
        rows = ents.get(entity, [])
        by_t: dict[float, dict[str, Any]] = {}
        for r in rows:
            if r["t"] is None:
                continue
            d = by_t.setdefault(r["t"], {"t": r["t"], "rebuilt": rebuilt})
            if r.get("LineStrips3D:strips") is not None:
                d["segments"] = np.asarray(r["LineStrips3D:strips"], dtype=float).reshape(-1, 2, 3)
            for key in ("child", "parent", "root", "epoch"):
                for name, value in r.items():
                    if name.split(":")[-1] == key and value is not None:
                        d[key] = np.asarray(value)
        for d in by_t.values():
            child = d.pop("child", np.zeros(0, int))
            parent = d.pop("parent", np.zeros(0, int))
            d["edges"] = [(int(c), int(p)) for c, p in zip(child, parent, strict=True)]
            d["root"] = int(d["root"][0]) if "root" in d and len(d["root"]) else None
            d["epoch"] = int(d["epoch"][0]) if "epoch" in d and len(d["epoch"]) else None
            d.setdefault("segments", np.zeros((0, 2, 3)))
            trees.append(d)
    trees.sort(key=lambda d: (d["t"], d["rebuilt"]))

    sph = ents.get(SPHERES, [])
    centers = _latest(sph, "Ellipsoids3D:centers")
    halves = _latest(sph, "Ellipsoids3D:half_sizes")
    sphere_centers = np.zeros((0, 3)) if centers is None else np.asarray(centers, dtype=float)
    sphere_radii = np.zeros(0) if halves is None else np.asarray(halves, dtype=float)[:, 0]

    meshes = []
    for entity in sorted(e for e in ents if e.startswith(MESHES + "/")):
        v = _latest(ents[entity], "Mesh3D:vertex_positions")
        f = _latest(ents[entity], "Mesh3D:triangle_indices")
        if v is not None and f is not None:
            meshes.append((np.asarray(v, dtype=float), np.asarray(f, dtype=np.int64)))

    meta: dict[str, Any] = {}
    for name, value in (ents.get(META, [{}]) or [{}])[-1].items():
        if name == "t" or value is None:
            continue
        key = name.split(":")[-1]
        arr = np.asarray(value)
        if key == "workspace_m":
            meta[key] = arr.astype(float)
        elif arr.size:
            meta[key] = arr[0].item() if isinstance(arr[0], np.generic) else arr[0]
    summary = _latest(ents.get(f"{META}/summary", []), "TextDocument:text")
    if summary is not None:
        meta["summary"] = json.loads(str(summary[0]))

    stats = {}
    for entity in ents:
        if entity.startswith(STATS + "/"):
            rows = temporal(entity, "Scalars:scalars")
            stats[entity[len(STATS) + 1 :]] = (
                np.array([t for t, _ in rows]),
                np.array([float(v[0]) for _, v in rows]),
            )

    trails = {}
    for j in range(TRAIL_TIERS):
        rows = temporal(f"{TRAILS}/{j}", "LineStrips3D:strips")
        if rows:
            trails[j] = (
                np.array([t for t, _ in rows]),
                [np.asarray(s, dtype=float).reshape(-1, 2, 3) for _, s in rows],
            )
    msg_rows = temporal(MESSAGES, "Arrows3D:origins")
    messages = None
    if msg_rows:
        messages = (np.array([t for t, _ in msg_rows]), [np.asarray(o) for _, o in msg_rows])

    return Recording(
        times=times,
        positions=positions,
        colors=colors,
        status=status,
        radii=radii,
        root_times=np.array([t for t, _ in root]),
        root_positions=np.concatenate([c for _, c in root]) if root else np.zeros((0, 3)),
        root_labels=root_labels,
        events=events,
        trees=trees,
        sphere_centers=sphere_centers,
        sphere_radii=sphere_radii,
        meshes=meshes,
        meta=meta,
        stats=stats,
        trails=trails,
        messages=messages,
        entity_paths=sorted(ents),
    )
