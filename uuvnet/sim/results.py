"""Per-run results (model §10): one JSON object per run, plus the arrays behind it."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from uuvnet.core.observe import Event, RunSetup


def _jsonable(value: Any) -> Any:
    """Plain JSON types: numpy scalars/arrays to Python, non-finite floats to null."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, set, frozenset)):
        items = sorted(value) if isinstance(value, (set, frozenset)) else value
        return [_jsonable(v) for v in items]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.floating, float)):
        f = float(value)
        return f if math.isfinite(f) else None
    if isinstance(value, np.bool_):
        return bool(value)
    return value


@dataclass
class RunResult:
    """Everything one run produced.

    ``summary`` holds the model §10 keys (and more); the arrays are for recorders, plots and
    tests (``trajectory[k]`` is every UUV's true position after tick ``k``, at time
    ``times[k]``).
    """

    summary: dict[str, Any]
    setup: RunSetup
    times: np.ndarray  # (T,)
    trajectory: np.ndarray  # (T, N, 3)
    status: np.ndarray  # (T, N) UUVStatus codes
    events: list[Event] = field(default_factory=list)
    tree_edges: list[dict[str, Any]] = field(default_factory=list)  # per epoch

    @property
    def success(self) -> bool:
        return bool(self.summary["success"])

    @property
    def rendezvous_time_s(self) -> float | None:
        return self.summary["rendezvous_time_s"]

    def position_at(self, t: float) -> np.ndarray:
        """True positions (N,3) after the last tick at or before ``t``."""
        k = int(np.searchsorted(self.times, t + 1e-9, side="right")) - 1
        return self.trajectory[max(k, 0)]

    def to_dict(self, with_trajectory: bool = False) -> dict[str, Any]:
        """The JSON object of model §10; trajectories and set-up only when asked."""
        out = dict(self.summary)
        out["events"] = [
            {"t": e.t, "kind": e.kind, "uuv": e.uuv, **{k: v for k, v in e.data.items()}}
            for e in self.events
        ]
        out["trees"] = self.tree_edges
        if with_trajectory:
            s = self.setup
            out["setup"] = {
                "workspace_m": s.workspace_m,
                "sphere_centers": s.sphere_centers,
                "sphere_radii": s.sphere_radii,
                "root": s.root,
                "dt_s": s.dt_s,
            }
            out["times"] = self.times
            out["trajectory"] = np.round(self.trajectory, 3)
            out["status"] = self.status
        return _jsonable(out)

    def to_json(self, path: str | Path | None = None, with_trajectory: bool = False) -> str:
        text = json.dumps(self.to_dict(with_trajectory), indent=1)
        if path is not None:
            Path(path).write_text(text + "\n")
        return text
