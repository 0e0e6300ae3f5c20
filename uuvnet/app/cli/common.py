"""What every command shares: user errors reported in one line with exit code 2, and the
SCENARIO argument with ``--set`` and ``--seed``."""

from __future__ import annotations

import contextlib
import errno
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import click

from uuvnet.acoustics.registry import ModelOutputError
from uuvnet.app.outputs import OutputError, OutputWriteError
from uuvnet.app.scenarios import (
    ScenarioError,
    load_scenario_with_path,
    parse_set_options,
    scenario_warnings,
)
from uuvnet.core.config import MAX_SEED, Scenario
from uuvnet.sim.deployment import DeploymentError

#: Exceptions that are the user's input, not a bug: reported briefly, exit code 2.
USER_ERRORS: tuple[type[Exception], ...] = (ScenarioError, DeploymentError, OutputError)


#: Exit code of a write that failed during the work (a full disk): the input was fine.
EXIT_WRITE_FAILED = 1


class UUVNetGroup(click.Group):
    """A click group whose commands report :data:`USER_ERRORS` without a traceback (exit
    2), a write that failed during the work in one line (exit 1), and a standard output
    that cannot take the command's text (``> /dev/full``) in one line (exit 1)."""

    def invoke(self, ctx: click.Context) -> Any:
        try:
            out = super().invoke(ctx)
            flush_stdout()
            return out
        except OutputWriteError as e:
            click.echo(format_user_error(e), err=True)
            ctx.exit(EXIT_WRITE_FAILED)
        except USER_ERRORS as e:
            click.echo(format_user_error(e), err=True)
            ctx.exit(2)
        except click.UsageError as e:  # a bad option value: one line, not click's three
            where = e.ctx.command_path if e.ctx is not None else "uuvnet"
            click.echo(f"uuvnet: {e.format_message()} (see {where} --help)", err=True)
            ctx.exit(2)
        except ModelOutputError as e:
            click.echo(f"uuvnet: model error: {e}", err=True)
            ctx.exit(1)

    def main(self, *args: Any, **kwargs: Any) -> Any:
        """click's ``main``, with a write that no output check could foresee (standard
        output to /dev/full, even for ``--help``) as one line and exit 1."""
        try:
            return super().main(*args, **kwargs)
        except OSError as e:
            if e.errno not in WRITE_ERRNOS:
                raise
            _drop_stdout_if_broken()  # no second error at exit
            where = e.filename or "standard output"
            click.echo(f"uuvnet: output error: {where}: cannot write: {e.strerror}", err=True)
            sys.exit(EXIT_WRITE_FAILED)


#: ``errno`` values of a write that failed for want of room or of a reader.
WRITE_ERRNOS = {errno.ENOSPC, errno.EFBIG, errno.EPIPE, errno.EDQUOT, errno.EIO, errno.EROFS}


def _drop_stdout_if_broken() -> None:
    """Point standard output at /dev/null when it cannot take what is buffered, so the
    interpreter's flush at exit raises nothing."""
    try:
        sys.stdout.flush()
    except OSError:
        with contextlib.suppress(OSError):
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())


def flush_stdout() -> None:
    """Flush standard output now, so that a full device or a closed pipe is one
    :class:`OutputWriteError` instead of a traceback when the interpreter exits."""
    try:
        sys.stdout.flush()
    except OSError as e:
        with contextlib.suppress(OSError):  # no second error at exit
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        raise OutputWriteError(f"standard output: cannot write: {e.strerror or e}") from None


def format_user_error(e: Exception) -> str:
    """``uuvnet: scenario error: ...``; several problems are listed one per line."""
    if isinstance(e, ScenarioError):
        kind = "scenario error"
    elif isinstance(e, OutputError):
        kind = "output error"
    else:
        kind = "deployment error"
    lines = str(e).splitlines() or [""]
    if len(lines) == 1:
        return f"uuvnet: {kind}: {lines[0]}"
    return f"uuvnet: {kind}: {len(lines)} problems:\n" + "\n".join(f"  {x}" for x in lines)


def allow_import_option(f: Callable[..., Any]) -> Callable[..., Any]:
    """``--allow-import``: honour channel import paths in the scenario (they run code)."""
    return click.option(
        "--allow-import",
        is_flag=True,
        help="Let the scenario name channel models by import path 'pkg.mod:Name' "
        "(this imports and runs that code; installed plug-ins need no permission).",
    )(f)


def scenario_options(f: Callable[..., Any]) -> Callable[..., Any]:
    """The SCENARIO argument with ``--set KEY=VALUE`` (repeatable), ``--seed N`` and
    ``--allow-import``."""
    f = allow_import_option(f)
    f = click.option(
        "--seed",
        type=click.IntRange(min=0, max=MAX_SEED),
        default=None,
        help="Seed (overrides run.seed).",
    )(f)
    f = click.option(
        "--set",
        "sets",
        multiple=True,
        metavar="KEY=VALUE",
        help="Override a config key, e.g. --set fleet.n_uuvs=10 (value as a TOML literal).",
    )(f)
    return click.argument("scenario")(f)


def load_from_cli(
    scenario: str,
    sets: tuple[str, ...] = (),
    seed: int | None = None,
    allow_import: bool = False,
) -> tuple[Scenario, Path]:
    """The scenario with ``--set`` overrides and ``--seed`` (as ``run.seed``) applied."""
    overrides: dict[str, Any] = parse_set_options(sets)
    if seed is not None:
        overrides["run.seed"] = seed
    sc, path = load_scenario_with_path(scenario, overrides, allow_import)
    for text in scenario_warnings(sc):
        click.echo(f"uuvnet: warning: {text}", err=True)
    return sc, path


def dask_scheduler(dask_address: str | None) -> str | None:
    """``--dask``: None (local pool), ``local-dask`` for 'local', else a scheduler address."""
    from uuvnet.app.batch.executors import LOCAL_DASK, _check_scheduler

    if dask_address is None:
        return None
    scheduler = "local-dask" if dask_address in LOCAL_DASK else dask_address
    try:
        _check_scheduler(scheduler)
    except ValueError:
        raise click.BadParameter(
            f"{dask_address!r}: give 'local' or a scheduler address such as tcp://host:8786",
            param_hint="'--dask'",
        ) from None
    return scheduler
