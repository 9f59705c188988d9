"""``laserbench report RESULTS``: the HTML and Markdown report of a results folder."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from bench.errors import UserInputError

app = typer.Typer()


@app.command()
def report(
    results: Annotated[Path, typer.Argument(help="Results folder written by `laserbench run`.")] = Path(
        "results"
    ),
):
    """Write RESULTS/report.html (self-contained) and RESULTS/report.md with figures."""
    from bench.reporting.report import write_report

    if not results.is_dir():
        raise UserInputError(f"results folder not found: {results}")
    paths = write_report(results)
    typer.echo(f"report: {', '.join(str(p) for p in paths)}", err=True)
