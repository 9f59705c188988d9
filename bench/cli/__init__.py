"""The command line (typer): parse, call, print; no logic. One module per command (``render``,
``run``, ``scan``, ...; ``experiment``, ``perf`` and ``regression`` are command groups),
assembled in :mod:`bench.cli.main`, whose ``main`` is the ``laserbench`` script. Shared pieces:
:mod:`~bench.cli.options` (options declared once), :mod:`~bench.cli.progress` (the one progress
display), :mod:`~bench.cli.tables` (the console tables).

Importing this package (or any module in it) imports no heavy library and leaves the SIGINT
handler alone; :func:`main` takes Ctrl-C over when it starts.
"""

from bench.cli.main import main

__all__ = ["main"]
