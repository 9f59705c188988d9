"""``laserbench regression`` command group: regenerate, check and probe the rendered-image goldens.

Only typer is imported at start-up; the harness (:mod:`bench.harness.regression`) is imported
inside the commands.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

app = typer.Typer(
    name="regression",
    no_args_is_help=True,
    help="Rendered-image regression goldens: regenerate, check, sensitivity.",
)


def _say(message: str) -> None:
    typer.echo(message, err=True)


@app.command()
def regenerate(
    names: Annotated[list[str] | None, typer.Argument(help="Cases (default: all).")] = None,
    folder: Annotated[
        Path | None,
        typer.Option("--dir", help="Golden folder (default: $LASERBENCH_GOLDENS or tests/data/goldens)."),
    ] = None,
):
    """Render the goldens and store them (after an intended change of scenes, plugins or sensor)."""
    from bench.cli.main import fail
    from bench.harness import regression

    try:
        written = regression.regenerate(names or None, folder, progress=_say)
    except ValueError as exc:  # an unknown case name: the user's mistake
        fail(str(exc))
    for path in written:
        _say(f"wrote {path} ({path.stat().st_size / 1024:.0f} KiB)")


@app.command()
def check(
    names: Annotated[list[str] | None, typer.Argument(help="Cases (default: all).")] = None,
    diagnostics: Annotated[Path, typer.Option(help="Folder for failure images.")] = Path("out/regression"),
):
    """Check cases against the stored goldens; exit 1 when one fails."""
    from bench.harness import regression
    from bench.render.mitsuba_env import DEFAULT_CPU_VARIANT, ensure_variant

    ensure_variant(DEFAULT_CPU_VARIANT)
    bad = 0
    for name in names or regression.CASES:
        result = regression.check(name)
        if not result.passed:
            regression.write_diagnostics(result, diagnostics / name)
            bad += 1
        typer.echo(("PASS " if result.passed else "FAIL ") + result.summary())
    if bad:
        raise typer.Exit(1)


@app.command()
def sensitivity(name: Annotated[str, typer.Argument(help="Case.")] = "profile_target"):
    """Verdicts for another seed, a 0.1 px laser shift and a +2 % power change."""
    from bench.harness import regression
    from bench.render.mitsuba_env import DEFAULT_CPU_VARIANT, ensure_variant

    ensure_variant(DEFAULT_CPU_VARIANT)
    for label, result in regression.sensitivity(name).items():
        typer.echo(f"{label}: {'PASS' if result.passed else 'FAIL'} {result.summary()}")
    sys.stdout.flush()
