"""Record a run in Rerun (.rrd files or a live viewer).

:class:`RerunRecorder` is an :class:`~uuvnet.core.observe.Observer`. It buffers every tick in
numpy and sends it with Rerun's columnar API (``send_columns``) in chunks, so recording
stays cheap; a live recorder flushes often so the viewer follows the run. Every recorder
has its own :class:`rerun.RecordingStream`, so one process can record many runs.
See ``docs/recording.md`` for the entity paths, colours and timelines.
"""

from __future__ import annotations

import contextlib
import json
import subprocess
import sys
import time
import uuid
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.compute  # noqa: F401  (rerun imports it lazily on the first AnnotationContext)
import rerun as rr
import rerun.blueprint as rrb

from uuvnet.app.recording.style import (
    APPLICATION_ID,
    ARRIVED_SERIES,
    BACKGROUND,
    BLUE,
    BROKEN,
    EVENT_LEVELS,
    EVENTS,
    MAX_BUFFERED_POINTS,
    MESH_COLOR,
    MESHES,
    MESSAGES,
    META,
    MOVING,
    MOVING_COLOR,
    RED,
    ROOT,
    ROOT_COLOR,
    SPHERE_COLOR,
    SPHERES,
    STATS,
    STATUS_COLORS,
    TIMELINE,
    TRAIL_TIERS,
    TRAILS,
    TREE_INITIAL,
    TREE_REBUILT,
    UUVS,
    WORKSPACE,
    WORKSPACE_COLOR,
    WORLD,
    _box_strips,
    _fade,
    _kind_colors,
    uuv_palette,
)
from uuvnet.core.observe import Event, Observer, RunSetup, UUVStatus

#: The first camera frames the fleet's bounding box grown by this fraction (at least
#: FLEET_MARGIN_MIN_M metres).
FLEET_MARGIN = 0.15
FLEET_MARGIN_MIN_M = 5.0
#: The first camera's distance from the framed box's centre, in bounding-sphere radii.
EYE_DISTANCE_RADII = 2.0
#: UUV points are drawn at this fraction of the largest side of the box the first camera
#: frames (:func:`fleet_view`), so they read at the fleet's scale, but at most
#: UUV_RADIUS_SPACING times the median distance between deployed neighbours (they stay
#: apart); tree segments and trails are drawn at fixed fractions of that radius.
UUV_RADIUS_FRACTION = 0.0125
UUV_RADIUS_SPACING = 0.3
TREE_RADIUS_FRACTION = 0.2
TRAIL_RADIUS_FRACTION = 1.0 / 6.0


def fleet_view(positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The centre and the size (3,) of the box the first camera frames: the fleet's
    bounding box plus a margin."""
    p = np.asarray(positions, dtype=float).reshape(-1, 3)
    lo, hi = p.min(axis=0), p.max(axis=0)
    margin = max(FLEET_MARGIN_MIN_M, FLEET_MARGIN * float((hi - lo).max()))
    return (lo + hi) / 2.0, (hi - lo) + 2.0 * margin


def uuv_radius(positions: np.ndarray) -> float:
    """The radius UUV points are drawn at for a fleet deployed at ``positions`` (N, 3):
    :data:`UUV_RADIUS_FRACTION` of the framed box's largest side, capped by
    :data:`UUV_RADIUS_SPACING` times the median nearest-neighbour distance."""
    from scipy.spatial import cKDTree

    p = np.asarray(positions, dtype=float).reshape(-1, 3)
    radius = UUV_RADIUS_FRACTION * float(fleet_view(p)[1].max())
    if len(p) > 1:
        nearest = cKDTree(p).query(p, k=2)[0][:, 1]
        spacing = float(np.median(nearest))
        if spacing > 0:
            radius = min(radius, UUV_RADIUS_SPACING * spacing)
    return radius


def make_blueprint(
    trail_s: float = 10.0,
    workspace_m: tuple[float, float, float] | None = None,
    fleet_positions: np.ndarray | None = None,
) -> rrb.Blueprint:
    """The default layout: 3D view, event log and a plot of UUVs still travelling.

    Trails are per-tick segments; each trail tier is shown over its own window of the
    last ``trail_s`` seconds (a visible-time-range override), newest tier darkest. The
    camera starts above the south-west corner of the fleet's extent
    (``fleet_positions``, with a margin: :func:`fleet_view`) looking at its centre, so the
    UUVs fill the view; without positions it frames the workspace ``workspace_m``.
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
    box: tuple[np.ndarray, np.ndarray] | None = None
    if fleet_positions is not None and len(fleet_positions):
        box = fleet_view(fleet_positions)
    elif workspace_m is not None:
        w = np.asarray(workspace_m, dtype=float)
        box = (w / 2.0, w)
    if box is not None:
        center, size = box
        # from above the south-west corner (-z is up in NED), two bounding-sphere radii
        # away: the whole box stays in view whichever way it is turned
        direction = np.array([-1.2, -1.0, -1.0]) / np.linalg.norm([-1.2, -1.0, -1.0])
        distance = EYE_DISTANCE_RADII * float(np.linalg.norm(size)) / 2.0
        eye = rrb.EyeControls3D(
            position=center + distance * direction,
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
        Radius of the UUV points (the root's box is about twice as large); ``None``: from
        the deployed fleet's extent (:func:`uuv_radius`), so the points read at its scale.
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
        uuv_radius_m: float | None = None,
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
        self.uuv_radius_m = None if uuv_radius_m is None else float(uuv_radius_m)
        self.chunk_ticks = max(1, int(chunk_ticks))
        self.live_flush_s = float(live_flush_s)
        self.recording_name = recording_name
        self.write_error: str | None = None  # why the file could not be written whole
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

    @property
    def _radius(self) -> float:
        """The UUV radius in use (set at the latest in ``on_setup``)."""
        return 0.6 if self.uuv_radius_m is None else self.uuv_radius_m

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
        from uuvnet.app.replay import WebViewerServer, free_port, has_display, rerun_executable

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
        if self.uuv_radius_m is None:
            self.uuv_radius_m = uuv_radius(setup.initial_positions)
        # big fleets send smaller chunks: at most about MAX_BUFFERED_POINTS positions buffered
        self._chunk = max(1, min(self.chunk_ticks, MAX_BUFFERED_POINTS // max(1, setup.n_uuvs)))
        self._open_sinks(make_blueprint(self.trail_s, setup.workspace_m, setup.initial_positions))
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
        """Flush and close the sinks (``on_finish`` calls this). A recording that cannot
        be written whole (a full disk) is removed, not left torn, and :attr:`write_error`
        says why; the run goes on (its results are not the recording's to lose)."""
        if self._finished:
            return
        self._finished = True
        self._flush()
        try:
            self.rec.flush()
        except RuntimeError as e:  # the file sink's thread died: ENOSPC, EFBIG, EIO
            self.write_error = f"cannot write ({e}); the torn recording was removed"
            if self.path is not None:
                with contextlib.suppress(OSError):
                    self.path.unlink()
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
                radii=np.full(len(edges), TREE_RADIUS_FRACTION * self._radius, np.float32),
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
        radii = np.full((T, N), self._radius, dtype=np.float32)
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
                    half_sizes=np.full((len(root_rows), 3), 2.0 * self._radius),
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
                    radii=np.full(len(uu), TRAIL_RADIUS_FRACTION * self._radius, np.float32),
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


def _plain(value: Any) -> Any:
    from uuvnet.sim.results import _jsonable

    return _jsonable(value)
