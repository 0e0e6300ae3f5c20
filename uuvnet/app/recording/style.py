"""How a run looks in Rerun: entity paths, timelines and colours, shared by the
writer, the reader and the matplotlib figures."""

from __future__ import annotations

import numpy as np

from uuvnet.core.observe import UUVStatus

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
