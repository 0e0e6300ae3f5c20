"""What every command shares: user errors reported in one line with exit code 2, and the
SCENARIO argument with ``--set`` and ``--seed``."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import click

from uuvnet.acoustics.registry import ModelOutputError
from uuvnet.app.outputs import OutputError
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


class UUVNetGroup(click.Group):
    """A click group whose commands report :data:`USER_ERRORS` without a traceback (exit
    2), and a plug-in model's bad output during a run in one line too (exit 1)."""

    def invoke(self, ctx: click.Context) -> Any:
        try:
            return super().invoke(ctx)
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


def format_user_error(e: Exception) -> str:
    """``uuvnet: scenario error: ...``; several problems are listed one per line."""
    kind = {ScenarioError: "scenario error", OutputError: "output error"}.get(
        type(e), "deployment error"
    )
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
