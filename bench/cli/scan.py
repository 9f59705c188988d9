"""``laserbench scan SCENE``: a scan under motion (the belt moves the parts between frames). Range
image, truth range image, point cloud and scores; a summary line and the warnings that matter."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from bench.cli.options import CacheOption, SetOption, SppOption, VariantOption, output_dir
from bench.errors import UserInputError

app = typer.Typer()


@app.command()
def scan(
    scene_: Annotated[str, typer.Argument(metavar="SCENE", help="Scene file or name.")],
    frames: Annotated[int, typer.Option(help="Number of frames (profiles).")] = 200,
    step: Annotated[
        float | None, typer.Option(help="Belt travel between frames, mm (default: the scene's).")
    ] = None,
    extractor: Annotated[str, typer.Option(help="Extractor for the profiles.")] = "gaussian",
    threshold: Annotated[
        float | None,
        typer.Option(help="Peak strength threshold, counts above background (default: the extractor's)."),
    ] = None,
    start: Annotated[
        float | None, typer.Option(help="Objects' y shift at frame 0, mm (default: centred).")
    ] = None,
    out: Annotated[Path, typer.Option(help="Output folder.")] = Path("out/scan"),
    calibration: Annotated[
        Path | None,
        typer.Option(
            help="Measure with this calibration.json (from `laserbench calibrate`), not the true map."
        ),
    ] = None,
    x_spacing: Annotated[
        float | None,
        typer.Option(help="Rectified grid's x spacing, mm (default: the finest mm/px over the range)."),
    ] = None,
    grid_rule: Annotated[
        str, typer.Option(help="How a rectified cell takes its points: nearest, mean or highest.")
    ] = "nearest",
    spp: SppOption = None,
    variant: VariantOption = None,
    cache: CacheOption = None,
    set_: SetOption = None,
):
    """Scan under motion: range image (PNG16 + JSON, EXR), truth range image, point cloud, scores."""
    from bench.render import mitsuba_env

    mitsuba_env.start_probe()  # the backend probe's child runs while the scan's modules import
    from bench.cli.progress import ProgressDisplay
    from bench.pipeline.frames import render_cache
    from bench.pipeline.jobs.scan import check_scan_args, run_scan, write_scan
    from bench.render import scene as scenes
    from extractors import registry

    # The pipeline's own checks (also NaN and inf), before any work.
    check_scan_args(
        frames=frames,
        step_mm=step,
        start_mm=start,
        threshold=threshold,
        x_spacing_mm=x_spacing,
        rule=grid_rule,
    )
    names = registry.resolve_list(extractor)
    if len(names) != 1:
        raise UserInputError(
            f"--extractor: a scan takes one extractor, got {len(names)} "
            f"({', '.join(names)}); run one scan each"
        )
    (name,) = names
    fitted = None
    if calibration is not None:
        from bench.model.user_calibration import load_calibration

        fitted = load_calibration(calibration)
    source = scenes.resolve(scene_)
    if source.kind == "analytic":
        raise UserInputError(f"{source.name} is an analytic single-frame scene; scans need a Mitsuba scene")
    overrides = scenes.parse_overrides(source, set_)
    out = output_dir(out)
    with ProgressDisplay("scan") as progress:
        result = run_scan(
            source,
            frames=frames,
            step_mm=step,
            extractor=name,
            threshold=threshold,
            start_mm=start,
            variant=variant,
            spp=spp,
            cache_root=render_cache.cache_dir(cache),
            progress=progress.count,
            params=overrides,
            calibration=fitted,
            x_spacing_mm=x_spacing,
            rule=grid_rule,
        )
    write_scan(
        result,
        out,
        source=source,
        extractor=name,
        step_mm=step or result.range_image.resolution_y,
        calibration=str(calibration) if calibration is not None else None,
        overrides=overrides,
    )
    _print_outcome(result, source, name, frames, out)


def _print_outcome(result, source, name: str, frames: int, out: Path) -> None:
    """The summary line on stderr, then the warnings: frames without a profile, light left out."""
    s = result.scores
    typer.echo(
        f"{source.name}: {frames} frames in {result.timings['total_s']:.1f} s "
        f"({result.timings['cache_hits']} cached); mean |err| {_mm(s['mean_abs_mm'], 3)}, "
        f"false holes {s['false_holes']}, filled holes {s['filled_holes']} "
        f"(outside {s['edge_pixels']} edge px)"
        + "".join(
            f"; {obj} top {_mm(o['top_mm'], 2)} (true {o['truth_top_mm']:.2f})"
            for obj, o in s["objects"].items()
        )
        + f" -> {out}",
        err=True,
    )
    failed = s.get("extractor_failures", {})
    if failed.get("by_status"):
        counts = ", ".join(f"{n} {status}" for status, n in sorted(failed["by_status"].items()))
        typer.echo(
            f"laserbench: warning: {name} gave no profile on {counts} of {frames} frames "
            f"({failed['first_message']}); those rows of the range image are invalid",
            err=True,
        )
    probe = s.get("interreflection")
    if probe and probe["declared_depth"] == 1 and not probe["negligible"]:
        typer.echo(
            f"warning: {source.name} renders direct light only (max_depth 1); a depth-{probe['compared'][1]} "
            f"probe finds interreflected laser light of up to {probe['max_counts']:.0f} counts in "
            f"{probe['pixels_over']} px, which this scan leaves out; to include it, "
            + max_depth_advice(source, probe["compared"][1]),
            err=True,
        )
    elif probe and probe["depth"] < probe["declared_depth"]:
        typer.echo(
            f"note: {source.name}'s bounces beyond the first add < 0.5 counts anywhere: scanned with "
            "direct light only, in the laser band",
            err=True,
        )


def max_depth_advice(source, depth: int) -> str:
    """What to change so a scan renders ``depth`` bounces: --set when the scene declares
    max_depth, else the integrator line of its file."""
    from bench.render import scene as scenes

    if "max_depth" in scenes.scene_defaults(source):
        return f"rerun with --set max_depth={depth}"
    return f"set the laser_split integrator's max_depth to {depth} in {source.path}"


def _mm(value: float, digits: int) -> str:
    """A height for the summary line; NaN (nothing measured) says so instead of printing nan."""
    return f"{value:.{digits}f} mm" if value == value else "none (no valid point)"
