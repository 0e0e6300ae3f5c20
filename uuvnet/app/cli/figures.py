"""``uuvnet figures``: the paper's Figures 5-13 of one scenario and seed."""

from __future__ import annotations

from pathlib import Path

import click
from rich.console import Console

from uuvnet.acoustics.registry import import_permission
from uuvnet.app.cli.common import scenario_options
from uuvnet.app.cli.formats import format_option
from uuvnet.app.outputs import writable_dir
from uuvnet.app.progress import run_progress
from uuvnet.app.scenarios import parse_set_options
from uuvnet.core.config import Scenario
from uuvnet.core.observe import Observer


@click.command("figures")
@scenario_options
@click.option(
    "--out", "-o", type=click.Path(path_type=Path), required=True,  # checked by writable_dir
    help="Folder for the figures and index.md.",
)  # fmt: skip
@format_option()
@click.option("--quiet", "-q", is_flag=True, help="No progress lines.")
def figures_command(
    scenario: str,
    sets: tuple[str, ...],
    seed: int | None,
    allow_import: bool,
    out: Path,
    fmt: str,
    quiet: bool,
) -> None:
    """Run SCENARIO (fault-free, e.g. paper) and its discard and waypoint variants with one
    seed, and draw the paper's Figures 5-13 into OUT with an index.md."""
    writable_dir(out, "--out")  # before the three runs
    from uuvnet.app.figures import make_paper_figures  # matplotlib: on use

    with run_progress(Console(stderr=True), enabled=not quiet) as lines:  # a terminal only

        def observe(variant: str, sc: Scenario) -> list[Observer]:
            return lines.observers(f"{variant}: {sc.name}", sc)

        with import_permission(allow_import):
            made = make_paper_figures(
                scenario, out, seed=seed, overrides=parse_set_options(sets), fmt=fmt,
                observe=observe,
            )  # fmt: skip
    for m in made:
        click.echo(f"Figure {m.number:2d}: {m.path}")
    click.echo(f"index: {out / 'index.md'}")
