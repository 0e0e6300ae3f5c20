"""``uuvnet sweep``: a scenario over a grid of parameter values, into one table."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import click
from rich.console import Console
from rich.table import Table

from uuvnet.acoustics.registry import import_permission
from uuvnet.app.batch.executors import MAX_WORKERS
from uuvnet.app.cli.common import (
    USER_ERRORS,
    allow_import_option,
    dask_scheduler,
    format_user_error,
)
from uuvnet.app.errors import literal
from uuvnet.app.outputs import OutputLocked, OutputWriteError, writable_dir
from uuvnet.app.signals import sigterm_as_interrupt
from uuvnet.core.config import MAX_SEED

if TYPE_CHECKING:
    from uuvnet.app.batch.sweep import SweepResult


@click.command("sweep")
@click.argument("scenario")
@click.option(
    "--set", "sets", multiple=True, metavar="KEY=V1,V2,...",
    help="A swept key and its values (TOML literals); repeat for a grid (cartesian product).",
)  # fmt: skip
@click.option(
    "--runs", "-n", type=click.IntRange(min=1), default=None,
    help="Seeds per cell [default: runs in the file's [sweep] table].",
)  # fmt: skip
@click.option(
    "--seed-start", type=click.IntRange(min=0, max=MAX_SEED), default=None,
    help="Run i of every cell uses seed SEED_START + i [default: the file's, else 0].",
)  # fmt: skip
@click.option(
    "--out", "-o", type=click.Path(path_type=Path), required=True,  # checked by writable_dir
    help="Folder for runs.jsonl, results.parquet and sweep.json.",
)  # fmt: skip
@click.option(
    "--workers", "-w", type=click.IntRange(min=1, max=MAX_WORKERS), default=2, show_default=True,
    help="Worker processes (local pool or dask LocalCluster); 1 runs in this process.",
)  # fmt: skip
@click.option(
    "--dask", "dask_address", metavar="ADDRESS|local", default=None,
    help="Run on dask: 'local' starts a LocalCluster, tcp://HOST:PORT uses your scheduler.",
)  # fmt: skip
@click.option("--csv", "write_csv", is_flag=True, help="Also write results.csv.")
@click.option(
    "--resume/--no-resume", default=True, show_default=True,
    help="Skip (cell, seed) pairs already in runs.jsonl; --no-resume starts afresh.",
)  # fmt: skip
@click.option("--retry-errors", is_flag=True, help="With --resume, run again runs that raised.")
@click.option("--progress/--no-progress", default=True, show_default=True)
@allow_import_option
@click.pass_context
@sigterm_as_interrupt()
def sweep_command(
    ctx: click.Context,
    scenario: str,
    sets: tuple[str, ...],
    runs: int | None,
    seed_start: int | None,
    out: Path,
    workers: int,
    dask_address: str | None,
    write_csv: bool,
    resume: bool,
    retry_errors: bool,
    progress: bool,
    allow_import: bool,
) -> None:
    """Run SCENARIO for every combination of the --set value lists (and the file's
    [sweep.grid]), the same seeds in every cell, into OUT/results.parquet."""
    # SIGTERM is KeyboardInterrupt from the first line (the decorator): `kill` stops the
    # workers and keeps runs, as Ctrl-C
    scheduler = dask_scheduler(dask_address)
    try:
        from uuvnet.app.batch.sweep import parse_grid_options, plan_sweep, run_sweep

        with import_permission(allow_import):  # the cells' channels are checked (and marked)
            plan = plan_sweep(scenario, parse_grid_options(sets), runs, seed_start)
        writable_dir(out, "--out")  # after the checks of the input, before any run
        result = run_sweep(
            plan,
            out,
            workers=workers,
            scheduler=scheduler,
            progress=progress,
            resume=resume,
            retry_errors=retry_errors,
            csv=write_csv,
            console=Console(stderr=True),
        )
    except OutputWriteError as e:  # a full disk during the sweep: the input was fine
        kept = (
            f"; finished runs are in {out / 'runs.jsonl'}: make room and run the same command again"
        )
        click.echo(format_user_error(e) + kept, err=True)
        ctx.exit(1)
    except OutputLocked as e:
        click.echo(f"uuvnet: {e}", err=True)
        ctx.exit(2)
    except USER_ERRORS as e:
        click.echo(format_user_error(e), err=True)
        ctx.exit(2)
    except ConnectionError as e:
        click.echo(f"uuvnet: {e}", err=True)
        ctx.exit(2)
    except KeyboardInterrupt:
        click.echo(
            f"\ninterrupted: finished runs are in {out}; run the same command again to resume",
            err=True,
        )
        ctx.exit(130)
    console = Console()
    _print_cells(console, result)
    console.print(
        f"{result.table.num_rows} rows ({len(plan.cells)} cells x {len(plan.seeds)} seeds; "
        f"{result.n_executed} run now, {result.n_skipped} already done): {result.results_path}"
        + (f", {result.csv_path}" if result.csv_path else "")
    )
    console.print(f"report: uuvnet report {out} --out {out / 'report'}")
    if result.lost:
        first = next(iter(result.lost.values()))
        click.echo(
            f"uuvnet: {len(result.lost)} runs did not complete ({first}); run the same "
            "command again to run them",
            err=True,
        )
        ctx.exit(1)


def _print_cells(console: Console, result: SweepResult) -> None:
    """Runs and successes per cell (the full statistics are ``uuvnet report``'s)."""
    t = result.table
    params = result.plan.params
    table = Table(title=f"Sweep: {result.plan.cells[0].scenario.name}")
    for p in params:
        table.add_column(p)
    for col in ("runs", "rendezvous"):
        table.add_column(col, justify="right")
    cells = t.column("cell").to_pylist() if t.num_rows else []
    success = t.column("success").to_pylist() if t.num_rows else []
    for c in result.plan.cells:
        mine = [s for ci, s in zip(cells, success, strict=True) if ci == c.index]
        vals = [literal(c.params[p]) for p in params]
        table.add_row(*vals, str(len(mine)), str(sum(s is True for s in mine)))
    console.print(table)
