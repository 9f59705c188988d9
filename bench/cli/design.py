"""``laserbench design DIR --part MESH --units U``: a sensor scene from datasheet figures and a part."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from bench.cli.options import output_dir
from bench.errors import UserInputError

app = typer.Typer()


@app.command()
def design(
    out: Annotated[
        # str, not Path: Path("") is "." and would write into the current folder.
        str,
        typer.Argument(metavar="DIR", help="Folder for NAME.xml/.py, target.xml, design.json."),
    ],
    part: Annotated[Path, typer.Option(help="The part's mesh file (any format trimesh reads).")],
    units: Annotated[
        str | None, typer.Option(help="Length unit of the mesh file: mm, cm, m or inch (required).")
    ] = None,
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
    name: Annotated[
        str | None, typer.Option(help="Name of the scene and its results folder (default: the part's stem).")
    ] = None,
    exposure: Annotated[str, typer.Option(help="Exposure: 'auto' or microseconds.")] = "auto",
    laser_power: Annotated[float, typer.Option(help="Laser power, W.")] = 0.01,
    waist: Annotated[
        float | None, typer.Option(help="Sheet 1/e^2 half-thickness at the waist, mm (default ~2 px).")
    ] = None,
    speckle_contrast: Annotated[float, typer.Option(help="Speckle contrast, 0..1.")] = 0.1,
    f_number: Annotated[float, typer.Option(help="Lens f-number.")] = 4.0,
    tilt: Annotated[
        float | None, typer.Option(help="Sensor tilt, deg (default: the Scheimpflug tilt).")
    ] = None,
    ambient_radiance: Annotated[float, typer.Option(help="Ambient radiance, W/(mm^2 sr).")] = 6.0e-7,
    bits: Annotated[int, typer.Option(help="ADC bits.")] = 8,
    quantum_efficiency: Annotated[float, typer.Option(help="Quantum efficiency, 0..1.")] = 0.6,
    full_well: Annotated[float, typer.Option(help="Full well, electrons.")] = 10000.0,
    read_noise: Annotated[float, typer.Option(help="Read noise, electrons.")] = 5.0,
    gain: Annotated[
        float, typer.Option(help="Gain, counts per electron (0: full scale at full well).")
    ] = 0.0,
    part_albedo: Annotated[float, typer.Option(help="Part albedo (matte lobe).")] = 0.5,
    part_roughness: Annotated[float, typer.Option(help="Part glossy lobe GGX alpha.")] = 0.15,
    part_specular: Annotated[float, typer.Option(help="Part glossy lobe weight, 0..1.")] = 0.0,
    belt_albedo: Annotated[float, typer.Option(help="Belt albedo (matte lobe).")] = 0.5,
    belt_roughness: Annotated[float, typer.Option(help="Belt glossy lobe GGX alpha.")] = 0.15,
    belt_specular: Annotated[float, typer.Option(help="Belt glossy lobe weight, 0..1.")] = 0.0,
):
    """Design a sensor scene from datasheet figures and a part; every figure becomes a scene parameter."""
    import warnings

    from bench.pipeline.jobs.design import Datasheet
    from bench.pipeline.jobs.design import design as make_design

    if not out:
        raise UserInputError("design needs a folder for its files, got ''")
    if units is None:
        # A broken part is named first (the user fixes the file, then states its units); a
        # readable one without units is refused: 5 mm and 5 inch are both plausible parts.
        from bench.render import user_mesh

        user_mesh.load_part(part, units="mm")
        raise UserInputError("--units is required: the length unit of the part file (mm, cm, m or inch)")
    sheet = Datasheet(
        part,
        units,
        angle,
        standoff,
        fov,
        range_,
        focal,
        pixel,
        width,
        height,
        name=name,
        exposure=exposure,
        laser_power_w=laser_power,
        waist_mm=waist,
        speckle_contrast=speckle_contrast,
        f_number=f_number,
        tilt_deg=tilt,
        ambient_radiance=ambient_radiance,
        bits=bits,
        quantum_efficiency=quantum_efficiency,
        full_well_e=full_well,
        read_noise_e=read_noise,
        gain_counts_per_e=gain,
        part_albedo=part_albedo,
        part_roughness=part_roughness,
        part_specular=part_specular,
        belt_albedo=belt_albedo,
        belt_roughness=belt_roughness,
        belt_specular=belt_specular,
    )
    out = output_dir(out)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        doc = make_design(sheet, out)  # a bad figure or mesh is a DesignError: the user's input
    for w in caught:
        typer.echo(f"laserbench: warning: {w.message}", err=True)
    near, far = doc["rows_of_range"]
    exposure_text = (
        f"exposure auto (estimate {doc['exposure_time_us']:.0f} us)"
        if doc["parameters"]["exposure_time_us"] == "auto"
        else f"exposure {doc['parameters']['exposure_time_us']:g} us"
    )
    typer.echo(
        f"design {doc['name']}: tilt {doc['tilt_deg']:.3f} deg, focus {doc['focus_distance_mm']:.2f} mm, "
        f"f {doc['focal_length_mm']:.2f} mm, {doc['sensitivity_px_per_mm']:.3f} px/mm at mid-range, "
        f"{doc['mm_per_px_x']:.4f} mm/px along the line, range on rows {near:.1f} (near) .. {far:.1f} (far), "
        f"{exposure_text}, depth of field {doc['depth_of_field']['dof_mm']:.2f} mm, speckle depth "
        f"uncertainty {doc['speckle_depth_uncertainty_mm'] * 1e3:.1f} um at contrast "
        f"{doc['speckle_contrast']:g} -> {out} ({doc['files']['scene']}, target {doc['files']['target']})",
        err=True,
    )
