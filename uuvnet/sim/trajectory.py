"""Where a run keeps its trajectory: in memory, or streamed to disk for big runs.

Every tick appends all true positions (N, 3) and status codes (N,). A 10,000-UUV run of
3,000 ticks holds 720 MB of positions, so above :data:`STREAM_ABOVE_BYTES` (projected
from N and ``t_max / dt``) or when asked, the rows are written to a file as they come and
handed back as a read-only :class:`numpy.memmap` (an ndarray: results, plots and
recorders use it unchanged), so memory does not grow with the run.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

#: projected trajectory size (bytes) above which a run streams it to disk by default
STREAM_ABOVE_BYTES = 512 * 1024**2


def projected_bytes(n: int, ticks: float) -> float:
    """Positions (float64) plus status codes of ``n`` UUVs over ``ticks`` ticks."""
    return float(n) * float(ticks) * (3 * 8 + 1)


class TrajectoryStore:
    """Append-only rows of times, positions and status; in memory or on disk."""

    def __init__(self, n: int, on_disk: bool = False, directory: str | Path | None = None):
        self.n = n
        self.on_disk = on_disk
        self.times: list[float] = []
        self._pos: list[np.ndarray] = []
        self._stat: list[np.ndarray] = []
        self._files = None
        if on_disk:
            folder = Path(directory) if directory is not None else None
            if folder is not None:
                folder.mkdir(parents=True, exist_ok=True)
            # anonymous files: unlinked at once where the system allows, so nothing is
            # left behind even if the run fails (the open handle keeps the data)
            self._files = [
                tempfile.TemporaryFile(prefix=f"uuvnet-{kind}-", dir=folder)  # noqa: SIM115
                for kind in ("positions", "status")
            ]

    def __len__(self) -> int:
        return len(self.times)

    def append(self, t: float, positions: np.ndarray, status: np.ndarray) -> None:
        """One tick: positions (N, 3) after the tick and the status codes."""
        self.times.append(t)
        if self._files is None:
            self._pos.append(positions.copy())
            self._stat.append(status)
        else:
            self._files[0].write(np.ascontiguousarray(positions, dtype=np.float64).tobytes())
            self._files[1].write(np.asarray(status, dtype=np.int8).tobytes())

    def finish(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(times (T,), trajectory (T, N, 3), status (T, N))``; on disk, read-only
        memory maps of the streamed files."""
        times = np.asarray(self.times)
        t, n = len(self.times), self.n
        if self._files is None:
            traj = np.asarray(self._pos) if self._pos else np.zeros((0, n, 3))
            stat = np.asarray(self._stat) if self._stat else np.zeros((0, n), dtype=int)
            return times, traj, stat
        files, self._files = self._files, None
        if t == 0:
            for f in files:
                f.close()
            return times, np.zeros((0, n, 3)), np.zeros((0, n), dtype=np.int8)
        for f in files:
            f.flush()
        traj = np.memmap(files[0], dtype=np.float64, mode="r", shape=(t, n, 3))
        stat = np.memmap(files[1], dtype=np.int8, mode="r", shape=(t, n))
        for f in files:
            f.close()  # the maps hold their own reference to the data
        return times, traj, stat
