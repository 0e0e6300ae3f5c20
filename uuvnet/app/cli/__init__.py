"""The ``uuvnet`` command line: a thin click layer over the library."""

from uuvnet.app.cli.main import main

__all__ = ["main"]
