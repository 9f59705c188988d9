"""``laserbench perf`` command group: the performance harness and ``perf compare``.

Imported by ``bench/cli/app.py`` at start-up, so only typer is imported here; the harness
(:mod:`bench.harness.perf`, numpy, Mitsuba) is imported inside the commands.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Annotated

import typer

perf_app = typer.Typer(
    add_completion=False,
    help="Performance harness: run time against error, cost growth and the physical limit.",
    pretty_exceptions_enable=False,
)


def _fail(message: str) -> None:
    typer.echo(f"laserbench: error: {message}", err=True)
    raise typer.Exit(2)


def _say(message: str) -> None:
    """Progress on stderr, only on a terminal outside CI."""
    if sys.stderr.isatty() and not os.environ.get("CI"):
        typer.echo(f"perf: {message}", err=True)


@perf_app.callback(invoke_without_command=True)
def perf(
    ctx: typer.Context,
    quick: Annotated[
        bool, typer.Option("--quick", help="Fewer repeats, seeds and frames (under 2 minutes).")
    ] = False,
    out: Annotated[Path, typer.Option(help="Output folder for perf.json, perf.md and the plots.")] = Path(
        "results/perf"
    ),
    frames: Annotated[int | None, typer.Option(help="Scan frames (default: 20 quick, 200 full).")] = None,
    extractors: Annotated[
        str | None, typer.Option(help="Comma-separated extractors (default: every built-in).")
    ] = None,
) -> None:
    """Measure extractor throughput, time against error, rendering, scanning and the CRLB."""
    if ctx.invoked_subcommand is not None:
        return
    if frames is not None and frames < 3:
        _fail(f"--frames must be >= 3, got {frames}")
    from bench import fileio

    try:
        fileio.writable_dir(out)
    except ValueError as exc:
        _fail(str(exc))
    names = None
    if extractors is not None:
        from extractors import registry

        try:
            names = registry.resolve_list(extractors)
        except ValueError as exc:
            _fail(f"--extractors: {exc}")
    from bench.harness import perf as harness
    from bench.reporting import perf_report

    try:
        doc = harness.run_perf(
            out,
            quick=quick,
            frames=frames,
            extractors=names,
            progress=_say,
            report=perf_report.write_perf_report,
        )
    except (ValueError, RuntimeError) as exc:
        _fail(str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__)
    typer.echo(perf_report.summary_line(doc, out))


@perf_app.command("extractors")
def extractors_speed(
    names: Annotated[str | None, typer.Option(help="Comma-separated extractors (default: all).")] = None,
    repeats: Annotated[int, typer.Option(help="Timed calls per extractor.")] = 50,
):
    """Time every extractor on the 640 x 480 synthetic frame against one memory pass."""
    from bench.harness import extractor_speed
    from extractors import registry

    chosen = registry.resolve_list(names) if names else None
    try:
        rows = extractor_speed.measure(chosen, repeats=repeats)
    except ValueError as exc:
        _fail(str(exc))
    typer.echo(extractor_speed.format_table(rows))


@perf_app.command("compare")
def compare(
    old: Annotated[Path, typer.Argument(help="Old perf.json (or a folder holding one).")],
    new: Annotated[Path, typer.Argument(help="New perf.json (or a folder holding one).")],
    only_significant: Annotated[
        bool, typer.Option("--significant", help="List only the significant changes.")
    ] = False,
) -> None:
    """Ratios NEW / OLD per figure; significant only when outside run-to-run noise."""
    from bench.harness import perf as harness
    from bench.reporting import perf_report

    try:
        a, b = harness.load_perf(old), harness.load_perf(new)
    except ValueError as exc:
        _fail(str(exc))
    text = perf_report.compare_markdown(
        harness.compare(a, b),
        only_significant=only_significant,
        differing=harness.parameter_differences(a, b),
    )
    typer.echo(text, nl=False)
