"""``laserbench render SCENE``: one frame and its ground truth, through the render cache."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from bench.cli.options import CacheOption, SetOption, SppOption, output_dir

app = typer.Typer()


@app.command()
def render(
    scene: Annotated[str, typer.Argument(help="Scene file (.xml/.py) or a name under scenes/.")],
    out: Annotated[Path, typer.Option(help="Output folder.")] = Path("out/render"),
    seed: Annotated[int | None, typer.Option(min=0, help="Seed (Monte Carlo and sensor noise).")] = None,
    spp: SppOption = None,
    variant: Annotated[
        str | None, typer.Option(help="Mitsuba variant (default: env LASERBENCH_VARIANT, GPU, llvm_ad_mono).")
    ] = None,
    cache: CacheOption = None,
    set_: SetOption = None,
):
    """Render one frame: frame.png, radiance.exr, truth.csv, calibration.json, meta.json."""
    from bench.cli.progress import ProgressDisplay
    from bench.pipeline.frames import cached_frames, render_cache
    from bench.pipeline.frames.frame import write_frame
    from bench.render import scene as scenes

    source = scenes.resolve(scene)
    overrides = scenes.parse_overrides(source, set_)
    out = output_dir(out)
    with ProgressDisplay() as progress:
        progress.message(f"loading {source.name}")
        frame, _, _ = cached_frames.scene_frame(
            source,
            root=render_cache.cache_dir(cache),
            spp=spp,
            seed=seed,
            variant=variant,
            progress=progress.message,
            params=overrides,
        )
        progress.message("writing")
        write_frame(frame, out)
    typer.echo(f"{source.name}: wrote {out} ({timing_note(frame.meta)})", err=True)


def timing_note(meta: dict) -> str:
    """What this call cost, truthfully: a cache hit rendered nothing (its timings are the first
    render's), and a timing the frame does not carry (an analytic scene's truth) is left out."""
    if meta.get("cache") == "hit":
        return "from the render cache"
    t = meta.get("timings_s") or {}
    parts = []
    if isinstance(t.get("render"), (int, float)):
        parts.append(f"render {t['render']:.2f} s")
    if isinstance(t.get("truth"), (int, float)):
        parts.append(f"truth {t['truth'] * 1e3:.0f} ms")
    return ", ".join(parts) or "rendered"
