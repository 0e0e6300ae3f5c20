"""``uuvnet figures``: the paper's Figures 5-13 of one scenario and seed."""

from __future__ import annotations

from pathlib import Path

import click
from rich.console import Console

from uuvnet.app.cli.common import scenario_options
from uuvnet.app.outputs import writable_dir
from uuvnet.app.scenarios import parse_set_options


@click.command("figures")
@scenario_options
@click.option(
    "--out", "-o", type=click.Path(path_type=Path), required=True,  # checked by writable_dir
    help="Folder for the PNGs and index.md.",
)  # fmt: skip
def figures_command(scenario: str, sets: tuple[str, ...], seed: int | None, out: Path) -> None:
    """Run SCENARIO (fault-free, e.g. paper) and its discard and waypoint variants with one
    seed, and draw the paper's Figures 5-13 into OUT with an index.md."""
    writable_dir(out, "--out")  # before the three runs
    console = Console(stderr=True)
    with console.status(f"running {scenario} and its fault variants..."):
        from uuvnet.app.figures import make_paper_figures  # matplotlib: on use

        made = make_paper_figures(scenario, out, seed=seed, overrides=parse_set_options(sets))
    for m in made:
        click.echo(f"Figure {m.number:2d}: {m.path}")
    click.echo(f"index: {out / 'index.md'}")
