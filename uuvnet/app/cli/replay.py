"""``uuvnet replay``: open a recording in the Rerun viewer."""

from __future__ import annotations

from pathlib import Path

import click

from uuvnet.app.replay import replay

#: A TCP port number.
PORT = click.IntRange(1, 65535)


@click.command("replay")
@click.argument("run", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("--web", is_flag=True, help="Serve the web viewer on 127.0.0.1 and print its URL.")
@click.option("--web-port", type=PORT, default=None, help="HTTP port of the web viewer (--web).")
@click.option("--port", "grpc_port", type=PORT, default=None, help="gRPC port (--web).")
def replay_command(run: Path, web: bool, web_port: int | None, grpc_port: int | None) -> None:
    """Open RUN.rrd in the Rerun viewer (prints how to open it when there is no display)."""
    try:
        code = replay(run, web=web, web_port=web_port, grpc_port=grpc_port, echo=click.echo)
    except ValueError as e:  # not a readable recording
        click.echo(f"uuvnet: replay: {e}", err=True)
        raise SystemExit(2) from None
    except (RuntimeError, TimeoutError) as e:  # the viewer did not start (port taken, ...)
        click.echo(f"uuvnet: replay: {e}", err=True)
        raise SystemExit(1) from None
    if code:
        raise SystemExit(code)
