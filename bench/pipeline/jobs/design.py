"""``laserbench design``: a sensor scene from datasheet figures and the user's part.

From the triangulation parameters a user reads off a datasheet (triangulation angle, standoff,
field of view, measuring range, lens, pixel, sensor size) this computes the camera and laser
poses, the Scheimpflug tilt and focus, and an exposure; it writes the same scene twice,
``scene.xml`` and ``scene.py``, with the meshes beside them (``belt.ply``, ``part.ply``, in mm),
and ``design.json`` with the figures, each computed with the float64 camera model
(:mod:`bench.model.camera_model`) the renderer and the truth share.

Geometry (world frame of every bench scene: x along the line, y the scan direction, z up, belt top
z = 0, mm). The measuring range is [0, range] above the belt, its middle M = (0, 0, range/2). The
laser is a vertical sheet in the plane y = 0 whose virtual origin is ``standoff`` above M, with
its waist at M. The camera sits in the y-z plane at ``angle`` from the laser, ``standoff`` from M,
its optical axis through M (M images to the centre of the sensor). Without ``--focal``, the focal
length gives the field of view at M: magnification m = W·p / fov, f = standoff·m / (1 + m) (thin
lens). The Scheimpflug tilt puts the whole sheet in focus (``scheimpflug_setup``).

The exposure: the scene asks for ``auto_exposure`` (:mod:`bench.model.exposure`), which the
renderer resolves from the rendered line; ``design.json`` also gives the closed-form estimate of
that value for a matte part (albedo 0.5) at M facing the laser, so the design needs no render.
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path

import numpy as np

from bench import fileio
from bench.errors import UserInputError
from bench.model import sensor
from bench.model.camera_model import CameraModel, look_at, scheimpflug_setup

#: Bench electronics of designed scenes (the bench scenes' sensor).
ELECTRONICS = {"quantum_efficiency": 0.6, "full_well_e": 10000.0, "read_noise_e": 5.0, "bits": 8}
#: Laser power (W), wavelength (nm), f-number, speckle contrast, ambient radiance (W/(mm² sr)).
LASER_POWER_W = 0.01
WAVELENGTH_NM = 660.0
F_NUMBER = 4.0
SPECKLE_CONTRAST = 0.1
AMBIENT_RADIANCE = 6.0e-7
#: Albedo of the belt and of the part (matte).
BELT_ALBEDO = 0.5
PART_ALBEDO = 0.5
#: The sheet's 1/e² half-thickness at its waist, in object-side pixels (a line ~2 px wide).
WAIST_PX = 2.0
#: The fan covers the field of view at the belt with this margin.
FAN_MARGIN = 1.3


class DesignError(UserInputError):
    """Datasheet figures that admit no design (one line)."""


@dataclasses.dataclass(frozen=True)
class Datasheet:
    """What the user states (mm, deg, µm, px); None = derived (see the module docstring)."""

    part: Path
    units: str = "mm"
    angle_deg: float = 30.0
    standoff_mm: float = 300.0
    fov_mm: float | None = None
    range_mm: float | None = None
    focal_mm: float | None = None
    pixel_um: float = 6.0
    width_px: int = 640
    height_px: int = 480


def _check(sheet: Datasheet) -> None:
    checks = (
        ("--angle", sheet.angle_deg, 1.0, 80.0),
        ("--standoff", sheet.standoff_mm, 1.0, 1e5),
        ("--pixel", sheet.pixel_um, 0.1, 100.0),
        ("--width", sheet.width_px, 8, 20000),
        ("--height", sheet.height_px, 8, 20000),
    )
    for name, value, lo, hi in checks:
        if not (math.isfinite(float(value)) and lo <= value <= hi):
            raise DesignError(f"{name} must be in [{lo:g}, {hi:g}], got {value}")
    for name, value in (("--fov", sheet.fov_mm), ("--range", sheet.range_mm), ("--focal", sheet.focal_mm)):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise DesignError(f"{name} must be a positive number of mm, got {value}")
    if sheet.focal_mm is not None and sheet.focal_mm >= sheet.standoff_mm:
        raise DesignError(
            f"--focal {sheet.focal_mm} mm must be shorter than --standoff {sheet.standoff_mm} mm"
        )


def design(sheet: Datasheet, out_dir: Path) -> dict:
    """Compute the design, write ``scene.xml``, ``scene.py``, ``design.json`` and the meshes.

    Returns the ``design.json`` document.
    """
    from bench.render import geometry, user_mesh

    t0 = time.perf_counter()
    _check(sheet)
    part = user_mesh.load_part(sheet.part, units=sheet.units)
    part_height = float(part.bounds[1, 2])
    footprint = float(max(part.extents[0], part.extents[1]))
    range_mm = sheet.range_mm if sheet.range_mm is not None else max(2.0 * part_height, 5.0)
    pitch = sheet.pixel_um * 1e-3
    sensor_width = sheet.width_px * pitch
    standoff = float(sheet.standoff_mm)
    if sheet.focal_mm is None:
        fov = sheet.fov_mm if sheet.fov_mm is not None else max(2.0 * footprint, 20.0)
        m = sensor_width / fov
        focal = standoff * m / (1.0 + m)
    else:
        focal = float(sheet.focal_mm)
        m = focal / (standoff - focal)
        fov = sensor_width / m
    a = math.radians(sheet.angle_deg)
    middle = np.array([0.0, 0.0, range_mm / 2])
    eye = middle + standoff * np.array([0.0, -math.sin(a), math.cos(a)])
    camera_to_world = look_at(eye, middle, (0.0, 0.0, 1.0))
    laser_origin = middle + np.array([0.0, 0.0, standoff])
    # Laser frame: emits along local +z (world down), sheet normal local y (world +y).
    laser_to_world = np.eye(4)
    laser_to_world[:3, 0], laser_to_world[:3, 1], laser_to_world[:3, 2] = (-1, 0, 0), (0, 1, 0), (0, 0, -1)
    laser_to_world[:3, 3] = laser_origin
    try:
        focus, tilt = scheimpflug_setup(camera_to_world, focal, laser_origin, (0.0, 1.0, 0.0))
    except ValueError as exc:
        raise DesignError(f"no Scheimpflug focus for this geometry: {exc}") from None
    if abs(tilt) >= 45:
        raise DesignError(
            f"the Scheimpflug tilt would be {tilt:.1f} deg (the sensor allows ±45): raise --angle"
        )
    camera = CameraModel(
        camera_to_world, focal, F_NUMBER, focus, tilt, sheet.pixel_um, sheet.width_px, sheet.height_px
    )
    figures = _figures(camera, range_mm, a, m, fov)
    near, far = figures["rows_of_range"]
    if not (-0.5 <= min(near, far) and max(near, far) <= sheet.height_px - 0.5):
        raise DesignError(
            f"the {range_mm:g} mm range spans rows {near:.1f}..{far:.1f}, outside the sensor's "
            f"{sheet.height_px} rows: lower --range or --angle, or widen --fov"
        )
    waist = WAIST_PX * pitch / m
    fan = math.degrees(2 * math.atan(FAN_MARGIN * fov / 2 / (standoff + range_mm / 2)))
    exposure_us = _exposure_estimate(camera, standoff, waist, fan, a, m)
    speckle_mm = WAVELENGTH_NM * 1e-6 / (2 * math.pi * (focal / (2 * F_NUMBER) / standoff) * math.sin(a))
    dof = 2 * F_NUMBER * pitch * (1 + m) / (m * m)
    doc = {
        "inputs": {**{k: str(v) if isinstance(v, Path) else v for k, v in dataclasses.asdict(sheet).items()}},
        "range_mm": [0.0, range_mm],
        "fov_mm": fov,
        "focal_length_mm": focal,
        "f_number": F_NUMBER,
        "magnification": m,
        "tilt_deg": tilt,
        "focus_distance_mm": focus,
        **figures,
        "exposure_time_us": exposure_us,
        "exposure": "auto (the scene asks for auto_exposure; exposure_time_us is its closed-form estimate "
        "for a matte part at mid-range; meta.json of a render records the value used)",
        "depth_of_field": {
            "dof_mm": dof,
            "sheet_depth_mm": 2 * waist * math.sin(a),
            "range_depth_mm": range_mm * math.cos(a),
            "sheet_in_focus": bool(dof >= 2 * waist * math.sin(a)),
            "range_in_focus_without_tilt": bool(dof >= range_mm * math.cos(a)),
            "note": "axial depth of field at the f-number with a 1-pixel circle of confusion; the "
            "Scheimpflug tilt focuses the whole sheet, so only the sheet's own thickness must fit",
        },
        "speckle_depth_uncertainty_mm": speckle_mm,
        "speckle_note": "Dorsch, Häusler, Herrmann 1994: dz = C lambda / (2 pi sin u sin theta), C = 1 "
        "(fully developed speckle), sin u = f / (2 N standoff)",
        "laser": {
            "power_w": LASER_POWER_W,
            "fan_angle_deg": fan,
            "waist_mm": waist,
            "waist_distance_mm": standoff,
        },
        "part": {"file": str(sheet.part), "units": sheet.units, "height_mm": part_height},
        "camera_to_world": camera_to_world.tolist(),
        "laser_to_world": laser_to_world.tolist(),
    }
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    user_mesh.write_ply(geometry.belt(), out_dir / "belt.ply")
    user_mesh.write_ply(part, out_dir / "part.ply")
    fileio.write_text(out_dir / "scene.xml", _scene_xml(doc, sheet))
    fileio.write_text(out_dir / "scene.py", _scene_py(doc, sheet))
    doc["design_s"] = time.perf_counter() - t0
    fileio.write_json(out_dir / "design.json", doc)
    return doc


def _figures(camera: CameraModel, range_mm: float, a: float, m: float, fov: float) -> dict:
    """Rows of the range ends, sensitivity and x resolution at mid-range, from the camera model."""
    mid = range_mm / 2
    _, (row_near, row_far) = camera.project(np.array([[0.0, 0.0, range_mm], [0.0, 0.0, 0.0]]))
    _, (r_hi, r_lo) = camera.project(np.array([[0.0, 0.0, mid + 0.5], [0.0, 0.0, mid - 0.5]]))
    (c_lo, c_hi), _ = camera.project(np.array([[-0.5, 0.0, mid], [0.5, 0.0, mid]]))
    return {
        "rows_of_range": [float(row_near), float(row_far)],
        "sensitivity_px_per_mm": float(abs(r_lo - r_hi)),
        "mm_per_px_x": float(1.0 / abs(c_hi - c_lo)),
    }


def _exposure_estimate(camera: CameraModel, standoff: float, waist: float, fan_deg: float, a, m) -> float:
    """Exposure (µs) putting a matte part's line at mid-range at the auto target (closed form).

    Peak irradiance of the sheet at its waist (``laser_sheet``): P/(Θ ρ) · sqrt(2/π)/w; Lambertian
    radiance ρ_a E / π; a pixel averages the line's Gaussian (σ = w/2 on the surface, seen at the
    camera's angle) over one row.
    """
    from math import erf, pi, sqrt

    from bench.model import exposure

    irradiance = LASER_POWER_W / (math.radians(fan_deg) * standoff) * sqrt(2 / pi) / waist
    radiance = PART_ALBEDO * irradiance / pi + AMBIENT_RADIANCE
    sigma_rows = (waist / 2) * m * math.cos(a) / (camera.pixel_pitch_um * 1e-3)
    pixel_average = sigma_rows * sqrt(2 * pi) * erf(1 / (2 * sqrt(2) * sigma_rows))
    settings = sensor.SensorSettings(
        exposure_time_us=1.0,
        quantum_efficiency=ELECTRONICS["quantum_efficiency"],
        pixel_pitch_um=camera.pixel_pitch_um,
        f_number=F_NUMBER,
        wavelength_nm=WAVELENGTH_NM,
        full_well_e=ELECTRONICS["full_well_e"],
        read_noise_e=ELECTRONICS["read_noise_e"],
        bits=int(ELECTRONICS["bits"]),
    )
    target_e = exposure.TARGET_FRACTION * sensor.full_scale(settings) / sensor.gain_counts_per_e(settings)
    target_e /= 1.0 + exposure.SPECKLE_SIGMAS * SPECKLE_CONTRAST
    return float(target_e / (radiance * pixel_average * sensor.electrons_per_radiance(settings)))


def _matrix(m) -> str:
    return " ".join(repr(float(v)) for v in np.asarray(m).ravel())


def _scene_xml(doc: dict, sheet: Datasheet) -> str:
    laser = doc["laser"]
    e = ELECTRONICS
    return f"""<?xml version="1.0" encoding="utf-8"?>
<!--
  Designed by `laserbench design` from {sheet.part.name} ({sheet.units}): triangulation angle
  {sheet.angle_deg:g} deg, standoff {sheet.standoff_mm:g} mm, field of view {doc["fov_mm"]:.4g} mm, range
  {doc["range_mm"][1]:.4g} mm. The same scene as scene.py; figures in design.json. Units: mm.
-->
<scene version="3.0.0">
    <default name="spp" value="16"/>
    <default name="seed" value="0"/>

    <integrator type="laser_split">
        <integer name="max_depth" value="1"/>
    </integrator>

    <sensor type="scheimpflug">
        <transform name="to_world">
            <matrix value="{_matrix(doc["camera_to_world"])}"/>
        </transform>
        <float name="focal_length" value="{doc["focal_length_mm"]!r}"/>
        <float name="f_number" value="{F_NUMBER!r}"/>
        <float name="focus_distance" value="{doc["focus_distance_mm"]!r}"/>
        <float name="tilt" value="{doc["tilt_deg"]!r}"/>
        <float name="pixel_pitch" value="{sheet.pixel_um!r}"/>
        <boolean name="auto_exposure" value="true"/>
        <float name="exposure_time_us" value="{doc["exposure_time_us"]!r}"/>
        <float name="quantum_efficiency" value="{e["quantum_efficiency"]!r}"/>
        <float name="full_well_e" value="{e["full_well_e"]!r}"/>
        <float name="read_noise_e" value="{e["read_noise_e"]!r}"/>
        <integer name="bits" value="{e["bits"]}"/>
        <float name="speckle_contrast" value="{SPECKLE_CONTRAST!r}"/>
        <film type="hdrfilm">
            <integer name="width" value="{sheet.width_px}"/>
            <integer name="height" value="{sheet.height_px}"/>
            <string name="pixel_format" value="luminance"/>
            <rfilter type="box"/>
        </film>
        <sampler type="multijitter">
            <integer name="sample_count" value="$spp"/>
            <integer name="seed" value="$seed"/>
        </sampler>
    </sensor>

    <emitter type="laser_sheet">
        <transform name="to_world">
            <matrix value="{_matrix(doc["laser_to_world"])}"/>
        </transform>
        <float name="power" value="{laser["power_w"]!r}"/>
        <float name="fan_angle" value="{laser["fan_angle_deg"]!r}"/>
        <float name="waist" value="{laser["waist_mm"]!r}"/>
        <float name="waist_distance" value="{laser["waist_distance_mm"]!r}"/>
        <float name="wavelength" value="{WAVELENGTH_NM!r}"/>
    </emitter>

    <emitter type="constant">
        <spectrum name="radiance" value="{AMBIENT_RADIANCE!r}"/>
    </emitter>

    <shape type="ply" id="belt">
        <string name="filename" value="belt.ply"/>
        <boolean name="face_normals" value="true"/>
        <bsdf type="diffuse">
            <spectrum name="reflectance" value="{BELT_ALBEDO!r}"/>
        </bsdf>
    </shape>

    <shape type="ply" id="part">
        <string name="filename" value="part.ply"/>
        <boolean name="face_normals" value="true"/>
        <bsdf type="diffuse">
            <spectrum name="reflectance" value="{PART_ALBEDO!r}"/>
        </bsdf>
    </shape>
</scene>
"""


def _scene_py(doc: dict, sheet: Datasheet) -> str:
    laser = doc["laser"]
    fov, rng = doc["fov_mm"], doc["range_mm"][1]
    return f'''"""Designed by `laserbench design` from {sheet.part.name} ({sheet.units}): triangulation angle
{sheet.angle_deg:g} deg, standoff {sheet.standoff_mm:g} mm, field of view {fov:.4g} mm, range {rng:.4g} mm.

The same scene as scene.xml (figures in design.json); meshes beside it in mm. Contract of Python
scenes: ``DEFAULTS`` and ``scene(**params) -> dict`` for ``mitsuba.load_dict``.
"""

from pathlib import Path

import numpy as np
import trimesh

from bench.render import scene_parts

HERE = Path(__file__).resolve().parent
DEFAULTS = {{"spp": 16, "seed": 0}}

CAMERA_TO_WORLD = np.array({doc["camera_to_world"]!r})
LASER_TO_WORLD = np.array({doc["laser_to_world"]!r})


def _diffuse(albedo):
    return {{"type": "diffuse", "reflectance": {{"type": "spectrum", "value": albedo}}}}


def scene(**params):
    p = {{**DEFAULTS, **params}}
    sensor = scene_parts.scheimpflug_sensor(
        CAMERA_TO_WORLD,
        focal_length={doc["focal_length_mm"]!r},
        focus_distance={doc["focus_distance_mm"]!r},
        tilt={doc["tilt_deg"]!r},
        pixel_pitch={sheet.pixel_um!r},
        width={sheet.width_px},
        height={sheet.height_px},
        params={{
            "f_number": {F_NUMBER!r},
            "exposure_time_us": {doc["exposure_time_us"]!r},
            "speckle_contrast": {SPECKLE_CONTRAST!r},
            "spp": p["spp"],
            "seed": p["seed"],
        }},
    )
    sensor["auto_exposure"] = True
    return {{
        "type": "scene",
        "integrator": {{"type": "laser_split", "max_depth": 1}},
        "sensor": sensor,
        "laser": scene_parts.laser_sheet(
            LASER_TO_WORLD,
            power={laser["power_w"]!r},
            fan_angle={laser["fan_angle_deg"]!r},
            waist={laser["waist_mm"]!r},
            waist_distance={laser["waist_distance_mm"]!r},
        ),
        "ambient": scene_parts.constant_ambient({AMBIENT_RADIANCE!r}),
        "belt": scene_parts.mitsuba_mesh("belt", trimesh.load(HERE / "belt.ply"), _diffuse({BELT_ALBEDO!r})),
        "part": scene_parts.mitsuba_mesh("part", trimesh.load(HERE / "part.ply"), _diffuse({PART_ALBEDO!r})),
    }}
'''
