"""The ``uuvnet`` command line: a thin click layer over the library.

Adding a command is one small function::

    @main.command()
    @scenario_options
    def run(scenario: str, sets: tuple[str, ...], seed: int | None) -> None:
        sc, path = load_from_cli(scenario, sets, seed)
        ...

Every command gets the same user-error handling from :class:`UUVNetGroup`: a
:class:`~uuvnet.app.scenarios.ScenarioError` or :class:`~uuvnet.sim.deployment.DeploymentError` is
printed as one paragraph on stderr and the exit code is 2, without a traceback.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import click
import numpy as np
from rich.console import Console
from rich.table import Table

from uuvnet.app.cli.common import (
    USER_ERRORS,
    UUVNetGroup,
    flush_stdout,
    format_user_error,
    load_from_cli,
    scenario_options,
)
from uuvnet.app.outputs import (
    OutputWriteError,
    atomic_output,
    writable_dir,
    writable_file,
    write_text_atomic,
)
from uuvnet.app.scenarios import (
    ScenarioError,
    describe_scenarios,
    scenario_hash,
)
from uuvnet.core.config import Scenario
from uuvnet.physics.signal import SignalModel, thresholds
from uuvnet.sim.deployment import deploy, neighbour_graph
from uuvnet.sim.timeouts import ProtocolTimeouts, protocol_timeouts

__all__ = [
    "USER_ERRORS",
    "UUVNetGroup",
    "format_user_error",
    "load_from_cli",
    "main",
    "scenario_options",
    "world_stats",
]

#: rerun's log filter for a recording to a file only: its file sink's errors (a full disk)
#: are reported by ``run`` in one line instead (set unless the user set RUST_LOG).
RERUN_QUIET_FILE_SINK = "warn,re_log_encoding=off,re_sdk::recording_stream=off"
#: Above this many UUVs `show` reports a lower bound of the diameter (2-sweep).
EXACT_DIAMETER_MAX = 2000


@click.group(cls=UUVNetGroup)
@click.version_option(package_name="uuvnet")
def main() -> None:
    """uuvnet: distributed rendezvous of underwater robots from amplitude-only signals."""


# --------------------------------------------------------------------------- show


def _fmt(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return f"{v:g}" if v.is_integer() and abs(v) < 1e15 else repr(v)
    if v is None:
        return "-"
    if isinstance(v, tuple | list):
        if v and all(isinstance(x, dict) for x in v):
            return "\n".join(
                "{" + ", ".join(f"{k}={_fmt(x)}" for k, x in d.items()) + "}" for d in v
            )
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return str(v)


def _config_table(scenario: Scenario) -> Table:
    table = Table(title="Resolved configuration", show_lines=False)
    table.add_column("section", style="bold")
    table.add_column("key")
    table.add_column("value", overflow="fold")
    data = scenario.model_dump()
    for section, values in data.items():
        if not isinstance(values, dict):
            continue
        for i, (key, value) in enumerate(values.items()):
            table.add_row(section if i == 0 else "", key, _fmt(value))
        table.add_section()
    return table


def _kv_table(title: str, rows: list[tuple[str, str]]) -> Table:
    table = Table(title=title)
    table.add_column("quantity", style="bold")
    table.add_column("value", justify="right")
    for k, v in rows:
        table.add_row(k, v)
    return table


def _timeouts_table(t: ProtocolTimeouts) -> Table:
    """The protocol's timeouts: in force (derived from the channel, or set), and how."""
    tm = t.timing

    def value(v: float, was_set: bool, derived: float) -> str:
        return f"{v:.3g} s (set; derived {derived:.3g} s)" if was_set else f"{v:.3g} s (derived)"

    return _kv_table(
        "Protocol timeouts (docs/channel.md, derived from the channel unless set)",
        [
            ("channel.ack_timeout_s", value(t.ack_timeout_s, t.ack_set, tm.ack_timeout_s)),
            (
                "motion.encounter_timeout_s",
                value(t.encounter_timeout_s, t.encounter_set, tm.encounter_timeout_s),
            ),
            ("longest packet (hop count)", f"{tm.longest_bits} bits, {tm.packet_s:.3g} s"),
            ("short answer", f"{tm.answer_bits} bits, {tm.answer_s:.3g} s"),
            (
                "propagation (hearing range)",
                f"{tm.propagation_s:.3g} s ({t.hearing_range_m:.1f} m)",
            ),
            ("MAC wait", f"{tm.mac_wait_s:.3g} s"),
            ("one way / round trip", f"{tm.one_way_s:.3g} s / {tm.round_trip_s:.3g} s"),
            ("reply slot", f"{tm.slot_s:.3g} s"),
            (
                "faults.rebuild_hop_s",
                value(
                    t.rebuild_hop_s if t.hop_set else tm.rebuild_hop_s, t.hop_set, tm.rebuild_hop_s
                ),
            ),
        ],
    )


def world_stats(scenario: Scenario, base_dir: Path, seed: int) -> dict[str, Any]:
    """Deploy the scenario's world once and measure G0 (used by ``show``).

    Obstacles and positions come from the same random streams as a run with this seed
    (:func:`uuvnet.sim.simulation.rng_streams`), so ``show`` describes the world ``run`` uses.
    """
    import networkx as nx  # heavy imports where they are used (start-up time)
    from scipy.spatial import cKDTree

    from uuvnet.physics.obstacles import ObstacleField, build_obstacles
    from uuvnet.sim.dynamic import aimed_spheres
    from uuvnet.sim.simulation import rng_streams

    rngs = rng_streams(seed)
    try:
        obstacles = build_obstacles(scenario, rngs["obstacles"], base_dir)
    except (ValueError, OSError) as e:
        raise ScenarioError(f"scenario {scenario.name!r}: obstacles: {e}") from None
    t0 = time.perf_counter()
    positions = deploy(scenario, obstacles, rngs["deployment"])
    wall = time.perf_counter() - t0
    # aimed moving spheres (and the hidden UUV) are placed after deployment, as in a run
    positions, aimed = aimed_spheres(scenario, positions, obstacles, rngs["dynamic"])
    if aimed:
        obstacles = ObstacleField([*obstacles.parts, *aimed])
    signal = SignalModel(scenario.signal)
    th = thresholds(signal, scenario.fleet)
    n = scenario.fleet.n_uuvs
    root = scenario.fleet.root_id
    g = neighbour_graph(
        positions, np.full(n, scenario.signal.p0_db), obstacles, signal, th.p_thres_db
    )
    connected = nx.is_connected(g)
    shown: bool | str = connected
    hidden = scenario.obstacles.hidden_uuv
    if hidden is not None and not connected:
        rest = nx.is_connected(g.subgraph(set(g) - {hidden}))
        shown = f"false (UUV {hidden} hidden; the others: {str(rest).lower()})"
    depth = nx.single_source_shortest_path_length(g, root)
    if not connected:
        diameter: str = "inf (not connected)"
    elif n <= EXACT_DIAMETER_MAX:
        diameter = str(nx.diameter(g))
    else:
        diameter = f">= {nx.approximation.diameter(g, seed=seed)}"
    far = np.linalg.norm(positions - positions[root], axis=1)
    centers, radii = obstacles.spheres()
    return {
        "seed": seed,
        "n_uuvs": n,
        "root": root,
        "n_spheres": len(radii),
        "n_meshes": len(obstacles.meshes()),
        "n_moving": len(obstacles.moving_spheres()[1]),
        "edges": g.number_of_edges(),
        "mean_degree": 2.0 * g.number_of_edges() / n,
        "connected": shown,
        "diameter": diameter,
        "root_eccentricity": max(depth.values()),
        "root_farthest_m": float(far.max()),
        "root_farthest_id": int(far.argmax()),
        "min_spacing_m": float(cKDTree(positions).query(positions, k=2)[0][:, 1].min()),
        "deploy_s": wall,
    }


@main.command()
@scenario_options
@click.option(
    "--world-json", "world_json", type=click.Path(path_type=Path), default=None,
    metavar="FILE", help="Also write the deployed world as JSON (docs/world-file.md).",
)  # fmt: skip
def show(
    scenario: str,
    sets: tuple[str, ...],
    seed: int | None,
    allow_import: bool,
    world_json: Path | None,
) -> None:
    """Print SCENARIO's resolved config, thresholds and one deployed world's stats."""
    sc, path = load_from_cli(scenario, sets, seed, allow_import)
    if world_json is not None:
        writable_file(world_json, "--world-json")  # before deploying
    signal = SignalModel(sc.signal)
    th = thresholds(signal, sc.fleet)
    comm_floor = th.p_thres_db - sc.channel.comm_margin_db
    comm = signal.range_for_power(comm_floor, sc.signal.p0_db)
    stats = world_stats(sc, path.parent, sc.run.seed)

    console = Console(width=max(100, Console().width))
    console.print(f"[bold]{sc.name}[/bold]: {sc.description}")
    console.print(f"file {path}   hash {scenario_hash(sc)}")
    console.print(_config_table(sc))
    console.print(
        _kv_table(
            "Thresholds (model §3, noise-free eq 5 at the nominal P0)",
            [
                ("P_thres (neighbours)", f"{th.p_thres_db:.2f} dB"),
                ("P_e (encounter)", f"{th.p_e_db:.2f} dB"),
                ("r_s (sensing range)", f"{th.r_s_m:.2f} m"),
                ("epsilon (encounter distance)", f"{th.epsilon_m:.2f} m"),
                (
                    f"comm range (P_thres - {sc.channel.comm_margin_db:g} dB)",
                    f"{comm:.2f} m",
                ),
            ],
        )
    )
    console.print(_timeouts_table(protocol_timeouts(sc, signal, th)))
    console.print(
        _kv_table(
            f"Deployed world (seed {stats['seed']}, {sc.fleet.deployment} deployment)",
            [
                ("UUVs", str(stats["n_uuvs"])),
                ("root id", str(stats["root"])),
                (
                    "obstacles",
                    f"{stats['n_spheres']} spheres, {stats['n_meshes']} meshes, "
                    f"{stats['n_moving']} moving",
                ),
                ("closest two UUVs", f"{stats['min_spacing_m']:.2f} m"),
                ("G0 edges", str(stats["edges"])),
                ("G0 mean degree", f"{stats['mean_degree']:.2f}"),
                ("G0 connected", _fmt(stats["connected"])),
                ("G0 diameter (hops)", stats["diameter"]),
                ("root eccentricity (BFS tree depth)", str(stats["root_eccentricity"])),
                (
                    "root -> farthest UUV",
                    f"{stats['root_farthest_m']:.1f} m (UUV {stats['root_farthest_id']})",
                ),
                ("deployment wall time", f"{stats['deploy_s'] * 1000:.1f} ms"),
            ],
        )
    )
    if world_json is not None:
        from uuvnet.sim.world_file import deploy_world, write_world

        world = deploy_world(sc, sc.run.seed, path.parent)
        with atomic_output(world_json, "--world-json") as tmp:  # same folder: same mesh paths
            write_world(tmp, world)
        console.print(f"world: {world_json}")


@main.command("scenarios")
def scenarios_cmd() -> None:
    """List the available scenarios with their descriptions."""
    table = Table(title="Scenarios")
    table.add_column("name", style="bold")
    table.add_column("description", overflow="fold")
    table.add_column("file", overflow="fold")
    for name, desc, path in describe_scenarios():
        table.add_row(name, desc, str(path))
    Console(width=max(120, Console().width)).print(table)


# --------------------------------------------------------------------------- run


def _summary_table(summary: dict[str, Any]) -> Table:
    """The short human summary of one run."""
    sent = sum(summary["messages_sent"].values())
    received = sum(summary["messages_received"].values())
    rdv = summary["rendezvous_time_s"]
    enc = summary.get("encounter_distance_m") or {}
    rows = [
        ("success", "yes" if summary["success"] else "NO"),
        ("rendezvous time", "-" if rdv is None else f"{rdv:.1f} s"),
        ("UUVs (healthy)", f"{summary['n_uuvs']} ({summary['n_healthy']})"),
        ("healthy connected to the root / arrived",
         f"{summary['n_connected']} / {summary['n_arrived']}"),
        ("did not arrive", ", ".join(map(str, summary.get("not_arrived") or [])) or "-"),
        ("root", str(summary["root"])),
        ("tree depth", str(summary["tree_depth"])),
        ("rebuilds / power raises", f"{summary['rebuilds']} / {summary['power_raises']}"),
        ("BFS hops = networkx", str(summary.get("bfs_hops_match_networkx"))),
        ("max BFS broadcasts per UUV", str(max(summary["bfs_broadcasts"].values()))),
        ("messages sent / received (per receiver)", f"{sent} / {received}"),
        ("Theorem 1 violations", str(summary["theorem1_violations"])),
        ("obstacle contacts / penetrations",
         f"{summary['obstacle_contacts']} / {summary['obstacle_penetrations']}"),
        ("median encounter distance", f"{enc['median']:.2f} m" if enc else "-"),
        ("simulated / wall time",
         f"{summary['sim_time_s']:.1f} s / {summary['wall_time_s']:.2f} s"),
    ]  # fmt: skip
    return _kv_table(f"{summary['scenario']} seed {summary['seed']}", rows)


@main.command()
@scenario_options
@click.option(
    "--json", "json_out", default=None, metavar="FILE",
    help="Write the per-run results (model §10) as JSON; '-' for standard output.",
)  # fmt: skip
@click.option(
    "--out", "out_dir", type=click.Path(path_type=Path), default=None,
    help="Folder for results.json (and run.rrd with --record).",
)  # fmt: skip
@click.option(
    "--record", type=click.Path(path_type=Path), default=None,
    help="Record the run to this .rrd file for the Rerun viewer.",
)  # fmt: skip
@click.option("--live", is_flag=True, help="Stream the run to a Rerun viewer while it runs.")
@click.option(
    "--driver", type=click.Choice(["simpy", "asyncio"]), default=None,
    help="What runs the UUVs' programs: simpy (simulated time, the default) or asyncio "
    "(virtual or real time; the same results).",
)  # fmt: skip
@click.option(
    "--realtime", type=click.FloatRange(min=0, min_open=True), is_flag=False, flag_value=1.0,
    default=None, metavar="[FACTOR]",
    help="Run in real time on the asyncio driver (FACTOR: simulated s per wall s, as --speed).",
)  # fmt: skip
@click.option(
    "--speed", type=click.FloatRange(min=0, min_open=True), default=None, metavar="X",
    help="With --realtime: X simulated seconds per wall second (implies --realtime).",
)  # fmt: skip
@click.option("--messages", is_flag=True, help="Record messages in flight as arrows.")
@click.option(
    "--with-trajectory", is_flag=True, help="Include trajectories in the JSON (for plots)."
)
@click.option(
    "--world", "world_file", type=click.Path(dir_okay=False, path_type=Path), default=None,
    metavar="FILE", help="Run on this world file (uuvnet show --world-json) instead of the seed's.",
)  # fmt: skip
@click.option("--quiet", "-q", is_flag=True, help="No progress line and no summary table.")
def run(
    scenario: str,
    sets: tuple[str, ...],
    seed: int | None,
    allow_import: bool,
    json_out: str | None,
    out_dir: Path | None,
    record: Path | None,
    live: bool,
    driver: str | None,
    realtime: float | None,
    speed: float | None,
    messages: bool,
    with_trajectory: bool,
    world_file: Path | None,
    quiet: bool,
) -> None:
    """Run SCENARIO once (a name in scenarios/ or a TOML path) and report the results."""
    from uuvnet.sim.simulation import Simulation

    user_json, user_record = json_out is not None, record is not None
    driver, pace = _driver_and_pace(driver, realtime, speed)
    sc, path = load_from_cli(scenario, sets, seed, allow_import)
    world = None
    if world_file is not None:
        from uuvnet.sim.world_file import WorldFileError, read_world

        try:
            world = read_world(world_file, sc)
        except WorldFileError as e:
            click.echo(f"uuvnet: world file error: {e}", err=True)
            raise SystemExit(2) from None
    if out_dir is not None:  # every output is checked before the run: no result is lost
        writable_dir(out_dir, "--out")
        json_out = json_out or str(out_dir / "results.json")
        record = record or (out_dir / "run.rrd")
    if json_out not in (None, "-"):
        writable_file(json_out, "--out" if out_dir and not user_json else "--json")
    if record is not None:
        writable_file(record, "--out" if out_dir and not user_record else "--record")
    observers = []
    if record is not None or live:
        with _rust_log(None if live else RERUN_QUIET_FILE_SINK):
            from uuvnet.app.recording import RerunRecorder

        observers.append(
            RerunRecorder(
                record,
                live="spawn" if live else None,
                show_messages=messages,
                recording_name=f"{sc.name} seed {sc.run.seed}",
            )
        )
    console = Console(stderr=json_out == "-")
    from uuvnet.app.progress import run_progress

    with run_progress(Console(stderr=True), enabled=not quiet) as lines:  # a terminal only
        observers += lines.observers(f"{sc.name} seed {sc.run.seed}", sc)
        sim = Simulation(sc, base_dir=path.parent, observers=observers, world=world, driver=driver)
        result = sim.run() if pace is None else _run_in_real_time(sim, pace)
    if json_out == "-":
        try:
            click.echo(result.to_json(with_trajectory=with_trajectory))
            flush_stdout()
        except OSError as e:  # a full device, a closed pipe (click.echo itself)
            with contextlib.suppress(OSError):  # no second error at exit
                os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            raise OutputWriteError(
                f"--json -: cannot write standard output: {e.strerror or e}"
            ) from None
    elif json_out is not None:
        text = result.to_json(with_trajectory=with_trajectory) + "\n"
        write_text_atomic(json_out, text, "--out" if out_dir and not user_json else "--json")
    failed = [o for o in observers if getattr(o, "write_error", None)]
    if failed:  # the results are written; the recording could not be
        what = "--out" if out_dir and not user_record else "--record"
        raise OutputWriteError(f"{what} {record}: {failed[0].write_error}")
    if not quiet:
        console.print(_summary_table(result.summary))
        if json_out not in (None, "-"):
            console.print(f"results: {json_out}")
        if record is not None:
            from uuvnet.app.replay import tool_path

            hint = f"recording: {record}  (replay: {tool_path('uuvnet')} replay {record})"
            console.print(hint, soft_wrap=True)  # one line, to copy as it is
    if result.summary.get("interrupted"):
        click.echo(
            f"interrupted at t = {result.summary['sim_time_s']:.1f} s: what ran is written",
            err=True,
        )
        raise SystemExit(130)
    if not result.success:
        raise SystemExit(1)


def _driver_and_pace(
    driver: str | None, realtime: float | None, speed: float | None
) -> tuple[str, float | None]:
    """The driver and the real-time speed (None: as fast as possible) the options ask for;
    exit 2 on options that contradict each other."""
    if realtime is not None and speed is not None and realtime not in (1.0, speed):
        raise click.UsageError(f"--realtime {realtime:g} and --speed {speed:g} disagree: give one")
    pace = speed if speed is not None else realtime
    if pace is not None and driver == "simpy":
        raise click.UsageError(
            "--realtime/--speed run on the asyncio driver: drop --driver simpy (or use "
            "--driver asyncio)"
        )
    return (driver or ("asyncio" if pace is not None else "simpy")), pace


def _run_in_real_time(sim: Any, speed: float) -> Any:
    """The run on the asyncio driver in real time at ``speed``; Ctrl-C or SIGTERM stops it
    between two instants, and the result holds what ran (``summary["interrupted"]``)."""
    import asyncio
    import signal

    async def main() -> Any:
        task = asyncio.current_task()
        loop = asyncio.get_running_loop()
        assert task is not None
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, task.cancel)
        click.echo(f"real time at {speed:g}x: Ctrl-C stops the run and writes what ran", err=True)
        try:
            return await sim.arun(realtime=True, speed=speed)
        finally:
            for sig in (signal.SIGINT, signal.SIGTERM):
                loop.remove_signal_handler(sig)

    return asyncio.run(main())


@contextlib.contextmanager
def _rust_log(value: str | None) -> Iterator[None]:
    """``RUST_LOG`` set to ``value`` (unless the user set it) while rerun is imported: its
    logger reads it once, so the variable is restored at once (children do not see it)."""
    if value is None or "RUST_LOG" in os.environ:
        yield
        return
    os.environ["RUST_LOG"] = value
    try:
        yield
    finally:
        os.environ.pop("RUST_LOG", None)


# --------------------------------------------------------------------------- the rest


def _register_commands() -> None:
    """Commands that live in their own modules (replay, plot, figures, Monte Carlo
    batches, sweeps, reports)."""
    from uuvnet.app.cli.figures import figures_command
    from uuvnet.app.cli.mc import mc_command
    from uuvnet.app.cli.plot import plot_command
    from uuvnet.app.cli.replay import replay_command
    from uuvnet.app.cli.report import report_command
    from uuvnet.app.cli.sweep import sweep_command

    for command in (
        replay_command,
        plot_command,
        figures_command,
        mc_command,
        sweep_command,
        report_command,
    ):
        main.add_command(command)


_register_commands()
