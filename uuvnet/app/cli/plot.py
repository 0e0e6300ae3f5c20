"""``uuvnet plot``: a paper-style figure of a recording or a results file."""

from __future__ import annotations

import math
from pathlib import Path

import click

from uuvnet.app.cli.formats import format_for, format_option
from uuvnet.app.outputs import OutputError, writable_file
from uuvnet.app.plotting import FIGURES, figure


@click.command("plot")
@click.argument("source", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option(
    "--figure",
    "which",
    type=click.Choice(FIGURES),
    default="final",
    show_default=True,
    help="initial (Fig. 5), t20 (Figs. 6, 9), trajectories (Figs. 7, 10, 12), final "
    "(Figs. 8, 11, 13).",
)
@click.option(
    "--out",
    type=click.Path(path_type=Path),
    required=True,
    help="Figure file to write (png, svg or pdf: --format, else the suffix, else png).",
)
@format_option(default=None)
@click.option(
    "--time",
    "t",
    type=float,
    default=None,
    help="Time of the figure in s (t20: drawn at the first tick at or after it; default the "
    "tree rebuilt after the first fault, else the fault, else 20; trajectories/final: "
    "default the end).",
)
def plot_command(source: Path, which: str, out: Path, t: float | None, fmt: str | None) -> None:
    """Draw a paper-style figure of RUN.rrd or a results.json (with trajectory)."""
    if t is not None and (not math.isfinite(t) or t < 0):  # before the (slow) reading
        click.echo(f"uuvnet: plot: --time {t:g}: must be a finite time >= 0 s", err=True)
        raise SystemExit(2)
    try:
        fmt = format_for(out, fmt)
    except click.UsageError as exc:
        click.echo(f"uuvnet: plot: {exc.message}", err=True)
        raise SystemExit(2) from None
    writable_file(out, "--out")  # before the (slow) reading and drawing
    try:
        path = figure(source, which, out, t, fmt=fmt)
    except OutputError:
        raise  # the group's one line (exit 1 for a failed write)
    except (ValueError, OSError) as exc:
        click.echo(f"uuvnet: plot: {exc}", err=True)
        raise SystemExit(2) from None
    click.echo(f"wrote {path}")
