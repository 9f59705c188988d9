"""``laserbench design DIR --part MESH``: a sensor scene from datasheet figures and a part."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from bench.cli.options import output_dir

app = typer.Typer()


@app.command()
def design(
    out: Annotated[Path, typer.Argument(metavar="DIR", help="Folder for scene.xml, scene.py, design.json.")],
    part: Annotated[Path, typer.Option(help="The part's mesh file (any format trimesh reads).")],
    units: Annotated[str, typer.Option(help="Length unit of the mesh file: mm, cm, m or inch.")] = "mm",
    angle: Annotated[float, typer.Option(help="Triangulation angle between laser and camera, deg.")] = 30.0,
    standoff: Annotated[float, typer.Option(help="Camera and laser distance to mid-range, mm.")] = 300.0,
    fov: Annotated[
        float | None, typer.Option(help="Field of view along the line, mm (default 2x the part).")
    ] = None,
    range_: Annotated[
        float | None,
        typer.Option("--range", help="Measuring range above the belt, mm (default 2x the part)."),
    ] = None,
    focal: Annotated[float | None, typer.Option(help="Focal length, mm (default: from --fov).")] = None,
    pixel: Annotated[float, typer.Option(help="Pixel pitch, um.")] = 6.0,
    width: Annotated[int, typer.Option(help="Sensor width, px.")] = 640,
    height: Annotated[int, typer.Option(help="Sensor height, px.")] = 480,
):
    """Design a sensor scene from datasheet figures and a part: scene.xml, scene.py, design.json."""
    import warnings

    from bench.pipeline.jobs.design import Datasheet
    from bench.pipeline.jobs.design import design as make_design

    sheet = Datasheet(part, units, angle, standoff, fov, range_, focal, pixel, width, height)
    out = output_dir(out)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        doc = make_design(sheet, out)  # a bad figure or mesh is a DesignError: the user's input
    for w in caught:
        typer.echo(f"laserbench: warning: {w.message}", err=True)
    near, far = doc["rows_of_range"]
    typer.echo(
        f"design: tilt {doc['tilt_deg']:.3f} deg, focus {doc['focus_distance_mm']:.2f} mm, "
        f"f {doc['focal_length_mm']:.2f} mm, {doc['sensitivity_px_per_mm']:.3f} px/mm at mid-range, "
        f"{doc['mm_per_px_x']:.4f} mm/px along the line, range on rows {near:.1f} (near) .. {far:.1f} (far), "
        f"exposure auto (estimate {doc['exposure_time_us']:.0f} us), depth of field "
        f"{doc['depth_of_field']['dof_mm']:.2f} mm, speckle depth uncertainty "
        f"{doc['speckle_depth_uncertainty_mm'] * 1e3:.1f} um -> {out}",
        err=True,
    )
