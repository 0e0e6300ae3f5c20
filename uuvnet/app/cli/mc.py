"""``uuvnet mc``: a Monte Carlo batch from the command line."""

from __future__ import annotations

import json
from pathlib import Path

import click
from rich.console import Console

from uuvnet.app.batch.executors import MAX_WORKERS
from uuvnet.app.cli.common import (
    USER_ERRORS,
    allow_import_option,
    dask_scheduler,
    format_user_error,
)
from uuvnet.app.outputs import OutputLocked, OutputWriteError, writable_file, write_text_atomic
from uuvnet.app.scenarios import load_scenario_with_path, parse_set_options, scenario_warnings
from uuvnet.app.signals import sigterm_as_interrupt
from uuvnet.core.config import MAX_SEED, Scenario, config_hash

#: Exit codes of ``uuvnet mc`` (docs/batch.md): 0 every run completed (reached rendezvous
#: or timed out), 1 some runs did not complete (a worker died), 2 bad input (scenario,
#: options, a results file locked by another batch), 3 some runs raised, 130 interrupted.
EXIT_LOST, EXIT_USAGE, EXIT_RAISED, EXIT_INTERRUPTED = 1, 2, 3, 130


def _default_out(scenario: Scenario) -> Path:
    return Path("mc") / f"{scenario.name}-{config_hash(scenario)}.jsonl"


def _n_kept(out: Path, sc: Scenario, seeds: range) -> int:
    """How many of this batch's seeds are in the results file."""
    from uuvnet.app.batch.summary import summarise

    try:
        return summarise(out, scenario_hash=config_hash(sc), seeds=seeds).n_runs
    except (OSError, ValueError):  # not yet checked (interrupted before): none of ours
        return 0


@click.command("mc")
@click.argument("scenario")
@click.option("--runs", "-n", type=click.IntRange(min=1), required=True, help="Number of runs.")
@click.option(
    "--seed-start",
    type=click.IntRange(min=0, max=MAX_SEED),
    default=0,
    show_default=True,
    help="Run i uses seed SEED_START + i.",
)
@click.option(
    "--workers",
    "-w",
    type=click.IntRange(min=1, max=MAX_WORKERS),
    default=2,
    show_default=True,
    help="Worker processes (local pool or dask LocalCluster); 1 runs in this process.",
)
@click.option(
    "--dask",
    "dask_address",
    metavar="ADDRESS|local",
    default=None,
    help="Run on dask: 'local' starts a LocalCluster, tcp://HOST:PORT uses your scheduler.",
)
@click.option(
    "--out",
    "-o",
    type=click.Path(path_type=Path),
    default=None,
    help="JSONL results file [default: mc/NAME-HASH.jsonl].",
)
@click.option(
    "--set",
    "sets",
    multiple=True,
    metavar="KEY=VALUE",
    help="Override a config key, e.g. --set fleet.n_uuvs=10 (value as a TOML literal).",
)
@click.option(
    "--resume/--no-resume",
    default=True,
    show_default=True,
    help="Skip seeds already in the file; --no-resume starts the file afresh.",
)
@click.option("--retry-errors", is_flag=True, help="With --resume, run again runs that raised.")
@click.option("--progress/--no-progress", default=True, show_default=True)
@allow_import_option
@click.option(
    "--summary-json",
    type=click.Path(path_type=Path),
    default=None,
    help="Also write the summary as JSON to this file.",
)
@click.pass_context
@sigterm_as_interrupt()
def mc_command(
    ctx: click.Context,
    scenario: str,
    runs: int,
    seed_start: int,
    workers: int,
    dask_address: str | None,
    out: Path | None,
    sets: tuple[str, ...],
    resume: bool,
    retry_errors: bool,
    progress: bool,
    allow_import: bool,
    summary_json: Path | None,
) -> None:
    """Monte Carlo batch: run SCENARIO with seeds SEED_START .. SEED_START+RUNS-1.

    Every finished run is appended to a JSONL file at once; running the same command
    again resumes (seeds already in the file are skipped).
    """
    # SIGTERM is KeyboardInterrupt from the first line (the decorator): `kill` stops the
    # workers and keeps runs, as Ctrl-C
    # the batch machinery (process pools, progress bars) is imported by this command only
    from uuvnet.app.batch.executors import check_seeds, run_batch

    sc: Scenario | None = None
    try:  # sizes first: nothing is listed, loaded or run for a batch that cannot be
        check_seeds(
            runs, seed_start, seed_start + runs - 1, f"--runs {runs} --seed-start {seed_start}"
        )
    except ValueError as e:
        click.echo(f"uuvnet: {e}", err=True)
        ctx.exit(EXIT_USAGE)
    seeds = range(seed_start, seed_start + runs)
    try:
        overrides = parse_set_options(sets)
        sc, _ = load_scenario_with_path(scenario, overrides, allow_import)
        for text in scenario_warnings(sc):
            click.echo(f"uuvnet: warning: {text}", err=True)
        out = writable_file(out or _default_out(sc), "--out")
        if summary_json is not None:
            writable_file(summary_json, "--summary-json")
        scheduler = dask_scheduler(dask_address)
        summary = run_batch(
            scenario,
            seeds,
            out,
            workers=workers,
            overrides=overrides,
            scheduler=scheduler,
            progress=progress,
            resume=resume,
            retry_errors=retry_errors,
            console=Console(stderr=True),
            allow_import=allow_import,
        )
    except OutputWriteError as e:  # a full disk during the batch: the input was fine
        kept = ""
        if sc is not None and out is not None:
            n = _n_kept(out, sc, seeds)
            kept = f"; {n} of {runs} runs are in {out}: make room and run the same command again"
        click.echo(format_user_error(e) + kept, err=True)
        ctx.exit(EXIT_LOST)
    except OutputLocked as e:  # another batch on this file
        click.echo(f"uuvnet: {e}", err=True)
        ctx.exit(EXIT_USAGE)
    except USER_ERRORS as e:
        click.echo(format_user_error(e), err=True)
        ctx.exit(EXIT_USAGE)
    except ConnectionError as e:
        click.echo(f"uuvnet: {e}", err=True)
        ctx.exit(EXIT_USAGE)
    except KeyboardInterrupt:
        if sc is None or out is None:
            click.echo("\ninterrupted before any run", err=True)
            ctx.exit(EXIT_INTERRUPTED)
        n = _n_kept(out, sc, seeds)
        click.echo(
            f"\ninterrupted: {n} of {runs} runs are in {out}; run the same command again to resume",
            err=True,
        )
        ctx.exit(EXIT_INTERRUPTED)
    console = Console()
    console.print(summary.to_rich())
    if summary_json is not None:
        try:
            write_text_atomic(
                summary_json, json.dumps(summary.to_dict(), indent=1) + "\n", "--summary-json"
            )
        except OutputWriteError as e:
            click.echo(format_user_error(e), err=True)
            ctx.exit(EXIT_LOST)
    console.print(f"results: {out} ({summary.n_runs} runs of this batch)")
    if summary.n_lost:
        first = next(iter(summary.lost.values()))
        click.echo(
            f"uuvnet: {summary.n_lost} runs did not complete ({first}); run the same "
            "command again to run them",
            err=True,
        )
        ctx.exit(EXIT_LOST)
    if summary.n_errors:
        first = next(iter(summary.errors))
        click.echo(
            f"uuvnet: {summary.n_errors} of {summary.n_runs} runs raised ({first}); their "
            f"records in {out} have an error field; --retry-errors runs them again",
            err=True,
        )
        ctx.exit(EXIT_RAISED)
