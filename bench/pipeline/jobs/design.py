"""``laserbench design``: a sensor scene from datasheet figures and the user's part.

From the triangulation parameters a user reads off a datasheet (triangulation angle, standoff,
field of view, measuring range, lens, pixel, sensor size) this computes the camera and laser
poses, the Scheimpflug tilt and focus, and an exposure; it writes the scene as ``NAME.xml`` and
``NAME.py`` (NAME: ``--name``, default the part file's stem), the same sensor over a calibration
target as ``NAME_target.xml`` / ``NAME_target.py``, the meshes beside them (``belt.ply``,
``part.ply``, ``target_step*.ply``, in mm), and ``design.json`` with the figures, each computed
with the float64 camera model (:mod:`bench.model.camera_model`) the renderer and the truth share.
``scene.xml``, ``scene.py``, ``target.xml`` and ``target.py`` are relative links to the named
files: a scene's results folder is named after its file's stem, and ``bench.render.scene.resolve``
follows links, so ``laserbench run DIR/scene.xml`` writes ``results/NAME/``.

A designed scene is a scene like any other: every sensor, laser and material figure is a declared
parameter (:func:`declared_parameters`; XML ``<default>`` and Python ``DEFAULTS``), so ``--set``,
``sweep`` and ``experiment`` vary it. ``exposure_time_us`` is ``auto`` (the sensor chooses it from
the rendered line, :mod:`bench.model.exposure`) or microseconds.

Geometry (world frame of every bench scene: x along the line, y the scan direction, z up, belt top
z = 0, mm). The measuring range is [0, range] above the belt, its middle M = (0, 0, range/2). The
laser is a vertical sheet in the plane y = 0 whose virtual origin is ``standoff`` above M, with
its waist at M. The camera sits in the y-z plane at ``angle`` from the laser, ``standoff`` from M,
its optical axis through M (M images to the centre of the sensor). Without ``--focal``, the focal
length gives the field of view at M: magnification m = W·p / fov, f = standoff·m / (1 + m) (thin
lens). The Scheimpflug tilt puts the whole sheet in focus (``scheimpflug_setup``). The part is
centred on x = y = 0 standing on the belt; ``design.json``'s ``part_to_world`` (4x4, mm) maps the
part file's coordinates to that pose, and the scene keeps the part there.

``design.json`` also gives the closed-form estimate of the auto exposure for a matte part at M
facing the laser, so the design needs no render. Paths in it are relative to its folder.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import math
import os
import re
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from bench import fileio
from bench.errors import UserInputError
from bench.model import sensor
from bench.model.camera_model import CameraModel, look_at, scheimpflug_setup
from bench.pipeline.jobs import design_files

#: Wavelength of the designed laser (nm).
WAVELENGTH_NM = 660.0
#: The sheet's 1/e² half-thickness at its waist, in object-side pixels (a line ~2 px wide).
WAIST_PX = 2.0
#: The fan covers the field of view at the belt with this margin.
FAN_MARGIN = 1.3
#: Circle of confusion of the depth-of-field figures and warning (px).
CIRCLE_OF_CONFUSION_PX = 1.0
#: Calibration target: treads (belt in the middle, blocks rising outward on both sides), the
#: highest tread at this fraction of the range, the treads over this fraction of the visible width.
TARGET_TREADS = 7
TARGET_TOP_FRACTION = 0.95
TARGET_WIDTH_FRACTION = 0.9
#: Columns this many px (of x resolution) from a tread's end are not used to calibrate.
TARGET_MARGIN_PX = 5.0
#: Names the design folder's links take (they cannot be ``--name``).
LINK_STEMS = ("scene", "target")


class DesignError(UserInputError):
    """Datasheet figures that admit no design (one line)."""


class DesignWarning(UserWarning):
    """The part does not fit the designed sensor (too wide, too tall, out of focus)."""


@dataclasses.dataclass(frozen=True)
class Datasheet:
    """What the user states (mm, deg, µm, px, W); None = derived (see the module docstring).

    ``units`` is the part file's length unit (required: never guessed). The sensor, laser and
    material figures become the designed scene's declared defaults (:func:`declared_parameters`).
    """

    part: Path
    units: str
    angle_deg: float = 30.0
    standoff_mm: float = 300.0
    fov_mm: float | None = None
    range_mm: float | None = None
    focal_mm: float | None = None
    pixel_um: float = 6.0
    width_px: int = 640
    height_px: int = 480
    name: str | None = None
    exposure: str | float = "auto"
    laser_power_w: float = 0.01
    waist_mm: float | None = None
    speckle_contrast: float = 0.1
    f_number: float = 4.0
    tilt_deg: float | None = None
    ambient_radiance: float = 6.0e-7
    bits: int = 8
    quantum_efficiency: float = 0.6
    full_well_e: float = 10000.0
    read_noise_e: float = 5.0
    gain_counts_per_e: float = 0.0
    part_albedo: float = 0.5
    part_roughness: float = 0.15
    part_specular: float = 0.0
    belt_albedo: float = 0.5
    belt_roughness: float = 0.15
    belt_specular: float = 0.0


def scene_name(sheet: Datasheet) -> str:
    """The design's name (``--name``, else the part file's stem); DesignError if unusable."""
    name = sheet.name if sheet.name is not None else Path(sheet.part).stem
    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]*", name) or name.endswith("."):
        raise DesignError(
            f"--name {name!r}: a design's name must be letters, digits, '_', '-' or '.' (it names files)"
        )
    if name in LINK_STEMS[1:]:
        raise DesignError(f"--name {name!r} is taken by the design folder's link {name}.xml; pick another")
    if name.isidentifier() and (name in sys.stdlib_module_names or importlib.util.find_spec(name)):
        # The scene's folder is on sys.path while NAME.py loads: NAME.py would shadow that module.
        raise DesignError(
            f"--name {name!r} is the name of a Python module (NAME.py would hide it); pick another"
        )
    return name


def exposure_value(value) -> str | float:
    """``auto`` or a positive number of µs (DesignError otherwise)."""
    if isinstance(value, str) and value.strip().lower() == "auto":
        return "auto"
    try:
        number = float(value)
    except (TypeError, ValueError):
        number = math.nan
    if not (math.isfinite(number) and number > 0):
        raise DesignError(f"--exposure must be 'auto' or a positive number of us, got {value!r}")
    return number


def _check(sheet: Datasheet) -> None:
    from bench.render import param_check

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
    for name, value in (
        ("--fov", sheet.fov_mm),
        ("--range", sheet.range_mm),
        ("--focal", sheet.focal_mm),
        ("--waist", sheet.waist_mm),
    ):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise DesignError(f"{name} must be a positive number of mm, got {value}")
    if sheet.focal_mm is not None and sheet.focal_mm >= sheet.standoff_mm:
        raise DesignError(
            f"--focal {sheet.focal_mm} mm must be shorter than --standoff {sheet.standoff_mm} mm"
        )
    figures = {
        name: getattr(sheet, field)
        for name, field in _PARAMETER_FIELDS.items()
        if getattr(sheet, field) is not None and name != "exposure_time_us"
    }
    try:
        param_check.check_ranges("design", figures)
    except ValueError as exc:
        raise DesignError(str(exc)) from None


#: Declared scene parameter -> Datasheet field (the order of the scene's defaults).
_PARAMETER_FIELDS = {
    "exposure_time_us": "exposure",
    "laser_power": "laser_power_w",
    "waist": "waist_mm",
    "speckle_contrast": "speckle_contrast",
    "f_number": "f_number",
    "tilt": "tilt_deg",
    "ambient_radiance": "ambient_radiance",
    "bits": "bits",
    "quantum_efficiency": "quantum_efficiency",
    "full_well_e": "full_well_e",
    "read_noise_e": "read_noise_e",
    "gain_counts_per_e": "gain_counts_per_e",
    "part_albedo": "part_albedo",
    "part_roughness": "part_roughness",
    "part_specular": "part_specular",
    "belt_albedo": "belt_albedo",
    "belt_roughness": "belt_roughness",
    "belt_specular": "belt_specular",
}


def declared_parameters(sheet: Datasheet, *, tilt_deg: float, waist_mm: float) -> dict:
    """The designed scene's declared parameters with their defaults (spp, seed, then every
    sensor, laser and material figure; ``tilt`` and ``waist`` as designed unless stated)."""
    out = {"spp": 16, "seed": 0}
    for name, field in _PARAMETER_FIELDS.items():
        out[name] = getattr(sheet, field)
    out["exposure_time_us"] = exposure_value(sheet.exposure)
    out["tilt"] = float(tilt_deg)
    out["waist"] = float(waist_mm)
    out["bits"] = int(sheet.bits)
    return out


def design(sheet: Datasheet, out_dir: Path) -> dict:
    """Compute the design and write the scene, its calibration target, the meshes and design.json.

    Warns (:class:`DesignWarning`, one line naming both numbers) when the part is wider than the
    field of view, taller than the measuring range or outside the depth of field.

    Returns the ``design.json`` document.
    """
    from bench.render import geometry, user_mesh

    t0 = time.perf_counter()
    _check(sheet)
    name = scene_name(sheet)
    exposure_value(sheet.exposure)
    part = user_mesh.load_part(sheet.part, units=sheet.units)
    part_to_world = _part_to_world(sheet, part)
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
        focus, scheimpflug_tilt = scheimpflug_setup(camera_to_world, focal, laser_origin, (0.0, 1.0, 0.0))
    except ValueError as exc:
        raise DesignError(f"no Scheimpflug focus for this geometry: {exc}") from None
    tilt = scheimpflug_tilt if sheet.tilt_deg is None else float(sheet.tilt_deg)
    if abs(tilt) >= 45:
        raise DesignError(
            f"the Scheimpflug tilt would be {tilt:.1f} deg (the sensor allows ±45): raise --angle"
        )
    camera = CameraModel(
        camera_to_world, focal, sheet.f_number, focus, tilt, sheet.pixel_um, sheet.width_px, sheet.height_px
    )
    figures = _figures(camera, range_mm, m, fov)
    near, far = figures["rows_of_range"]
    if not (-0.5 <= min(near, far) and max(near, far) <= sheet.height_px - 0.5):
        raise DesignError(
            f"the {range_mm:g} mm range spans rows {near:.1f}..{far:.1f}, outside the sensor's "
            f"{sheet.height_px} rows: lower --range or --angle, or widen --fov"
        )
    waist = sheet.waist_mm if sheet.waist_mm is not None else WAIST_PX * pitch / m
    params = declared_parameters(sheet, tilt_deg=tilt, waist_mm=waist)
    fan = math.degrees(2 * math.atan(FAN_MARGIN * fov / 2 / (standoff + range_mm / 2)))
    exposure_us = _exposure_estimate(camera, params, standoff, waist, fan, a, m)
    # Dorsch et al.: the speckle limit scales with the speckle contrast C of the scene.
    sin_u = focal / (2 * sheet.f_number) / standoff
    speckle_mm = sheet.speckle_contrast * WAVELENGTH_NM * 1e-6 / (2 * math.pi * sin_u * math.sin(a))
    dof = 2 * sheet.f_number * CIRCLE_OF_CONFUSION_PX * pitch * (1 + m) / (m * m)
    in_focus = _in_focus_heights(camera, range_mm)
    _warn_fit(part, fov, range_mm, in_focus, camera)
    treads = target_treads(camera, range_mm)
    out_dir = Path(out_dir)
    doc = {
        "name": name,
        "inputs": _inputs(sheet, out_dir),
        "parameters": params,
        "range_mm": [0.0, range_mm],
        "fov_mm": fov,
        "focal_length_mm": focal,
        "f_number": sheet.f_number,
        "magnification": m,
        "tilt_deg": tilt,
        "scheimpflug_tilt_deg": scheimpflug_tilt,
        "focus_distance_mm": focus,
        **figures,
        "exposure_time_us": exposure_us,
        "exposure": (
            "auto (the scene's exposure_time_us is 'auto'; exposure_time_us here is its closed-form "
            "estimate for a matte part at mid-range; meta.json of a render records the value used)"
            if params["exposure_time_us"] == "auto"
            else f"fixed {params['exposure_time_us']:g} us (exposure_time_us here: the auto estimate)"
        ),
        "depth_of_field": {
            "dof_mm": dof,
            "in_focus_heights_mm": list(in_focus),
            "sheet_depth_mm": 2 * waist * math.sin(a),
            "range_depth_mm": range_mm * math.cos(a),
            "sheet_in_focus": bool(dof >= 2 * waist * math.sin(a)),
            "range_in_focus_without_tilt": bool(dof >= range_mm * math.cos(a)),
            "note": "axial depth of field at the f-number with a 1-pixel circle of confusion; "
            "in_focus_heights_mm: heights on the laser sheet (x = 0) whose blur stays within 1 px "
            "at the sensor's tilt (the Scheimpflug tilt focuses the whole sheet)",
        },
        "speckle_contrast": sheet.speckle_contrast,
        "speckle_depth_uncertainty_mm": speckle_mm,
        "speckle_note": "Dorsch, Häusler, Herrmann 1994: dz = C lambda / (2 pi sin u sin theta) at the "
        "scene's speckle contrast C, sin u = f / (2 N standoff)",
        "laser": {
            "power_w": sheet.laser_power_w,
            "fan_angle_deg": fan,
            "waist_mm": waist,
            "waist_distance_mm": standoff,
            "wavelength_nm": WAVELENGTH_NM,
        },
        "part": {"file": _relative(sheet.part, out_dir), "units": sheet.units, "height_mm": part_height},
        "part_to_world": part_to_world.tolist(),
        "part_to_world_note": "part file coordinates (its units) -> world mm, as the scene places "
        "the part before any scan motion",
        "camera_to_world": camera_to_world.tolist(),
        "laser_to_world": laser_to_world.tolist(),
        "files": {
            "scene": f"{name}.xml",
            "scene_python": f"{name}.py",
            "target": f"{name}_target.xml",
            "target_python": f"{name}_target.py",
            "links": {
                f"{s}{ext}": f"{name}{'' if s == 'scene' else '_target'}{ext}"
                for s in LINK_STEMS
                for ext in (".xml", ".py")
            },
        },
        "calibration_target": {
            "treads": [list(map(float, t)) for t in treads],
            "margin_mm": TARGET_MARGIN_PX * figures["mm_per_px_x"],
            "note": "(x_left, x_right, height) mm: the belt in the middle and blocks rising outward "
            "(no laser shadow or occlusion on a tread); `laserbench calibrate DIR/target.xml`",
        },
    }
    out_dir.mkdir(parents=True, exist_ok=True)
    user_mesh.write_ply(geometry.belt(), out_dir / "belt.ply")
    user_mesh.write_ply(part, out_dir / "part.ply")
    blocks = design_files.write_target_meshes(treads, out_dir)
    design_files.write_scene(out_dir, name, doc, sheet, ["part"])
    design_files.write_scene(out_dir, f"{name}_target", doc, sheet, blocks, treads=doc["calibration_target"])
    for stem in LINK_STEMS:
        target = name if stem == "scene" else f"{name}_target"
        for ext in (".xml", ".py"):
            _link(out_dir / f"{stem}{ext}", f"{target}{ext}")
    doc["design_s"] = time.perf_counter() - t0
    fileio.write_json(out_dir / "design.json", doc)
    return doc


def _relative(path, folder: Path) -> str:
    """``path`` relative to ``folder`` (both made absolute first): design.json holds no absolute path."""
    return Path(os.path.relpath(Path(path).resolve(), Path(folder).resolve())).as_posix()


def _inputs(sheet: Datasheet, out_dir: Path) -> dict:
    out = {k: v for k, v in dataclasses.asdict(sheet).items()}
    out["part"] = _relative(sheet.part, out_dir)
    return out


def _link(link: Path, target_name: str) -> None:
    """``link`` -> ``target_name`` (a relative link in the same folder), a copy where links fail."""
    if link.name == target_name:
        return
    if link.is_symlink() or link.exists():
        link.unlink()
    try:
        os.symlink(target_name, link)
    except OSError:  # no links on this file system: a copy (its results folder is then its stem)
        link.write_bytes((link.parent / target_name).read_bytes())


def _part_to_world(sheet: Datasheet, part) -> np.ndarray:
    """(4, 4) float64: the part file's coordinates -> world mm (unit scale, then the translation
    ``load_part`` applied to centre the part on x = y = 0 on the belt)."""
    from bench.render import user_mesh

    scale = user_mesh.units_scale(sheet.units, f"{sheet.part}")
    raw = user_mesh.read_mesh(sheet.part)
    out = np.diag([scale, scale, scale, 1.0])
    out[:3, 3] = part.bounds[0] - scale * np.asarray(raw.bounds[0], dtype=np.float64)
    return out


def _figures(camera: CameraModel, range_mm: float, m: float, fov: float) -> dict:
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


def blur_px(camera: CameraModel, points) -> np.ndarray:
    """(...,) defocus blur diameter (px) of world points (..., 3) through the thin lens.

    Along a point's chief ray the sensor sits at scale t = s_i / (q_z - q_y tan β) of the
    camera-local point q, its sharp image at t' = f / (q_z - f); the aperture's cone of diameter
    D = f / N is |t - t'| / t' of D wide at the sensor (paraxial, obliquity ignored).
    """
    pts = np.asarray(points, dtype=np.float64)
    inv = np.linalg.inv(camera.to_world)
    q = pts @ inv[:3, :3].T + inv[:3, 3]
    f = camera.focal_length
    t = camera.image_distance / (q[..., 2] - q[..., 1] * math.tan(math.radians(camera.tilt_deg)))
    t_sharp = f / (q[..., 2] - f)
    return 2 * camera.aperture_radius * np.abs(t - t_sharp) / t_sharp / camera.pitch_mm


def _in_focus_heights(camera: CameraModel, range_mm: float) -> tuple[float, float]:
    """(lowest, highest) height (mm) on the laser sheet at x = 0 whose blur stays within
    :data:`CIRCLE_OF_CONFUSION_PX`, searched over [-2, 3] x the range around the belt."""
    z = np.linspace(-2 * range_mm, 3 * range_mm, 2001)
    sharp = blur_px(camera, np.stack([np.zeros_like(z), np.zeros_like(z), z], -1)) <= CIRCLE_OF_CONFUSION_PX
    mid = np.argmin(np.abs(z - range_mm / 2))
    if not sharp[mid]:
        return (float("nan"), float("nan"))
    lo, hi = mid, mid
    while lo > 0 and sharp[lo - 1]:
        lo -= 1
    while hi < len(z) - 1 and sharp[hi + 1]:
        hi += 1
    return (float(z[lo]), float(z[hi]))


def _warn_fit(part, fov: float, range_mm: float, in_focus: tuple[float, float], camera) -> None:
    """One :class:`DesignWarning` for each way the part does not fit the sensor."""
    width = float(part.extents[0])
    height = float(part.bounds[1, 2])
    if width > fov:
        warnings.warn(
            f"the part is {width:.4g} mm wide along the line, wider than the {fov:.4g} mm field of "
            "view: raise --fov",
            DesignWarning,
            stacklevel=3,
        )
    if height > range_mm:
        warnings.warn(
            f"the part is {height:.4g} mm tall, taller than the {range_mm:.4g} mm measuring range: "
            "raise --range",
            DesignWarning,
            stacklevel=3,
        )
    lo, hi = in_focus
    z = np.linspace(0.0, height, 9)
    x = np.clip(np.array([part.bounds[0, 0], 0.0, part.bounds[1, 0]]), -fov / 2, fov / 2)
    xx, zz = np.meshgrid(x, z)
    worst = float(np.max(blur_px(camera, np.stack([xx, np.zeros_like(xx), zz], -1))))
    if worst > CIRCLE_OF_CONFUSION_PX:
        focus = f"{lo:.4g}..{hi:.4g} mm" if math.isfinite(lo) else "no height"
        warnings.warn(
            f"the part's heights 0..{height:.4g} mm are outside the depth of field (in focus on "
            f"the sheet: {focus}; the line blurs to {worst:.2f} px, more than "
            f"{CIRCLE_OF_CONFUSION_PX:g} px): raise --f-number or keep the Scheimpflug tilt",
            DesignWarning,
            stacklevel=3,
        )


def target_treads(camera: CameraModel, range_mm: float) -> np.ndarray:
    """(K, 3) float64 calibration-target treads (x_left, x_right, height) mm over the range.

    :data:`TARGET_TREADS` treads of equal width over :data:`TARGET_WIDTH_FRACTION` of the x the
    camera sees at every height of the range: the belt (height 0) in the middle, blocks whose
    heights rise outward on both sides, alternating sides, up to :data:`TARGET_TOP_FRACTION` of
    the range. Rising outward, no riser casts a laser shadow on a tread (the fan's rays travel
    outward from x = 0) nor hides one from the camera (it looks from x = 0 too). The outermost
    blocks reach twice as far, beyond the image, so no outer edge is in view.
    """
    heights = np.linspace(0.0, TARGET_TOP_FRACTION * range_mm, TARGET_TREADS)
    half = visible_half_width(camera, range_mm) * TARGET_WIDTH_FRACTION
    width = 2 * half / TARGET_TREADS
    treads = [(-width / 2, width / 2, 0.0)]
    per_side = (TARGET_TREADS - 1) // 2
    for i in range(per_side):
        inner, outer = width / 2 + i * width, width / 2 + (i + 1) * width
        if i == per_side - 1:
            outer = 2 * half
        treads.append((inner, outer, heights[1 + 2 * i]))  # +x side: heights 1, 3, 5
        treads.append((-outer, -inner, heights[2 + 2 * i]))  # -x side: heights 2, 4, 6
    return np.array(sorted(treads), dtype=np.float64)


def visible_half_width(camera: CameraModel, range_mm: float) -> float:
    """Largest X (mm) with the laser-sheet points (±X, 0, z) inside the image for every height z
    of [0, range_mm] (the sheet is the plane y = 0); searched up to twice the sensor's width
    seen at the standoff."""
    reach = 2 * camera.width * camera.pitch_mm / max(camera.magnification, 1e-9)
    x = np.linspace(0.0, reach, 4001)
    ok = np.ones_like(x, dtype=bool)
    for z in np.linspace(0.0, range_mm, 5):
        for sign in (-1.0, 1.0):
            cols, rows = camera.project(np.stack([sign * x, np.zeros_like(x), np.full_like(x, z)], -1))
            with np.errstate(invalid="ignore"):
                ok &= (cols >= -0.5) & (cols <= camera.width - 0.5)
                ok &= (rows >= -0.5) & (rows <= camera.height - 0.5)
    first_bad = int(np.argmin(ok)) if not ok.all() else len(x)
    if first_bad == 0:
        raise DesignError("the laser line at x = 0 is outside the image: no calibration target fits")
    return float(x[first_bad - 1])


def _exposure_estimate(
    camera: CameraModel, params: dict, standoff: float, waist: float, fan_deg: float, a, m
) -> float:
    """Exposure (µs) putting a matte part's line at mid-range at the auto target (closed form).

    Peak irradiance of the sheet at its waist (``laser_sheet``): P/(Θ ρ) · sqrt(2/π)/w; Lambertian
    radiance ρ_a E / π; a pixel averages the line's Gaussian (σ = w/2 on the surface, seen at the
    camera's angle) over one row.
    """
    from math import erf, pi, sqrt

    from bench.model import exposure

    irradiance = params["laser_power"] / (math.radians(fan_deg) * standoff) * sqrt(2 / pi) / waist
    radiance = params["part_albedo"] * irradiance / pi + params["ambient_radiance"]
    sigma_rows = (waist / 2) * m * math.cos(a) / (camera.pixel_pitch_um * 1e-3)
    pixel_average = sigma_rows * sqrt(2 * pi) * erf(1 / (2 * sqrt(2) * sigma_rows))
    settings = sensor.SensorSettings(
        exposure_time_us=1.0,
        quantum_efficiency=params["quantum_efficiency"],
        pixel_pitch_um=camera.pixel_pitch_um,
        f_number=params["f_number"],
        wavelength_nm=WAVELENGTH_NM,
        full_well_e=params["full_well_e"],
        read_noise_e=params["read_noise_e"],
        bits=int(params["bits"]),
        gain_counts_per_e=params["gain_counts_per_e"] or None,
    )
    target_e = exposure.TARGET_FRACTION * sensor.full_scale(settings) / sensor.gain_counts_per_e(settings)
    target_e /= 1.0 + exposure.SPECKLE_SIGMAS * params["speckle_contrast"]
    return float(target_e / (radiance * pixel_average * sensor.electrons_per_radiance(settings)))
