"""``--format png|svg|pdf`` for the commands that draw (``figures``, ``plot``, ``report``):
anything else is one line on stderr and exit code 2 (not click's three-line usage error)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import click

from uuvnet.app.plotting import FORMATS


def _check(ctx: click.Context, param: click.Parameter, value: str | None) -> str | None:
    if value is None:
        return None
    fmt = value.lower()
    if fmt not in FORMATS:
        click.echo(f"uuvnet: --format {value!r}: choose one of {', '.join(FORMATS)}", err=True)
        ctx.exit(2)
    return fmt


def format_option(default: str | None = "png") -> Callable[[Callable[..., Any]], Any]:
    """The ``--format`` option, checked as it is parsed."""
    return click.option(
        "--format",
        "fmt",
        default=default,
        callback=_check,
        metavar="png|svg|pdf",
        show_default=default is not None,
        help="File format of the figures.",
    )


def format_for(out: Path, fmt: str | None) -> str:
    """The format to write ``out`` in: ``--format``, else ``out``'s suffix when it is
    one of :data:`FORMATS`, else png; a suffix that names another format is refused."""
    suffix = out.suffix.lower().lstrip(".")
    if fmt is None:
        return suffix if suffix in FORMATS else "png"
    if suffix in FORMATS and suffix != fmt:
        raise click.UsageError(f"--out {out} ends in .{suffix} but --format is {fmt}")
    return fmt
