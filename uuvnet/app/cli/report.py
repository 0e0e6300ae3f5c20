"""``uuvnet report``: statistics with confidence intervals, plots and report.md."""

from __future__ import annotations

from pathlib import Path

import click

from uuvnet.app.cli.formats import format_option
from uuvnet.app.outputs import OutputError, writable_dir


@click.command("report")
@click.argument("results", type=click.Path(exists=True, path_type=Path))
@click.option(
    "--out", "-o", type=click.Path(path_type=Path), required=True,  # checked by writable_dir
    help="Folder for report.md, summary.csv/json and the plots.",
)  # fmt: skip
@format_option()
@click.option(
    "--confidence", type=click.FloatRange(0.5, 0.999), default=0.95, show_default=True,
    help="Confidence level of every interval.",
)  # fmt: skip
@click.pass_context
def report_command(
    ctx: click.Context, results: Path, out: Path, confidence: float, fmt: str
) -> None:
    """Summarise RESULTS (a sweep folder, its results.parquet, or an mc JSONL file) per
    cell with confidence intervals, and write OUT/report.md with its plots."""
    writable_dir(out, "--out")  # before the reading; the group reports it (exit 2)
    try:
        from uuvnet.app.report import make_report  # matplotlib and pyarrow: on use

        report = make_report(results, out, confidence, fmt=fmt)
    except OutputError:
        raise  # a write that failed: the group's one line, exit 1
    except (ValueError, OSError) as e:  # pyarrow errors are ValueError or OSError
        click.echo(f"uuvnet: {e}", err=True)
        ctx.exit(2)
    click.echo(f"{len(report.cells)} cells; wrote {report.files['report.md']}")
