"""What a batch measured: statistics over the records of one scenario hash."""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Group
from rich.table import Table

from uuvnet.app.batch.records import _latest, _read


@dataclass(frozen=True)
class Stats:
    """Order statistics of one quantity over runs (``None`` when there are no values)."""

    n: int
    mean: float | None = None
    median: float | None = None
    p10: float | None = None
    p90: float | None = None
    min: float | None = None
    max: float | None = None

    @classmethod
    def of(cls, values: Iterable[float | None]) -> Stats:
        """Stats of the finite values (``None`` and non-finite values are left out)."""
        v = np.asarray([float(x) for x in values if x is not None and math.isfinite(x)])
        if v.size == 0:
            return cls(0)
        p10, median, p90 = np.percentile(v, [10, 50, 90])
        return cls(
            int(v.size),
            float(v.mean()),
            float(median),
            float(p10),
            float(p90),
            float(v.min()),
            float(v.max()),
        )

    def to_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in ("n", "mean", "median", "p10", "p90", "min", "max")}


@dataclass
class BatchSummary:
    """What a batch (or a batch file) amounts to.

    ``n_runs`` counts the recorded runs summarised: ``n_success`` reached rendezvous,
    ``n_errors`` raised (records with ``error``), the rest timed out. ``n_executed``,
    ``n_skipped`` (already in the file: resumed) and ``n_lost`` (did not complete: a worker
    died or the batch was interrupted) describe one :func:`run_batch` call, like
    ``wall_time_s`` and ``runs_per_s``; they are 0 / ``None`` for :func:`summarise`.
    ``theorem1_violations`` (per run) and ``n_theorem1_runs`` (runs with any) count the
    Theorem 1 monitor's findings (docs/model.md §7); ``arrived_total`` of ``healthy_total``
    healthy UUVs (summed over runs) reached the root; ``rebuilds`` and ``power_raises``
    are per run (docs/model.md §8).
    """

    path: Path
    scenario: str
    scenario_hash: str | None
    n_runs: int
    n_success: int
    n_errors: int
    rendezvous_time_s: Stats
    tree_depth: Stats
    messages_sent: Stats
    messages_received: Stats  # receptions: a broadcast counts once per receiver
    run_wall_time_s: Stats
    sim_time_s: Stats
    errors: dict[str, int] = field(default_factory=dict)
    theorem1_violations: Stats = Stats(0)
    n_theorem1_runs: int = 0
    n_healthy: Stats = Stats(0)
    n_arrived: Stats = Stats(0)
    healthy_total: int = 0
    arrived_total: int = 0
    rebuilds: Stats = Stats(0)
    power_raises: Stats = Stats(0)
    n_requested: int = 0
    n_executed: int = 0
    n_skipped: int = 0
    n_lost: int = 0
    lost: dict[int, str] = field(default_factory=dict)
    wall_time_s: float | None = None
    workers: int | None = None
    scheduler: str | None = None
    n_unreadable_lines: int = 0

    @property
    def success_rate(self) -> float | None:
        """Fraction of recorded runs that reached rendezvous (``None`` with no runs)."""
        return self.n_success / self.n_runs if self.n_runs else None

    @property
    def arrived_fraction(self) -> float | None:
        """Healthy UUVs that arrived, over all runs (``None`` with no healthy UUVs)."""
        return self.arrived_total / self.healthy_total if self.healthy_total else None

    @property
    def n_timeouts(self) -> int:
        """Runs that ended at ``t_max`` without rendezvous (and did not raise)."""
        return self.n_runs - self.n_success - self.n_errors

    @property
    def runs_per_s(self) -> float | None:
        """Runs executed per wall-clock second in this call (``None`` for a re-read file)."""
        if not self.wall_time_s or not self.n_executed:
            return None
        return self.n_executed / self.wall_time_s

    @property
    def complete(self) -> bool:
        """True when every requested run is in the file."""
        return self.n_lost == 0

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON types (stats as dicts, the path as a string)."""
        out: dict[str, Any] = {}
        for k, v in self.__dict__.items():
            if isinstance(v, Stats):
                out[k] = v.to_dict()
            elif isinstance(v, Path):
                out[k] = str(v)
            elif k == "lost":
                out[k] = {str(s): m for s, m in v.items()}
            else:
                out[k] = v
        out["success_rate"] = self.success_rate
        out["n_timeouts"] = self.n_timeouts
        out["arrived_fraction"] = self.arrived_fraction
        out["runs_per_s"] = self.runs_per_s
        return out

    def to_rich(self) -> Group:
        """The summary as rich tables (counts, then statistics per quantity)."""
        counts = Table(title=f"Batch: {self.scenario}", show_header=False)
        counts.add_column("quantity", style="bold")
        counts.add_column("value", justify="right")
        rate = self.success_rate
        rows = [
            ("scenario hash", self.scenario_hash or "-"),
            ("runs recorded", str(self.n_runs)),
            ("rendezvous", str(self.n_success)),
            ("success rate", "-" if rate is None else f"{100 * rate:.1f} %"),
            ("timed out", str(self.n_timeouts)),
            ("raised", str(self.n_errors)),
            ("runs with Theorem 1 violations", str(self.n_theorem1_runs)),
        ]
        if self.healthy_total:
            frac = self.arrived_fraction or 0.0
            rows.append(
                (
                    "healthy UUVs arrived",
                    f"{self.arrived_total} / {self.healthy_total} ({100 * frac:.1f} %)",
                )
            )
        if self.n_requested:
            rows += [
                ("requested", str(self.n_requested)),
                ("executed now", str(self.n_executed)),
                ("skipped (in file)", str(self.n_skipped)),
            ]
            if self.n_lost:
                rows.append(("did not complete", str(self.n_lost)))
        if self.wall_time_s is not None:
            rows.append(("batch wall time", f"{self.wall_time_s:.2f} s"))
            rps = self.runs_per_s
            rows.append(("runs per second", "-" if rps is None else f"{rps:.3g}"))
            where = self.scheduler or "local processes"
            plural = "" if self.workers == 1 else "s"
            rows.append(("executed on", f"{where}, {self.workers} worker{plural}"))
        if self.n_unreadable_lines:
            rows.append(("unreadable lines", str(self.n_unreadable_lines)))
        for k, v in rows:
            counts.add_row(k, v)

        stats = Table(
            title="Per run",
            caption="messages received counts receptions: a broadcast once per receiver",
        )
        stats.add_column("quantity", style="bold")
        for col in ("n", "median", "mean", "p10", "p90", "min", "max"):
            stats.add_column(col, justify="right")
        for name, s, fmt in (
            ("rendezvous time (s)", self.rendezvous_time_s, "{:.1f}"),
            ("tree depth", self.tree_depth, "{:.3g}"),
            ("Theorem 1 violations", self.theorem1_violations, "{:.3g}"),
            ("healthy UUVs arrived", self.n_arrived, "{:.3g}"),
            ("tree rebuilds", self.rebuilds, "{:.3g}"),
            ("power raises", self.power_raises, "{:.3g}"),
            ("messages sent", self.messages_sent, "{:.0f}"),
            ("messages received", self.messages_received, "{:.0f}"),
            ("simulated time (s)", self.sim_time_s, "{:.1f}"),
            ("run wall time (s)", self.run_wall_time_s, "{:.2f}"),
        ):
            vals = [s.median, s.mean, s.p10, s.p90, s.min, s.max]
            stats.add_row(name, str(s.n), *("-" if v is None else fmt.format(v) for v in vals))
        parts: list[Any] = [counts, stats]
        if self.errors:
            err = Table(title="Errors")
            err.add_column("runs", justify="right")
            err.add_column("error", overflow="fold")
            for msg, n in sorted(self.errors.items(), key=lambda kv: -kv[1])[:10]:
                err.add_row(str(n), msg)
            parts.append(err)
        return Group(*parts)


def _messages(rec: dict[str, Any], key: str) -> float | None:
    by_kind = rec.get(key)
    return float(sum(by_kind.values())) if isinstance(by_kind, dict) else None


def _received(rec: dict[str, Any]) -> float | None:
    """Receptions of one run (records written before the rename say ``messages_delivered``)."""
    key = "messages_received" if "messages_received" in rec else "messages_delivered"
    return _messages(rec, key)


def _summary_of(
    path: Path,
    records: list[dict[str, Any]],
    scenario_hash: str | None,
    bad: int,
) -> BatchSummary:
    names = sorted({str(r.get("scenario")) for r in records})
    hashes = sorted({str(r.get("scenario_hash")) for r in records})
    if len(hashes) > 1 and scenario_hash is None:
        scenario = f"{', '.join(names)} ({len(hashes)} configurations)"
    else:
        scenario = names[0] if len(names) == 1 else ", ".join(names) or "-"
    errors: dict[str, int] = {}
    for r in records:
        if "error" in r:
            msg = f"{r.get('error_type', 'Error')}: {r['error']}".splitlines()[0]
            errors[msg] = errors.get(msg, 0) + 1
    ok = [r for r in records if r.get("success") is True]
    return BatchSummary(
        path=path,
        scenario=scenario,
        scenario_hash=scenario_hash or (hashes[0] if len(hashes) == 1 else None),
        n_runs=len(records),
        n_success=len(ok),
        n_errors=sum(errors.values()),
        rendezvous_time_s=Stats.of(r.get("rendezvous_time_s") for r in ok),
        tree_depth=Stats.of(r.get("tree_depth") for r in records),
        messages_sent=Stats.of(_messages(r, "messages_sent") for r in records),
        messages_received=Stats.of(_received(r) for r in records),
        run_wall_time_s=Stats.of(r.get("wall_time_s") for r in records if "error" not in r),
        sim_time_s=Stats.of(r.get("sim_time_s") for r in records),
        errors=errors,
        theorem1_violations=Stats.of(r.get("theorem1_violations") for r in records),
        n_theorem1_runs=sum((r.get("theorem1_violations") or 0) > 0 for r in records),
        n_healthy=Stats.of(r.get("n_healthy") for r in records),
        n_arrived=Stats.of(r.get("n_arrived") for r in records),
        healthy_total=sum(int(r.get("n_healthy") or 0) for r in records if "error" not in r),
        arrived_total=sum(int(r.get("n_arrived") or 0) for r in records if "error" not in r),
        rebuilds=Stats.of(r.get("rebuilds") for r in records),
        power_raises=Stats.of(r.get("power_raises") for r in records),
        n_unreadable_lines=bad,
    )


def summarise(
    jsonl_path: str | Path,
    scenario_hash: str | None = None,
    seeds: Iterable[int] | None = None,
) -> BatchSummary:
    """Summarise a batch file: every run in it, or those of one ``scenario_hash`` and/or
    ``seeds``. A seed recorded twice (a retried run) counts once, by its last record."""
    path = Path(jsonl_path)
    records, bad = _read(path)
    latest = _latest(records)
    wanted = None if seeds is None else {int(s) for s in seeds}
    chosen = [
        r
        for (h, s), r in sorted(latest.items(), key=lambda kv: (str(kv[0][0]), kv[0][1]))
        if (scenario_hash is None or h == scenario_hash) and (wanted is None or s in wanted)
    ]
    return _summary_of(path, chosen, scenario_hash, bad)
