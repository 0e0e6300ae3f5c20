"""Benchmark of uuvnet (issue 3 item 7, issue 4 item 4): wall time, simulated seconds per
wall second, peak memory, the world's per-tick cost against N, and the cost of recording.

    .venv/bin/python tools/bench.py                        # everything (5000 UUVs is long)
    .venv/bin/python tools/bench.py --quick --sizes 200,1000
    .venv/bin/python tools/bench.py --only paper,record --timeout 120
    .venv/bin/python tools/bench.py --only scale --sizes 1000 --profile

Cases (each in its own child process, so its peak RSS is its own and a hung case can be
killed; ``--timeout`` is a per-case wall budget, after which a run stops at the next tick
and reports what it measured up to then):

* ``events`` — Python calls per timeout and per message delivery on the SimPy driver and
  in plain SimPy (``tools/event_costs.py``: counted, not timed).
* ``paper``  — the paper scenario (50 UUVs), seeds 0-4, median wall time.
* ``batch``  — a 100-run paper batch (``--quick``: 20) with :func:`uuvnet.app.batch.run_batch` on
  2 worker processes (peak RSS: the largest worker's, from ``RUSAGE_CHILDREN``).
* ``scale``  — single runs of 200, 1000, 5000 UUVs (``--sizes``): the paper's walk
  deployment in a cube of side ``L = 200 * sqrt(N / 50)`` m (the walk's extent grows no
  faster than a random walk's, so it fits with room to spare) holding
  ``L^3 / 80000`` spheres (the paper's 200^3 m^3 / 100 spheres density). ``World.tick`` is
  wrapped on the instance by a timer (and each tick hook, the simulation's checks, by
  another), which gives us per tick for the world alone and the fitted exponent of tick
  cost against N.
* ``record`` — paper runs (seeds 0-2, best of 2 each) with and without
  ``uuvnet.app.recording.RerunRecorder(path)`` as observer.
* ``scaling`` — the scaling study: one run per size of ``--sizes`` in the ``scale``
  geometry, each within the ``--timeout`` wall budget (a case that runs out reports the
  simulated time it reached, and a case killed while building its world reports the
  last progress line it printed). Per-tick cost by component (world motion, sensing,
  Theorem 1 monitor, other checks, agents + channel + SimPy between ticks), peak RSS,
  and the algorithm's behaviour (rendezvous time, tree depth, messages per UUV,
  encounter handshake messages); log-log figures in ``docs/figures/scaling-*.png``
  (``--figures DIR``).
* ``startup`` — import cost of the command line against the simulation's own imports
  (``python -X importtime``, best of 5 fresh interpreters).
* ``gc`` — garbage-collection time share at one size (``--gc-size``, default 1000) with
  the collector as tuned for runs and with CPython's defaults.

    .venv/bin/python tools/bench.py --only scaling --sizes 50,200,1000,3000,10000,100000

The last lines printed are a markdown table for the README.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_scaling  # noqa: E402  (tools/ is not a package)
from bench_common import (  # noqa: E402
    BudgetExceeded,
    TickTimer,
    box_for,
    maxrss_mb,
    scale_overrides,
)

ROOT = Path(__file__).resolve().parents[1]
CASES = ("events", "paper", "batch", "scale", "record", "scaling", "startup", "gc")
#: cases run when ``--only`` is not given (the study and the diagnostics are asked for)
DEFAULT_CASES = ("events", "paper", "batch", "scale", "record")
#: Extra seconds the parent waits beyond a case's own budget before killing it.
KILL_GRACE_S = 60.0


# --------------------------------------------------------------------------- helpers


def one_run(
    scenario: str,
    seed: int,
    overrides: dict[str, Any] | None = None,
    budget_s: float | None = None,
    observers: list[Any] | None = None,
    profile: bool = False,
    window_s: float | None = None,
) -> dict[str, Any]:
    """One timed run in this process (the world's tick wrapped by a timer)."""
    from uuvnet.app.scenarios import load_scenario_with_path
    from uuvnet.sim.simulation import Simulation

    sc, path = load_scenario_with_path(scenario, overrides)
    prof = None
    if profile:
        import cProfile

        prof = cProfile.Profile()
        prof.enable()
    t0 = time.perf_counter()
    deadline = t0 + budget_s if budget_s else None
    sim = Simulation(sc, seed, observers or (), base_dir=path.parent, record_trajectory=False)
    t_built = time.perf_counter()
    timer = TickTimer(sim.world, deadline)
    out: dict[str, Any] = {"n_uuvs": sim.n, "seed": seed, "timed_out": False}
    try:
        summary = sim.run().summary
        out.update(
            success=summary["success"],
            rendezvous_time_s=summary["rendezvous_time_s"],
            sim_time_s=summary["sim_time_s"],
            ticks=summary["ticks"],
            tree_depth=summary["tree_depth"],
            messages_sent=sum(summary["messages_sent"].values()),
        )
    except BudgetExceeded:
        out.update(timed_out=True, success=None, sim_time_s=float(sim.env.now))
    t_end = time.perf_counter()
    if prof is not None:
        prof.disable()
        import io
        import pstats

        buf = io.StringIO()
        pstats.Stats(prof, stream=buf).sort_stats("tottime").print_stats(25)
        out["profile"] = buf.getvalue()
    run_s = t_end - t_built
    out.update(
        wall_s=t_end - t0,
        build_s=t_built - t0,
        run_s=run_s,
        **timer.figures(window_s),
        # the whole run (after the tick figures: includes the end of the run)
        sim_per_wall=out["sim_time_s"] / run_s if run_s > 0 else None,
        other_us_per_tick=(1e6 * (run_s - timer.tick_s) / timer.n if timer.n else None),
    )
    return out


def child_paper(spec: dict[str, Any]) -> dict[str, Any]:
    import uuvnet  # noqa: F401  (imports before the baseline RSS)

    rss0 = maxrss_mb()
    budget = spec.get("budget_s")
    t_end = time.perf_counter() + budget if budget else None
    runs = []
    for seed in spec["seeds"]:
        left = None if t_end is None else max(1.0, t_end - time.perf_counter())
        runs.append(one_run("paper", seed, budget_s=left, profile=spec.get("profile", False)))
        if runs[-1]["timed_out"]:
            break
    return {"rss_after_import_mb": rss0, "peak_rss_mb": maxrss_mb(), "runs": runs}


def child_scale(spec: dict[str, Any]) -> dict[str, Any]:
    import uuvnet  # noqa: F401

    rss0 = maxrss_mb()
    ov = scale_overrides(spec["n"], spec.get("t_max"))
    run = one_run(
        "paper",
        spec.get("seed", 0),
        ov,
        spec.get("budget_s"),
        profile=spec["profile"],
        window_s=spec.get("window_s"),
    )
    run.update(overrides=ov, rss_after_import_mb=rss0, peak_rss_mb=maxrss_mb())
    return run


def child_batch(spec: dict[str, Any]) -> dict[str, Any]:
    from uuvnet.app.batch import read_records, run_batch

    rss0 = maxrss_mb()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "bench.jsonl"
        summary = run_batch(
            "paper", range(spec["runs"]), out, workers=spec["workers"], progress=False
        )
        per_run = [r["wall_time_s"] for r in read_records(out)]
    return {
        "runs": summary.n_executed,
        "workers": spec["workers"],
        "wall_s": summary.wall_time_s,
        "runs_per_s": summary.runs_per_s,
        "success_rate": summary.success_rate,
        "median_run_wall_s": statistics.median(per_run) if per_run else None,
        "sum_run_wall_s": sum(per_run),
        "rendezvous_median_s": summary.rendezvous_time_s.median,
        "sim_time_total_s": (summary.sim_time_s.mean or 0.0) * summary.sim_time_s.n,
        "parent_peak_rss_mb": maxrss_mb(),
        "parent_rss_after_import_mb": rss0,
        # the workers are this process's children (fork), joined by now: the largest one
        "worker_peak_rss_mb": maxrss_mb(resource.RUSAGE_CHILDREN),
    }


def child_record(spec: dict[str, Any]) -> dict[str, Any]:
    try:
        from uuvnet.app.recording import RerunRecorder
    except ImportError as e:
        return {"skipped": f"uuvnet.app.recording.RerunRecorder not available: {e}"}
    import uuvnet

    plain, recorded, sizes = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        uuvnet.run("quick", seed=0, record_trajectory=False)  # warm up imports and caches
        for seed in spec["seeds"]:
            # interleaved and repeated (best of ``reps``), so machine load hits both alike
            best_plain = best_rec = math.inf
            for rep in range(spec.get("reps", 2)):
                t0 = time.perf_counter()
                uuvnet.run("paper", seed=seed, record_trajectory=False)
                best_plain = min(best_plain, time.perf_counter() - t0)
                path = Path(tmp) / f"paper-{seed}-{rep}.rrd"
                rec = RerunRecorder(path)
                t0 = time.perf_counter()
                uuvnet.run("paper", seed=seed, observers=[rec], record_trajectory=False)
                best_rec = min(best_rec, time.perf_counter() - t0)
            plain.append(best_plain)
            recorded.append(best_rec)
            sizes.append(path.stat().st_size / 1e6 if path.exists() else None)
    ratios = [r / p for r, p in zip(recorded, plain, strict=True)]
    return {
        "seeds": spec["seeds"],
        "plain_s": plain,
        "recorded_s": recorded,
        "rrd_mb": sizes,
        "overhead_pct_median": 100.0 * (statistics.median(ratios) - 1.0),
        "overhead_pct_total": 100.0 * (sum(recorded) / sum(plain) - 1.0),
        "peak_rss_mb": maxrss_mb(),
    }


CHILDREN: dict[str, Callable[[dict[str, Any]], dict[str, Any]]] = {
    "paper": child_paper,
    "scale": child_scale,
    "batch": child_batch,
    "record": child_record,
    "scaling": lambda spec: bench_scaling.child_scaling(spec, maxrss_mb),
    "startup": lambda spec: bench_scaling.child_startup(spec, ROOT),
    "gc": lambda spec: bench_scaling.child_gc(spec, maxrss_mb),
    "events": lambda spec: __import__("event_costs").event_costs(),
}


def child_main(spec_json: str) -> None:
    spec = json.loads(spec_json)
    result = CHILDREN[spec["case"]](spec)
    profile = result.pop("profile", None)
    for run in result.get("runs", []) if isinstance(result.get("runs"), list) else []:
        p = run.pop("profile", None)
        profile = profile or p
    if profile:
        print(profile, file=sys.stderr)
    print("BENCH-RESULT " + json.dumps(result))


# --------------------------------------------------------------------------- parent side


def in_child(spec: dict[str, Any], timeout_s: float | None) -> dict[str, Any]:
    """Run one case in a fresh interpreter; its JSON result, or {"error": ...}."""
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", json.dumps(spec)]
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    hard = None if timeout_s is None else timeout_s + KILL_GRACE_S
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(
            cmd, capture_output=True, text=True, timeout=hard, cwd=ROOT, env=env, check=False
        )
    except subprocess.TimeoutExpired as e:
        return {
            "error": f"killed after {hard:.0f} s (no result)",
            "progress": bench_scaling.last_progress(e.stdout),
        }
    if spec.get("profile") and proc.stderr:
        print(proc.stderr, file=sys.stderr)
    for line in reversed(proc.stdout.splitlines()):
        if line.startswith("BENCH-RESULT "):
            res = json.loads(line.removeprefix("BENCH-RESULT "))
            res["child_wall_s"] = time.perf_counter() - t0
            return res
    tail = "\n".join(proc.stderr.strip().splitlines()[-8:])
    return {
        "error": f"exit code {proc.returncode}: {tail}",
        "progress": bench_scaling.last_progress(proc.stdout),
    }


def fit_exponent(ns: list[float], costs: list[float]) -> float | None:
    """Least-squares slope of log(cost) against log(N)."""
    pts = [(math.log(n), math.log(c)) for n, c in zip(ns, costs, strict=True) if c and c > 0]
    if len(pts) < 2:
        return None
    mx = sum(x for x, _ in pts) / len(pts)
    my = sum(y for _, y in pts) / len(pts)
    sxx = sum((x - mx) ** 2 for x, _ in pts)
    return sum((x - mx) * (y - my) for x, y in pts) / sxx if sxx > 0 else None


def _f(v: Any, fmt: str = "{:.3g}") -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return fmt.format(v)
    return str(v)


def machine() -> str:
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    try:
        rev = subprocess.run(
            ["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            check=False,
        ).stdout.strip()
    except OSError:
        rev = "?"
    return (
        f"{platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}, "
        f"load average {load[0]:.2f} at start, git {rev or '?'} (+ working tree)"
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="20-run batch instead of 100")
    ap.add_argument("--sizes", default="200,1000,5000", help="fleet sizes of the scale case")
    ap.add_argument(
        "--only", default=",".join(DEFAULT_CASES), help=f"cases to run ({','.join(CASES)})"
    )
    ap.add_argument(
        "--figures", type=Path, default=ROOT / "docs" / "figures", help="scaling figures here"
    )
    ap.add_argument("--gc-size", type=int, default=1000, help="UUVs of the gc case")
    ap.add_argument("--timeout", type=float, default=900.0, help="wall budget per case, s")
    ap.add_argument("--t-max", type=float, default=None, help="run.t_max_s of the scale runs")
    ap.add_argument(
        "--window",
        type=float,
        default=120.0,
        help="simulated seconds over which per-tick costs are compared across N",
    )
    ap.add_argument("--workers", type=int, default=2, help="processes of the batch case")
    ap.add_argument("--batch-runs", type=int, default=None, help="runs of the batch case")
    ap.add_argument("--json", type=Path, default=None, help="also write all figures here")
    ap.add_argument("--profile", action="store_true", help="cProfile paper/scale runs")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        child_main(args.child)
        return 0

    only = [c.strip() for c in args.only.split(",") if c.strip()]
    unknown = sorted(set(only) - set(CASES))
    if unknown:
        ap.error(f"unknown case(s) {', '.join(unknown)}; choose from {', '.join(CASES)}")
    sizes = [int(s) for s in args.sizes.split(",") if s.strip()]
    n_batch = args.batch_runs or (20 if args.quick else 100)
    info = machine()
    print(f"# uuvnet bench: {info}", flush=True)
    results: dict[str, Any] = {"machine": info}

    if "events" in only:
        print("events: Python calls per timeout and per delivery (sys.setprofile) ...", flush=True)
        res = in_child({"case": "events"}, args.timeout)
        results["events"] = res
        print("  " + ", ".join(f"{k} {v:.2f}" for k, v in res.items()), flush=True)

    if "paper" in only:
        print("paper: 50 UUVs, seeds 0-4 ...", flush=True)
        spec = {"case": "paper", "seeds": [0, 1, 2, 3, 4], "budget_s": args.timeout}
        res = in_child({**spec, "profile": args.profile}, args.timeout)
        results["paper"] = res
        if "error" not in res:
            runs = res["runs"]
            walls = [r["wall_s"] for r in runs]
            res["median_wall_s"] = statistics.median(walls)
            res["median_sim_per_wall"] = statistics.median(r["sim_per_wall"] for r in runs)
            res["median_world_tick_us"] = statistics.median(r.get("world_tick_us", 0) for r in runs)
            for r in runs:
                print(
                    f"  seed {r['seed']}: wall {r['wall_s']:.2f} s (build {r['build_s']:.2f}), "
                    f"sim {r['sim_time_s']:.1f} s, {r['sim_per_wall']:.0f} sim s/wall s, "
                    f"{r.get('ticks_timed', 0)} ticks: world {_f(r.get('world_tick_us'))} us, "
                    f"hooks {_f(r.get('hooks_tick_us'))} us, agents+channel "
                    f"{_f(r.get('other_us_per_tick'))} us per tick",
                    flush=True,
                )
            print(
                f"  median wall {res['median_wall_s']:.2f} s, peak RSS {res['peak_rss_mb']:.0f} MB",
                flush=True,
            )
        else:
            print(f"  {res['error']}", flush=True)

    if "batch" in only:
        print(f"batch: {n_batch} paper runs on {args.workers} processes ...", flush=True)
        spec = {"case": "batch", "runs": n_batch, "workers": args.workers}
        res = in_child(spec, args.timeout)
        results["batch"] = res
        if "error" not in res:
            print(
                f"  wall {res['wall_s']:.1f} s, {res['runs_per_s']:.3g} runs/s, success "
                f"{100 * res['success_rate']:.0f} %, median run {res['median_run_wall_s']:.2f} s, "
                f"largest worker peak RSS {res['worker_peak_rss_mb']:.0f} MB; sum of run wall "
                f"times {res['sum_run_wall_s']:.1f} s",
                flush=True,
            )
        else:
            print(f"  {res['error']}", flush=True)

    if "scale" in only:
        results["scale"] = []
        for n in sizes:
            side, spheres = box_for(n)
            print(f"scale: {n} UUVs, box {side:g} m, {spheres} spheres ...", flush=True)
            spec = {
                "case": "scale",
                "n": n,
                "t_max": args.t_max,
                "budget_s": args.timeout,
                "profile": args.profile,
                "window_s": args.window,
            }
            res = in_child(spec, args.timeout)
            res.update(n=n, box_m=side, spheres=spheres)
            results["scale"].append(res)
            if "error" in res:
                print(f"  {res['error']}", flush=True)
                continue
            state = (
                f"stopped by the {args.timeout:g} s budget at t = {res['sim_time_s']:.0f} s"
                if res["timed_out"]
                else f"success {res['success']}, rendezvous {_f(res['rendezvous_time_s'])} s"
            )
            print(
                f"  wall {res['wall_s']:.1f} s (build {res['build_s']:.1f} s), {state}, "
                f"{_f(res['sim_per_wall'])} sim s/wall s, peak RSS {res['peak_rss_mb']:.0f} MB",
                flush=True,
            )
            for label, sfx in (("whole run", ""), (f"t <= {args.window:g} s", "_window")):
                if res.get(f"tick_us{sfx}") is None:
                    continue
                print(
                    f"  us per tick, {label}: world {_f(res.get(f'world_tick_us{sfx}'))}, "
                    f"tick hooks (simulation checks) {_f(res.get(f'hooks_tick_us{sfx}'))}, "
                    f"between ticks (agents, channel, SimPy) "
                    f"{_f(res.get(f'other_us_per_tick{sfx}'))}",
                    flush=True,
                )
        fits: dict[str, Any] = {}
        win = [r for r in results["scale"] if r.get("window_complete")]
        for key, col in (
            ("world", "world_tick_us_window"),
            ("world+hooks", "tick_us_window"),
            ("between ticks", "other_us_per_tick_window"),
            ("wall per sim s", None),
        ):
            ys = [(1.0 / r["sim_per_wall_window"]) if col is None else r.get(col) for r in win]
            fits[key] = fit_exponent([r["n"] for r in win], ys)
        results["exponents_window"] = fits
        results["exponent_sizes"] = [r["n"] for r in win]
        print(
            f"  fitted exponent vs N over t <= {args.window:g} s (sizes "
            f"{', '.join(map(str, results['exponent_sizes'])) or '-'}): "
            + ", ".join(f"{k} {_f(v, '{:.2f}')}" for k, v in fits.items()),
            flush=True,
        )

    if "record" in only:
        print("record: paper seeds 0-2 with and without RerunRecorder ...", flush=True)
        res = in_child({"case": "record", "seeds": [0, 1, 2]}, args.timeout)
        results["record"] = res
        if "skipped" in res:
            print(f"  skipped: {res['skipped']}", flush=True)
        elif "error" in res:
            print(f"  {res['error']}", flush=True)
        else:
            print(
                f"  plain {', '.join(f'{x:.2f}' for x in res['plain_s'])} s, recorded "
                f"{', '.join(f'{x:.2f}' for x in res['recorded_s'])} s: overhead median "
                f"{res['overhead_pct_median']:.0f} % (total {res['overhead_pct_total']:.0f} %), "
                f".rrd {', '.join(_f(x, '{:.1f}') for x in res['rrd_mb'])} MB",
                flush=True,
            )

    if "scaling" in only:
        results["scaling"] = scaling_study(sizes, args, info)
    if "startup" in only:
        print("startup: -X importtime, best of 5 ...", flush=True)
        res = in_child({"case": "startup", "reps": 5}, args.timeout)
        results["startup"] = res
        print("  " + ", ".join(f"{k} {bench_scaling.fmt(v)}" for k, v in res.items()), flush=True)
    if "gc" in only:
        results["gc"] = []
        for tune in (True, False):
            print(f"gc: {args.gc_size} UUVs, 60 simulated s, tuned={tune} ...", flush=True)
            spec = {"case": "gc", "n": args.gc_size, "t_max": 60.0, "tune": tune}
            res = in_child(spec, args.timeout)
            results["gc"].append(res)
            print(
                "  " + ", ".join(f"{k} {bench_scaling.fmt(v)}" for k, v in res.items()), flush=True
            )

    if args.json:
        args.json.write_text(json.dumps(results, indent=1) + "\n")
    if any(c in only for c in DEFAULT_CASES):
        print()
        print(markdown(results, n_batch, args))
    return 0


def scaling_study(sizes: list[int], args: argparse.Namespace, info: str) -> list[dict[str, Any]]:
    """One child per size, each within ``--timeout``; a table and two figures."""
    rows = []
    for n in sizes:
        side, spheres = box_for(n)
        print(f"scaling: {n} UUVs, box {side:g} m, {spheres} spheres ...", flush=True)
        spec = {"case": "scaling", "n": n, "t_max": args.t_max, "budget_s": args.timeout}
        res = in_child(spec, args.timeout)
        res.update(n=n, box_m=side, spheres=spheres)
        rows.append(res)
        if "error" in res:
            print(f"  {res['error'][:200]}; last progress: {res.get('progress')}", flush=True)
            continue
        state = (
            f"stopped by the budget at t = {res['sim_time_s']:.0f} s"
            if res["timed_out"]
            else f"rendezvous {_f(res['rendezvous_time_s'])} s"
        )
        comp = ", ".join(
            f"{k} {res['us_per_tick'].get(k, 0):.0f}" for k in bench_scaling.COMPONENTS
        )
        print(
            f"  wall {res['wall_s']:.1f} s (build {res['build_s']:.1f}), {state}, "
            f"{_f(res['sim_per_wall'])} sim s/wall s, peak RSS {res['peak_rss_mb']:.0f} MB; "
            f"us per tick: {comp}; monitor {res['monitor']}",
            flush=True,
        )
    cmd = f"tools/bench.py --only scaling --sizes {args.sizes} --timeout {args.timeout:g}"
    note = f"{cmd}; {info}"
    for path in bench_scaling.plot_scaling(rows, args.figures, note):
        print(f"  wrote {path}", flush=True)
    print()
    print(bench_scaling.scaling_table(rows))
    fits = bench_scaling.exponents(rows, fit_exponent)
    print(
        f"Fitted exponents against N (complete runs, sizes {fits.pop('sizes')}): "
        + ", ".join(f"{k} {_f(v, '{:.2f}')}" for k, v in fits.items())
    )
    print(f"Measured with `python {cmd}` on {info}.")
    return rows


def markdown(results: dict[str, Any], n_batch: int, args: argparse.Namespace) -> str:
    """The figures as a markdown table for the README."""
    rows = [
        "| case | UUVs | wall time | sim s / wall s | peak RSS | world us/tick | notes |",
        "|---|---:|---:|---:|---:|---:|---|",
    ]
    p = results.get("paper")
    if p and "error" not in p:
        rows.append(
            f"| paper run, median of seeds 0-4 | 50 | {p['median_wall_s']:.2f} s | "
            f"{p['median_sim_per_wall']:.0f} | {p['peak_rss_mb']:.0f} MB | "
            f"{p['median_world_tick_us']:.0f} | 200 m box, 100 spheres |"
        )
    b = results.get("batch")
    if b and "error" not in b:
        peak = b["worker_peak_rss_mb"]
        rows.append(
            f"| paper batch, {b['runs']} runs, {b['workers']} processes | 50 | "
            f"{b['wall_s']:.1f} s | {b['sim_time_total_s'] / b['wall_s']:.0f} | "
            f"{_f(peak, '{:.0f}')} MB per worker | - | {b['runs_per_s']:.2f} runs/s, "
            f"success {100 * b['success_rate']:.0f} % |"
        )
    for r in results.get("scale", []):
        if "error" in r:
            rows.append(f"| single run | {r['n']} | - | - | - | - | {r['error'][:60]} |")
            continue
        note = f"{r['box_m']:g} m box, {r['spheres']} spheres"
        if r["timed_out"]:
            note += f"; stopped at t = {r['sim_time_s']:.0f} s by the budget"
        else:
            note += f"; rendezvous {_f(r['rendezvous_time_s'], '{:.0f}')} s"
        rows.append(
            f"| single run | {r['n']} | {r['wall_s']:.1f} s | {_f(r['sim_per_wall'])} | "
            f"{r['peak_rss_mb']:.0f} MB | {_f(r.get('world_tick_us'), '{:.0f}')} | {note} |"
        )
    lines = rows
    if results.get("scale"):
        fits = results.get("exponents_window", {})
        sizes = ", ".join(map(str, results.get("exponent_sizes", [])))
        lines.append("")
        lines.append(
            f"Over the first {args.window:g} simulated seconds ({sizes} UUVs) the world's "
            f"per-tick cost grows like N^{_f(fits.get('world'), '{:.2f}')}, with the "
            f"simulation's per-tick checks N^{_f(fits.get('world+hooks'), '{:.2f}')}, the work "
            f"between ticks (agents, channel) N^{_f(fits.get('between ticks'), '{:.2f}')}, "
            f"wall time per simulated second N^{_f(fits.get('wall per sim s'), '{:.2f}')}."
        )
    rec = results.get("record")
    if rec and "overhead_pct_median" in rec:
        lines.append(
            f"Recording a paper run with RerunRecorder adds {rec['overhead_pct_median']:.0f} % "
            f"(median of seeds {', '.join(map(str, rec['seeds']))})."
        )
    elif rec and "skipped" in rec:
        lines.append(f"Recording overhead: skipped ({rec['skipped']}).")
    lines.append(
        f"Measured with `python tools/bench.py {' '.join(_argv(args))}` on {results['machine']}."
    )
    return "\n".join(lines)


def _argv(args: argparse.Namespace) -> list[str]:
    out = []
    if args.quick:
        out.append("--quick")
    if args.sizes != "200,1000,5000":
        out.append(f"--sizes {args.sizes}")
    if args.only != ",".join(DEFAULT_CASES):
        out.append(f"--only {args.only}")
    if args.t_max is not None:
        out.append(f"--t-max {args.t_max:g}")
    if args.timeout != 900.0:
        out.append(f"--timeout {args.timeout:g}")
    if args.window != 120.0:
        out.append(f"--window {args.window:g}")
    if args.batch_runs is not None:
        out.append(f"--batch-runs {args.batch_runs}")
    if args.workers != 2:
        out.append(f"--workers {args.workers}")
    return out


if __name__ == "__main__":
    sys.exit(main())
