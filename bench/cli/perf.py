"""``laserbench perf`` command group: the performance harness and ``perf compare``.

Imported at start-up, so only typer is imported here; the harness (:mod:`bench.harness.perf`,
numpy, Mitsuba) is imported inside the commands.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from bench.cli.main import fail
from bench.cli.progress import interactive

app = typer.Typer(
    name="perf",
    help="Performance harness: run time against error, cost growth and the physical limit.",
)


def _say(message: str) -> None:
    """Progress as lines on stderr (a log of the sections), only on a terminal outside CI."""
    if interactive():
        typer.echo(f"perf: {message}", err=True)


@app.callback(invoke_without_command=True)
def perf(
    ctx: typer.Context,
    quick: Annotated[
        bool, typer.Option("--quick", help="Fewer repeats, seeds and frames (under 2 minutes).")
    ] = False,
    out: Annotated[Path, typer.Option(help="Output folder for perf.json, perf.md and the plots.")] = Path(
        "results/perf"
    ),
    frames: Annotated[
        int | None, typer.Option(min=3, help="Scan frames (default: 20 quick, 200 full).")
    ] = None,
    extractors: Annotated[
        str | None, typer.Option(help="Comma-separated extractors (default: every built-in).")
    ] = None,
) -> None:
    """Measure extractor throughput, time against error, rendering, scanning and the CRLB."""
    if ctx.invoked_subcommand is not None:
        return
    from bench.cli.options import output_dir

    output_dir(out)
    names = None
    if extractors is not None:
        from extractors import registry

        try:
            names = registry.resolve_list(extractors)
        except ValueError as exc:
            fail(f"--extractors: {exc}")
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
        fail(str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__)
    typer.echo(perf_report.summary_line(doc, out))


@app.command("extractors")
def extractors_speed(
    names: Annotated[str | None, typer.Option(help="Comma-separated extractors (default: all).")] = None,
    repeats: Annotated[int, typer.Option(help="Timed calls per extractor.")] = 50,
    width: Annotated[int, typer.Option(min=16, max=16384, help="Frame width (px).")] = 640,
    height: Annotated[int, typer.Option(min=16, max=16384, help="Frame height (px).")] = 480,
    bits: Annotated[
        int, typer.Option(min=8, max=16, help="Bit depth (uint8 at 8, uint16 above; saturation 2^B - 1).")
    ] = 8,
    json_out: Annotated[
        Path | None, typer.Option("--json", help='Also write {name: {"ms", "x_floor"}} to this file.')
    ] = None,
):
    """Time every extractor on the synthetic line frame against one memory pass."""
    from bench.harness import extractor_speed, perf_extractors
    from extractors import registry

    chosen = registry.resolve_list(names) if names else list(registry.available())
    try:
        if (width, height, bits) == (640, 480, 8) and json_out is None:
            rows = extractor_speed.measure(chosen, repeats=repeats)
        else:
            frame, level = perf_extractors.sized_speed_frame(width, height, bits)
            rows = perf_extractors.measure_floor_ratios(chosen, frame, level, repeats)
    except ValueError as exc:
        fail(str(exc))
    typer.echo(f"frame {width} x {height}, {bits} bits")
    typer.echo(extractor_speed.format_table(rows))
    if json_out is not None:
        import json

        try:
            json_out.parent.mkdir(parents=True, exist_ok=True)
            json_out.write_text(json.dumps(perf_extractors.floor_ratio_json(rows), indent=1) + "\n")
        except OSError as exc:
            fail(f"--json: cannot write {json_out}: {exc.strerror or exc}")


@app.command("compare")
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
        fail(str(exc))
    text = perf_report.compare_markdown(
        harness.compare(a, b),
        only_significant=only_significant,
        differing=harness.parameter_differences(a, b),
    )
    typer.echo(text, nl=False)
