"""The scaling study of ``tools/bench.py --only scaling`` (and its ``startup``, ``gc``
cases): the child-side measurements, the report lines and the log-log figures.

The child runs one size under a wall budget and prints ``BENCH-PROGRESS`` lines as it
goes (after the build, then every few seconds), so a case killed while building or
stopped by its budget still reports what it reached.
"""

from __future__ import annotations

import gc
import json
import math
import re
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

#: wall seconds between two progress lines of a scaling child
PROGRESS_EVERY_S = 5.0
#: per-tick components, in the order they are drawn
COMPONENTS = ("move", "sense", "theorem1", "other_checks", "between_ticks")
LABELS = {
    "move": "world: motion + avoidance",
    "sense": "world: sense requests",
    "theorem1": "Theorem 1 monitor",
    "other_checks": "other per-tick checks",
    "between_ticks": "agents + channel + SimPy",
}
HANDSHAKE_KINDS = ("encounter", "encounter_reply")


def progress(**data: Any) -> None:
    print("BENCH-PROGRESS " + json.dumps(data), flush=True)


class Timers:
    """Wall time per named component, by wrapping bound methods on their instance."""

    def __init__(self) -> None:
        self.total: dict[str, float] = {}

    def wrap(self, obj: Any, attr: str, name: str) -> None:
        fn = getattr(obj, attr)
        clock = time.perf_counter
        self.total.setdefault(name, 0.0)

        def timed(*args: Any, **kwargs: Any) -> Any:
            t0 = clock()
            try:
                return fn(*args, **kwargs)
            finally:
                self.total[name] += clock() - t0

        setattr(obj, attr, timed)


def _state(sim: Any) -> dict[str, Any]:
    """The algorithm's behaviour so far (also for a run stopped by its budget)."""
    stats = sim.channel.stats()
    sent = stats.get("sent", {})
    n = sim.n
    encounters = sum(1 for e in sim.events if e.kind == "encounter")
    handshake = sum(sent.get(k, 0) for k in HANDSHAKE_KINDS)
    return {
        "sim_time_s": float(sim.env.now),
        "ticks": sim.world.ticks,
        "arrived": len(sim.arrival),
        "tree_depth": sim.trees[0]["depth"] if sim.trees else None,
        "messages_per_uuv": sum(sent.values()) / n,
        "encounters_per_uuv": encounters / n,
        "handshake_messages_per_uuv": handshake / n,
        "handshake_messages_per_encounter": handshake / encounters if encounters else None,
    }


def child_scaling(spec: dict[str, Any], maxrss_mb: Callable[[], float]) -> dict[str, Any]:
    """One size of the study: build, run under the budget, time every component."""
    from bench_common import BudgetExceeded, TickTimer, scale_overrides

    from uuvnet.app.scenarios import load_scenario_with_path
    from uuvnet.sim.simulation import Simulation

    n = spec["n"]
    t0 = time.perf_counter()
    budget = spec.get("budget_s")
    deadline = t0 + budget if budget else None
    progress(phase="building", n=n, wall_s=0.0, peak_rss_mb=maxrss_mb())
    sc, path = load_scenario_with_path("paper", scale_overrides(n, spec.get("t_max")))
    sim = Simulation(sc, spec.get("seed", 0), base_dir=path.parent, record_trajectory=False)
    build_s = time.perf_counter() - t0
    progress(phase="built", n=n, wall_s=build_s, build_s=build_s, peak_rss_mb=maxrss_mb())
    timers = Timers()
    world = sim.world
    timers.wrap(world, "_move", "move")
    timers.wrap(world, "_serve_requests", "sense")
    timers.wrap(sim, "_theorem1", "theorem1")
    timer = TickTimer(world, deadline)  # wraps world.tick and the tick hooks
    last = [time.perf_counter()]
    tick = world.tick

    def tick_with_progress() -> None:
        tick()
        now = time.perf_counter()
        if now - last[0] >= PROGRESS_EVERY_S:
            last[0] = now
            progress(phase="running", n=n, wall_s=now - t0, build_s=build_s,
                     peak_rss_mb=maxrss_mb(), **_state(sim))  # fmt: skip

    world.tick = tick_with_progress
    out: dict[str, Any] = {"n": n, "timed_out": False}
    t_run = time.perf_counter()
    try:
        summary = sim.run().summary
        out.update(
            success=summary["success"],
            rendezvous_time_s=summary["rendezvous_time_s"],
            messages_per_uuv=sum(summary["messages_sent"].values()) / n,
        )
    except BudgetExceeded:
        out.update(success=None, rendezvous_time_s=None)
    run_s = time.perf_counter() - t_run
    out["timed_out"] = out["success"] is None
    ticks = max(timer.n, 1)
    per_tick = {name: 1e6 * s / ticks for name, s in timers.total.items()}
    hooks_us = 1e6 * timer.hook_s / ticks
    per_tick["other_checks"] = max(hooks_us - per_tick["theorem1"], 0.0)
    per_tick["between_ticks"] = 1e6 * (run_s - timer.tick_s) / ticks
    per_tick["world_rest"] = max(
        1e6 * timer.tick_s / ticks - hooks_us - per_tick["move"] - per_tick["sense"], 0.0
    )
    mon = sim.t1_monitor
    out.update(
        _state(sim),
        build_s=build_s,
        run_s=run_s,
        wall_s=time.perf_counter() - t0,
        sim_per_wall=sim.env.now / run_s if run_s > 0 else None,
        us_per_tick=per_tick,
        monitor={  # (getattr: older monitors lack some counters; the study compares)
            "rebuilds": mon.recomputes,
            "updates": getattr(mon, "updates", None),
            "link_tests_per_tick": getattr(mon, "link_tests", 0) / ticks,
        },
        gc_collections=sum(s["collections"] for s in gc.get_stats()),
        peak_rss_mb=maxrss_mb(),
    )
    return out


def last_progress(stdout: str | bytes | None) -> dict[str, Any] | None:
    """The last ``BENCH-PROGRESS`` record of a child's output."""
    if not stdout:
        return None
    text = stdout.decode(errors="replace") if isinstance(stdout, bytes) else stdout
    for line in reversed(text.splitlines()):
        if line.startswith("BENCH-PROGRESS "):
            return json.loads(line.removeprefix("BENCH-PROGRESS "))
    return None


# --------------------------------------------------------------------------- startup


def _cumulative_us(py: str, module: str, cwd: Path) -> float:
    """``-X importtime`` cumulative microseconds of importing ``module``."""
    proc = subprocess.run(
        [py, "-X", "importtime", "-c", f"import {module}"],
        capture_output=True, text=True, cwd=cwd, check=True,
    )  # fmt: skip
    total = 0.0
    for line in proc.stderr.splitlines():
        m = re.match(r"import time:\s+\d+ \|\s+(\d+) \| (\S+)$", line)
        if m and m.group(2) == module:  # the module's own line, with all it imports
            total = float(m.group(1))
    return total


def child_startup(spec: dict[str, Any], root: Path) -> dict[str, Any]:
    """Import cost of the CLI, of the simulation, and of the heavy libraries it avoids."""
    py = sys.executable
    reps = spec.get("reps", 5)
    out: dict[str, Any] = {"reps": reps}
    for key, module in (
        ("cli_ms", "uuvnet.app.cli.main"),
        ("simulation_ms", "uuvnet.sim.simulation"),
        ("networkx_ms", "networkx"),
        ("matplotlib_pyplot_ms", "matplotlib.pyplot"),
        ("trimesh_ms", "trimesh"),
    ):
        out[key] = min(_cumulative_us(py, module, root) for _ in range(reps)) / 1e3
    out["cli_over_simulation_ms"] = out["cli_ms"] - out["simulation_ms"]
    probe = (
        "import sys, json, uuvnet.app.cli.main; print(json.dumps(sorted({m.split('.')[0] "
        "for m in sys.modules} & {'matplotlib','networkx','trimesh','dask','rerun'})))"
    )
    res = subprocess.run([py, "-c", probe], capture_output=True, text=True, cwd=root, check=True)
    out["heavy_loaded_by_cli"] = json.loads(res.stdout.strip().splitlines()[-1])
    return out


# --------------------------------------------------------------------------- gc


def child_gc(spec: dict[str, Any], maxrss_mb: Callable[[], float]) -> dict[str, Any]:
    """One run at ``spec["n"]`` UUVs for ``spec["t_max"]`` simulated s; the collector's
    share of the run's wall time, as tuned (``tune``) or with CPython's defaults."""
    from bench_common import scale_overrides

    from uuvnet.app.scenarios import load_scenario_with_path
    from uuvnet.sim.simulation import Simulation

    sc, path = load_scenario_with_path("paper", scale_overrides(spec["n"], spec["t_max"]))
    sim = Simulation(sc, 0, base_dir=path.parent, record_trajectory=False, tune_gc=spec["tune"])
    spent = [0.0, 0]
    start = [0.0]

    def on_gc(phase: str, info: dict[str, Any]) -> None:
        if phase == "start":
            start[0] = time.perf_counter()
        else:
            spent[0] += time.perf_counter() - start[0]
            spent[1] += 1

    gc.callbacks.append(on_gc)
    t0 = time.perf_counter()
    result = sim.run()
    wall = time.perf_counter() - t0
    gc.callbacks.remove(on_gc)
    return {
        "tune": spec["tune"],
        "n": spec["n"],
        "sim_time_s": result.summary["sim_time_s"],
        "collections": spent[1],
        "gc_share": spent[0] / wall if wall > 0 else None,
        "peak_rss_mb": maxrss_mb(),
    }


# --------------------------------------------------------------------------- figures


def _loglog(ax: Any, title: str, ylabel: str) -> None:
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_title(title, fontsize=10)
    ax.set_xlabel("UUVs (N)")
    ax.set_ylabel(ylabel)
    ax.grid(True, which="both", alpha=0.3)


def _legend(ax: Any, size: int) -> None:
    if ax.get_legend_handles_labels()[0]:  # a panel with no data has nothing to name
        ax.legend(fontsize=size)


def _series(
    ax: Any,
    rows: list[dict[str, Any]],
    get: Callable[[dict], Any],
    final: bool = False,
    **kw: Any,
) -> None:
    """Complete runs filled, runs stopped by the budget hollow (in the same colour);
    ``final``: the value is final once known (the tree depth), always filled."""
    color = None
    for done in (True, False):
        pts = [(r["n"], get(r)) for r in rows if final or (not r.get("timed_out")) == done]
        pts = [(x, y) for x, y in pts if y is not None and y > 0]
        if not pts or (final and not done):
            continue
        style = dict(kw)
        if color is not None:
            style["color"] = color
        if not done:
            style.update(markerfacecolor="none", linestyle="none")
            if color is not None:
                style["label"] = None
        (line,) = ax.plot(*zip(*pts, strict=True), marker="o", **style)
        color = line.get_color()


def plot_scaling(rows: list[dict[str, Any]], out_dir: Path, note: str) -> list[Path]:
    """Two PNGs: the simulator's cost and the algorithm's behaviour against N."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = sorted((r for r in rows if "error" not in r), key=lambda r: r["n"])
    if not rows:
        return []
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    fig, axes = plt.subplots(2, 2, figsize=(11, 8.5))
    a = axes[0, 0]
    _series(a, rows, lambda r: r.get("wall_s"), label="whole case (build + run)")
    _series(a, rows, lambda r: r.get("build_s"), label="build (deployment, agents)")
    _loglog(a, "wall time", "s")
    _legend(a, 8)
    a = axes[0, 1]
    _series(a, rows, lambda r: r.get("sim_per_wall"), label="simulated s per wall s")
    _loglog(a, "speed", "simulated s / wall s")
    a = axes[1, 0]
    _series(a, rows, lambda r: r.get("peak_rss_mb"), label="peak RSS")
    _loglog(a, "peak resident memory", "MB")
    a = axes[1, 1]
    for c in COMPONENTS:
        _series(a, rows, lambda r, c=c: r.get("us_per_tick", {}).get(c), label=LABELS[c])
    _loglog(a, "cost per tick by component (mean over the run)", "us per tick")
    _legend(a, 7)
    paths.append(_save(fig, out_dir / "scaling-cost.png", "the simulator", note))

    fig, axes = plt.subplots(2, 2, figsize=(11, 8.5))
    a = axes[0, 0]
    _series(a, rows, lambda r: r.get("rendezvous_time_s") if not r.get("timed_out")
            else r.get("sim_time_s"), label="rendezvous time")  # fmt: skip
    _loglog(a, "rendezvous time (hollow: simulated time reached)", "simulated s")
    a = axes[0, 1]
    _series(a, rows, lambda r: r.get("tree_depth"), final=True, label="tree depth")
    _loglog(a, "BFS tree depth (hops)", "hops")
    a = axes[1, 0]
    _series(a, rows, lambda r: r.get("messages_per_uuv"), label="all messages")
    _series(a, rows, lambda r: r.get("handshake_messages_per_uuv"), label="encounter handshake")
    _loglog(a, "messages sent per UUV", "messages / UUV")
    _legend(a, 8)
    a = axes[1, 1]
    _series(a, rows, lambda r: r.get("handshake_messages_per_encounter"),
            label="messages per confirmed encounter")  # fmt: skip
    _series(a, rows, lambda r: r.get("encounters_per_uuv"), label="encounters per UUV")
    _loglog(a, "encounter handshake cost", "count")
    _legend(a, 8)
    paths.append(_save(fig, out_dir / "scaling-algorithm.png", "the algorithm", note))
    return paths


def _save(fig: Any, path: Path, what: str, note: str) -> Path:
    """Title, lay out, write and close one figure of the study."""
    import matplotlib.pyplot as plt

    fig.suptitle(f"uuvnet scaling: {what} (hollow: stopped by the budget)\n{note}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def exponents(rows: list[dict[str, Any]], fit: Callable[[list, list], Any]) -> dict[str, Any]:
    """Fitted log-log slopes against N over the complete runs: per-tick components and
    wall time per simulated second."""
    done = [r for r in rows if "error" not in r and not r.get("timed_out")]
    ns = [r["n"] for r in done]
    out = {c: fit(ns, [r["us_per_tick"].get(c) for r in done]) for c in COMPONENTS}
    out["wall_per_sim_s"] = fit(ns, [1.0 / r["sim_per_wall"] for r in done])
    out["peak_rss"] = fit(ns, [r["peak_rss_mb"] for r in done])
    return {"sizes": ns, **out}


def fmt(v: Any, spec: str = "{:.3g}") -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return spec.format(v) if math.isfinite(v) else "-"
    return str(v)


def scaling_table(rows: list[dict[str, Any]]) -> str:
    """Markdown table of the study."""
    head = (
        "| UUVs | wall (build) | state | sim s / wall s | peak RSS | us/tick: move, sense, "
        "T1, checks, agents+channel | depth | msgs/UUV | handshake msgs/encounter |\n"
        "|---:|---:|---|---:|---:|---|---:|---:|---:|"
    )
    lines = [head]
    for r in sorted(rows, key=lambda r: r["n"]):
        if "error" in r:
            p = r.get("progress") or {}
            reached = (
                f"reached t = {p['sim_time_s']:.0f} s" if "sim_time_s" in p
                else f"killed while {p.get('phase', 'starting')}"
            )  # fmt: skip
            lines.append(
                f"| {r['n']} | {fmt(p.get('wall_s'), '{:.0f}')} s | {reached} (killed) | - | "
                f"{fmt(p.get('peak_rss_mb'), '{:.0f}')} MB | - | {fmt(p.get('tree_depth'))} | "
                f"{fmt(p.get('messages_per_uuv'))} | - |"
            )
            continue
        state = (
            f"stopped at t = {r['sim_time_s']:.0f} s"
            if r["timed_out"]
            else f"rendezvous {fmt(r['rendezvous_time_s'], '{:.0f}')} s"
        )
        u = r["us_per_tick"]
        comp = ", ".join(fmt(u.get(c), "{:.0f}") for c in COMPONENTS)
        lines.append(
            f"| {r['n']} | {r['wall_s']:.1f} s ({r['build_s']:.1f}) | {state} | "
            f"{fmt(r['sim_per_wall'])} | {r['peak_rss_mb']:.0f} MB | {comp} | "
            f"{fmt(r['tree_depth'])} | {fmt(r['messages_per_uuv'])} | "
            f"{fmt(r['handshake_messages_per_encounter'])} |"
        )
    return "\n".join(lines)
