"""``laserbench perf`` command group (filled in by the performance harness)."""

from __future__ import annotations

import typer

perf_app = typer.Typer(add_completion=False, help="Performance harness: run time against error.")
