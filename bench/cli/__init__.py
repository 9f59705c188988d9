"""The command line (typer): parse, call, print; no logic. ``main`` is the ``laserbench`` script."""

import os
import signal


def _interrupted_while_starting(number, frame):
    # Ctrl-C while the CLI's libraries import: nothing is written yet, so leave at once with one
    # line (a KeyboardInterrupt here would print an import traceback). ``main`` restores the
    # default handler before any command runs.
    os.write(2, b"laserbench: error: interrupted\n")
    os._exit(130)


signal.signal(signal.SIGINT, _interrupted_while_starting)

from bench.cli.app import main  # noqa: E402

__all__ = ["main"]
