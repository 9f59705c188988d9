"""``laserbench run [SCENE]...``: the main job. Render each scene (through the render cache), run
every extractor, score, write the tables, print the summary, draw the report."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from bench.cli.options import (
    DEFAULT_MEMORY_MB,
    DEFAULT_TIMEOUT_S,
    CacheOption,
    MemoryOption,
    SetOption,
    TimeoutOption,
    VariantOption,
    extractor_names,
    output_dir,
    positive_float,
    runner_options,
)

app = typer.Typer()


@app.command()
def run(
    scenes_: Annotated[
        list[str] | None, typer.Argument(metavar="[SCENE]...", help="Scenes (default: the suite).")
    ] = None,
    out: Annotated[Path, typer.Option(help="Results folder.")] = Path("results"),
    extractors: Annotated[
        str | None, typer.Option(help="Comma-separated extractor names (default: all).")
    ] = None,
    variant: VariantOption = None,
    cache: CacheOption = None,
    report: Annotated[bool, typer.Option(help="Write OUT/report.html and OUT/report.md at the end.")] = True,
    gross_px: Annotated[
        float,
        typer.Option(
            click_type=positive_float(finite=True),
            help="Gross-error threshold: |err| above it counts in gross_errors, px.",
        ),
    ] = 1.0,
    seed: Annotated[
        int | None, typer.Option(min=0, help="Render seed of every scene (default: the scene's).")
    ] = None,
    set_: SetOption = None,
    exclude: Annotated[
        str | None, typer.Option(help="Comma-separated extractors to leave out of the list.")
    ] = None,
    timeout: TimeoutOption = DEFAULT_TIMEOUT_S,
    memory_limit: MemoryOption = DEFAULT_MEMORY_MB,
    calibration: Annotated[
        Path | None,
        typer.Option(
            help="Measure heights, x_mm and mm scores with this calibration.json (from `laserbench "
            "calibrate`, a 3x3 homography or a polynomial) instead of each scene's true map."
        ),
    ] = None,
):
    """The main job: render each scene, run every extractor, score, write tables, print a summary.

    Extractors: names or specs, ``cog[half_width=3]`` (parameters; its own row) or
    ``path/to/file.py:function`` (an ad-hoc plain function, run isolated).
    """
    from bench.cli.main import fail
    from bench.cli.progress import ProgressDisplay
    from bench.cli.tables import print_reasons, print_summary
    from bench.pipeline.frames import render_cache
    from bench.pipeline.jobs.suite import DEFAULT_SUITE, run_suite
    from bench.render import scene as scenes
    from extractors import accelerator_notice

    if accelerator_notice():
        typer.echo(f"laserbench: note: {accelerator_notice()}", err=True)
    sources = [scenes.resolve(s) for s in (scenes_ or DEFAULT_SUITE)]
    overrides = {s.name: scenes.parse_overrides(s, set_) for s in sources}
    names = extractor_names(extractors, exclude)
    fitted = None
    if calibration is not None:  # a bad file fails in one line before anything renders
        from bench.model.user_calibration import load_calibration

        fitted = load_calibration(calibration)
    options = runner_options(timeout, memory_limit)
    out = output_dir(out)
    get_frame = frame_getter(variant, cache, seed=seed, overrides=overrides)
    outcomes: dict = {}
    with ProgressDisplay() as progress:
        results = run_suite(
            sources,
            names,
            out,
            get_frame=get_frame,
            progress=progress.message,
            cache_root=render_cache.cache_dir(cache),
            gross_px=gross_px,
            runner_options=options,
            outcomes_by_scene=outcomes,
            calibration=fitted,
            calibration_file=str(calibration) if calibration is not None else None,
        )
    print_summary(results, gross_px)
    print_reasons(outcomes)
    for scene_name, rows in results.items():
        if rows and all(not r.get("n") for r in rows):
            typer.echo(
                f"laserbench: warning: {scene_name}: no laser line in view (the ground truth has no "
                "valid crossing), so every score is empty",
                err=True,
            )
    if all(r["status"] != "ok" for rows in results.values() for r in rows):
        fail("no extractor produced a result", code=1)
    if report:
        _write_report_if_changed(out)


def frame_getter(variant, cache_dir, *, seed=None, overrides=None):
    """``source -> (frame, content key)`` through the render cache (no Mitsuba import on a hit).

    ``overrides``: ``{scene name: parse_overrides(...)}`` (``--set``); ``seed``: ``--seed``.
    """
    from bench.pipeline.frames import cached_frames
    from bench.pipeline.frames import render_cache as cache

    root = cache.cache_dir(cache_dir)

    def get(source):
        params = (overrides or {}).get(source.name) or None
        frame, key, _ = cached_frames.scene_frame(
            source, root=root, variant=variant, seed=seed, params=params
        )
        return frame, key

    return get


def _write_report_if_changed(out: Path) -> None:
    """Draw OUT/report.{html,md} unless its inputs are exactly those of the existing report."""
    from bench.reporting.freshness import write_report_if_changed

    try:
        state, path = write_report_if_changed(out)
    except Exception as exc:
        # Imported only here: the report module pulls in matplotlib, which a warm run whose
        # report is unchanged never needs.
        from bench.reporting.report import ReportError

        if not isinstance(exc, ReportError):
            raise
        typer.echo(f"laserbench: warning: no report: {exc}", err=True)  # the tables stand alone
        return
    typer.echo(f"report: {path}" + (" (inputs unchanged)" if state == "unchanged" else ""), err=True)
