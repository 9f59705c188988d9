"""The command line (typer): parse, call, print; no logic. ``main`` is the ``laserbench`` script."""

from bench.cli.app import main

__all__ = ["main"]
