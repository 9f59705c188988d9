"""``laserbench experiment NAME ...``: one subcommand per experiment.

``segments``, ``repeatability`` and ``exposure`` run on one frame of a scene and write
``<name>.csv`` and ``<name>.md`` to ``OUT/<scene>/``; the re-exposure ones (repeatability,
exposure) are sweeps whose cells can run on a Dask cluster. ``chapter`` reruns the textbook
chapter's experiments with its own methods (``chapter.csv``, ``chapter.md``). ``tradeoff`` designs
a sensor per triangulation angle for a part and scans it with the truth alone (``tradeoff.csv``,
``tradeoff.md``, ``tradeoff.png``), one Dask cell per angle.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from typer.core import TyperGroup

from bench.cli.options import SetOption, VariantOption, output_dir
from bench.errors import UserInputError


class _Experiments(TyperGroup):
    """The group, with a one-line error that lists the experiments for an unknown name."""

    def resolve_command(self, ctx, args):
        if args and not args[0].startswith("-") and self.get_command(ctx, args[0]) is None:
            raise UserInputError(
                f"unknown experiment {args[0]!r}; known: {', '.join(self.list_commands(ctx))}"
            )
        return super().resolve_command(ctx, args)

    def list_commands(self, ctx):
        return list(self.commands)  # in the order they are defined, not sorted


app = typer.Typer(
    name="experiment",
    cls=_Experiments,
    no_args_is_help=True,
    help="Rerun an experiment (CSV + Markdown): per-segment table, repeatability, exposure sweep, "
    "the textbook chapter's experiments with its own methods (chapter.csv, chapter.md), or the "
    "triangulation-angle trade-off of a designed sensor (tradeoff.csv, tradeoff.png).",
)

#: The scene an experiment renders once. Optional for the parser so that a missing one gets the
#: bench's message ("experiment NAME needs a SCENE").
SceneArgument = Annotated[str | None, typer.Argument(metavar="SCENE", help="Scene file or name (required).")]
OutOption = Annotated[
    Path | None,
    typer.Option(help="Output folder (default results/experiments; tables go to OUT/<scene>/)."),
]
ExtractorsOption = Annotated[str | None, typer.Option(help="Comma-separated extractor names (default: all).")]
SeedOption = Annotated[int | None, typer.Option(min=0, help="Render seed.")]
WorkersOption = Annotated[
    int | None, typer.Option(min=1, help="Run the cells on a local Dask cluster of N workers.")
]
SchedulerOption = Annotated[str | None, typer.Option(help="Run the cells on this Dask scheduler.")]


@app.command()
def segments(
    scene_: SceneArgument = None,
    out: OutOption = None,
    extractors: ExtractorsOption = None,
    variant: VariantOption = None,
    seed: SeedOption = None,
    set_: SetOption = None,
):
    """Per-segment scores of every extractor and the heights at the objects' tops."""
    _on_scene("segments", scene_, out, extractors, variant, seed, set_)


@app.command()
def repeatability(
    scene_: SceneArgument = None,
    out: OutOption = None,
    extractors: ExtractorsOption = None,
    variant: VariantOption = None,
    seed: SeedOption = None,
    set_: SetOption = None,
    workers: WorkersOption = None,
    scheduler: SchedulerOption = None,
):
    """Spread of each extractor's rows over re-exposed noise seeds, fresh and frozen speckle."""
    _on_scene("repeatability", scene_, out, extractors, variant, seed, set_, workers, scheduler)


@app.command()
def exposure(
    scene_: SceneArgument = None,
    out: OutOption = None,
    extractors: ExtractorsOption = None,
    variant: VariantOption = None,
    seed: SeedOption = None,
    set_: SetOption = None,
    workers: WorkersOption = None,
    scheduler: SchedulerOption = None,
):
    """Errors of each extractor against exposure, from underexposed to saturated."""
    _on_scene("exposure", scene_, out, extractors, variant, seed, set_, workers, scheduler)


# A SCENE or --extractors is let through the parser only to be refused with the reason.
@app.command(context_settings={"allow_extra_args": True, "ignore_unknown_options": True})
def chapter(
    ctx: typer.Context,
    out: Annotated[
        Path | None, typer.Option(help="Output folder (default results/experiments/chapter).")
    ] = None,
):
    """The textbook chapter's experiments with its own methods: chapter.csv, chapter.md.

    It runs the chapter's methods (cog_window, gaussian) on the textbook frame and scan.
    """
    from bench.cli.progress import ProgressDisplay
    from bench.pipeline.experiments.chapter import run_chapter

    unknown = [a for a in ctx.args if a.startswith("-") and a.split("=")[0] != "--extractors"]
    if unknown:
        ctx.fail(f"No such option: {unknown[0]}")
    if ctx.args:
        raise UserInputError(
            "experiment chapter takes no SCENE or --extractors: it runs the chapter's methods "
            "(cog_window, gaussian) on the textbook frame and scan"
        )
    target = output_dir(out or Path("results/experiments/chapter"))
    with ProgressDisplay() as progress:
        rows = run_chapter(target, progress=progress.message)
    typer.echo(f"chapter: {len(rows)} rows -> {target / 'chapter.csv'}", err=True)


@app.command()
def tradeoff(
    part: Annotated[Path | None, typer.Option(help="The part's mesh file (required).")] = None,
    units: Annotated[str | None, typer.Option(help="The mesh's unit: mm, cm, m or inch (required).")] = None,
    angles: Annotated[str, typer.Option(help="Comma-separated triangulation angles, deg.")] = "15,25,35,45",
    standoff: Annotated[float | None, typer.Option(help="Distance to mid-range, mm.")] = None,
    fov: Annotated[float | None, typer.Option(help="Field of view along the line, mm.")] = None,
    range_: Annotated[float | None, typer.Option("--range", help="Measuring range, mm.")] = None,
    focal: Annotated[float | None, typer.Option(help="Focal length, mm (default: from --fov).")] = None,
    pixel: Annotated[float | None, typer.Option(help="Pixel pitch, um.")] = None,
    width: Annotated[int | None, typer.Option(help="Sensor width, px.")] = None,
    height: Annotated[int | None, typer.Option(help="Sensor height, px.")] = None,
    step: Annotated[float | None, typer.Option(help="Truth scan step, mm (default: 200 positions).")] = None,
    render: Annotated[
        str | None,
        typer.Option(help="Angles (comma-separated) that also get a rendered scan."),
    ] = None,
    render_frames: Annotated[int, typer.Option(min=2, help="Frames of each rendered scan.")] = 40,
    extractor: Annotated[str, typer.Option(help="Extractor of the rendered scans.")] = "cog",
    spp: Annotated[int, typer.Option(min=1, help="Samples per pixel of the rendered scans.")] = 4,
    out: Annotated[
        Path | None, typer.Option(help="Output folder (default results/experiments/tradeoff).")
    ] = None,
    workers: WorkersOption = None,
    scheduler: SchedulerOption = None,
):
    """Coverage and predicted height uncertainty against the triangulation angle, for a part."""
    from bench.cli.progress import ProgressDisplay
    from bench.pipeline.experiments.tradeoff import parse_angles, run_tradeoff

    if part is None or units is None:
        raise UserInputError(
            f"experiment tradeoff needs {'--part FILE' if part is None else '--units mm|cm|m|inch'}"
            + (" (the mesh's length unit is never guessed)" if part is not None else "")
        )
    if workers is not None and scheduler is not None:
        raise UserInputError("--workers sizes the local cluster; it cannot be combined with --scheduler")
    chosen = parse_angles(angles)
    rendered = parse_angles(render) if render else []
    if rendered:
        from extractors import registry

        registry.resolve_list(extractor)  # an unknown extractor fails before anything runs
    sheet = {"part": part, "units": units, "standoff_mm": standoff, "fov_mm": fov, "range_mm": range_}
    sheet.update(focal_mm=focal, pixel_um=pixel, width_px=width, height_px=height)
    target = output_dir(out or Path("results/experiments/tradeoff"))
    options = {"step_mm": step, "render_angles": rendered, "render_frames": render_frames}
    options.update(extractor=extractor, spp=spp)
    with ProgressDisplay() as progress:
        progress.message(f"tradeoff: {len(chosen)} angle(s)")
        if workers is None and scheduler is None:
            result = run_tradeoff(sheet, chosen, target, **options)
        else:
            from bench.pipeline.sweep.engine import dask_client

            with dask_client(scheduler, workers) as client:
                result = run_tradeoff(sheet, chosen, target, client=client, **options)
    for line in result["warnings"]:
        typer.echo(f"laserbench: warning: {line}", err=True)
    for angle, why in result["failed"].items():
        typer.echo(f"laserbench: warning: no design at {angle:g} deg: {why}", err=True)
    typer.echo(
        f"tradeoff: {len(result['rows'])} angle(s) in {result['seconds']:.0f} s -> {target / 'tradeoff.csv'}",
        err=True,
    )


def _on_scene(name, scene_, out, extractors, variant, seed, set_, workers=None, scheduler=None) -> None:
    """Render SCENE once, run experiment ``name`` on the frame, write OUT/<scene>/."""
    from bench.cli.progress import ProgressDisplay
    from bench.pipeline.frames.frame import produce_frame
    from bench.render import scene as scenes
    from extractors import registry

    if scene_ is None:
        raise UserInputError(f"experiment {name} needs a SCENE")
    source = scenes.resolve(scene_)
    overrides = scenes.parse_overrides(source, set_)
    names = registry.resolve_list(extractors) if extractors else list(registry.available())
    target = output_dir((out or Path("results/experiments")) / source.name)
    with ProgressDisplay() as progress:
        progress.message(f"{source.name}: frame")
        frame = produce_frame(source, seed=seed, variant=variant, params=overrides)
        progress.message(f"{name}: running")
        rows = _on_engine(name, frame, names, target, workers, scheduler)
    typer.echo(f"{name} on {source.name}: {len(rows)} rows -> {target}", err=True)


def _on_engine(name, frame, names, target, workers, scheduler):
    """The re-exposure experiments are sweeps: their cells run here or on a Dask cluster."""
    from bench.pipeline.experiments.catalog import run_experiment

    if workers is None and scheduler is None:
        return run_experiment(name, frame, names, target)
    from bench.pipeline.sweep.engine import dask_client

    with dask_client(scheduler, workers) as client:  # a SweepError (no scheduler) is the user's
        return run_experiment(name, frame, names, target, client=client)
