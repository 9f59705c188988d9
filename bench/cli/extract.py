"""``laserbench extract IMAGE...``: the extractors on camera images (no rendering). Profiles,
detection and agreement tables, scores with ``--truth``, a range image with ``--calibration``,
and a report."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from bench.cli.options import (
    DEFAULT_MEMORY_MB,
    DEFAULT_TIMEOUT_S,
    MemoryOption,
    TimeoutOption,
    extractor_names,
    output_dir,
    positive_float,
    runner_options,
)
from bench.errors import UserInputError

app = typer.Typer()


@app.command()
def extract(
    images: Annotated[
        list[str],
        typer.Argument(
            metavar="IMAGE...",
            help="Image files (PNG, TIFF, EXR, NPY), folders or glob patterns; several frames are a scan.",
        ),
    ],
    extractors: Annotated[
        str | None, typer.Option(help="Comma-separated extractors or specs (default: all installed).")
    ] = None,
    calibration: Annotated[
        Path | None,
        typer.Option(
            help="calibration.json of the bench, a 3x3 homography or a polynomial (see docs/extract.md)."
        ),
    ] = None,
    truth: Annotated[
        Path | None, typer.Option(help="truth.csv (col,row,height_mm,state,saturated): scores as `run`.")
    ] = None,
    roi: Annotated[str | None, typer.Option(help="Search rows R0:R1 (half-open, image rows).")] = None,
    step: Annotated[
        float, typer.Option(click_type=positive_float(), help="Scan step between frames, mm (range image y).")
    ] = 1.0,
    out: Annotated[Path, typer.Option(help="Output folder.")] = Path("out/extract"),
    channel: Annotated[str | None, typer.Option(help="EXR channel (default: the first).")] = None,
    bits: Annotated[
        int | None,
        typer.Option(
            min=1,
            max=32,
            help="Significant bits per pixel (e.g. 12 for 12-bit data in 16-bit files): full scale.",
        ),
    ] = None,
    exclude: Annotated[str | None, typer.Option(help="Comma-separated extractors to leave out.")] = None,
    timeout: TimeoutOption = DEFAULT_TIMEOUT_S,
    memory_limit: MemoryOption = DEFAULT_MEMORY_MB,
    report: Annotated[bool, typer.Option(help="Write OUT/report.html and OUT/report.md.")] = True,
):
    """Run the extractors on camera images: profiles.csv, detection and agreement, scores with
    --truth, a range image for a scan with --calibration, and a report."""
    from bench.cli.main import fail
    from bench.cli.progress import ProgressDisplay
    from bench.cli.tables import print_detection, print_reasons, print_summary
    from bench.model.truthtable import TruthTable
    from bench.model.user_calibration import load_calibration
    from bench.pipeline.jobs import extract as ex

    names = extractor_names(extractors, exclude)
    options = runner_options(timeout, memory_limit)
    cal = load_calibration(calibration) if calibration is not None else None
    frames = ex.load_images(ex.collect_paths(images), channel=channel, bits=bits)
    table = None
    if truth is not None:
        try:  # rows are checked against the shortest image: each row must lie in every frame
            table = TruthTable.read(truth, image_height=min(f.frame.shape[0] for f in frames))
        except (OSError, ValueError) as exc:  # name the option: several files are given
            raise UserInputError(f"--truth {truth}: {exc}") from None
    if cal is not None:  # a per-column calibration must fit every image's width
        from bench.model.user_calibration import check_width

        for h, w in sorted({f.frame.shape for f in frames}):
            check_width(cal, w, h, where=f"--calibration {calibration}")
    region = ex.parse_roi(roi)
    out = output_dir(out)
    with ProgressDisplay() as progress:
        result = ex.run_extract(
            frames,
            names,
            calibration=cal,
            truth=table,
            roi=region,
            step_mm=step,
            runner_options=options,
            progress=progress.message,
        )
    inputs = {
        "images": [str(p) for p in images],
        "frames": len(frames),
        "calibration": str(calibration) if calibration else None,
        "truth": str(truth) if truth else None,
        "roi": roi,
        "step_mm": step,
        "bits": bits,
    }
    ex.write_extract(result, out, calibration=cal, inputs=inputs, step_mm=step)
    print_detection(result)
    if result.scores is not None:
        print_summary({"extract": result.scores})
    print_reasons(result.outcomes)
    for note in result.notes:
        typer.echo(f"note: {note}", err=True)
    if report:
        from bench.reporting.extract_report import write_extract_report

        paths = write_extract_report(out, result, truth=table, inputs=inputs)
        typer.echo(f"report: {paths[0]}", err=True)
    typer.echo(f"extract: {len(frames)} frame(s), {len(names)} extractor(s) -> {out}", err=True)
    if all(o["status"] != "ok" for by in result.outcomes.values() for o in by.values()):
        fail("no extractor produced a result", code=1)
