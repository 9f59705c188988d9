"""``laserbench extractors``: the installed extractors, how each runs, and (``--params``) their
parameters."""

from __future__ import annotations

from typing import Annotated

import typer

app = typer.Typer()


@app.command("extractors")
def list_extractors(
    params: Annotated[
        bool, typer.Option("--params", help="Also list every parameter: default, type and meaning.")
    ] = False,
):
    """List installed extractors: name, how they run (in-process or isolated), description, reference.

    Built-ins run in the bench's process; third-party plugins and ad-hoc ``file.py:function``
    extractors run isolated in a worker process (timeout, memory limit, crash containment).
    """
    import warnings

    from bench.cli.tables import print_extractors
    from extractors import registry

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rows = registry.describe_all()
    for w in caught:  # a broken plugin is listed (BROKEN: ...) and named once on stderr
        typer.echo(f"laserbench: warning: {w.message}", err=True)
    print_extractors(rows, params=params)
