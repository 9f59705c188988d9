"""``laserbench calibrate SCENE``: fit the image <-> laser-plane mapping from a step target."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from bench.cli.options import output_dir

app = typer.Typer()


@app.command()
def calibrate(
    scene_: Annotated[
        str,
        typer.Argument(
            metavar="SCENE", help="A step target scene (calibration_steps, or a design's DIR/target.xml)."
        ),
    ],
    out: Annotated[Path, typer.Option(help="Output folder.")] = Path("out/calibrate"),
):
    """Fit the image <-> laser-plane mapping from a step target; report the back-projection error."""
    from bench.pipeline.jobs.calibrate import calibrate_scene
    from bench.render import scene as scenes

    source = scenes.resolve(scene_)
    out = output_dir(out)
    # A scene without a target or a line not found is a CalibrationError: the user's input.
    result = calibrate_scene(source, out)
    typer.echo(
        f"calibrate {source.name}: {result['n_pairs']} columns on {len(result['per_tread'])} treads "
        f"({result['n_outliers']} outliers), rms {result['rms_height_mm']:.4f} mm "
        f"(max {result['max_height_mm']:.4f}), fitted vs camera model "
        f"{result['model_diff_calibrated_mm']:.4f} mm"
        f" over the calibrated rows -> {out / 'calibration.json'}",
        err=True,
    )
