"""Electrode foil edges with burrs: a mirror-like metal at µm resolution, glinting into saturation.

Four strips of battery-electrode foil (2.0 mm wide, 100 µm thick, 0.4 mm apart, long axis along
the scan direction y) lie on a matte belt; the right cut edge of each carries a rounded burr ridge
(circular-arc section, 200 µm wide) of known height ``BURR_HEIGHTS_UM`` = 20, 40, 60, 80 µm
above the foil top. The foil is mirror-like: ``gloss_weight`` (0.9) of a GGX copper lobe
(alpha ``gloss_alpha`` = 0.03) over a weak diffuse base (albedo 0.5).

High magnification: f = 50 mm at 180 mm (m ≈ 0.38), 6 µm pixels, 640×480, so 15.6 µm/px and a
10 mm field of view; the Scheimpflug tilt puts the laser sheet in focus. The laser (waist
30 µm at 150 mm, 1 mW, 660 nm) comes from +y at 30° and is turned 20° toward -x within its
sheet; the camera looks from -y at 30°. The two are near the specular configuration in y-z, and
the 20° turn tilts the half-vector ~10° toward -x: the flat foil is off-specular (its line comes
from the diffuse base), while every burr's left flank passes through a 10° slope and glints far
into saturation there.

``specular_weight`` scales the copper lobe (1 = as made; < 1 mimics a polarizer suppressing the
specular component, cross-polarised viewing); ``laser_power`` lowers the glint with the line.

Measured finding (``tools/findings/measure_burr.py``, CPU ``llvm_ad_mono``, 16 spp, seed 0;
``results/findings/electrode_burr.md``): 101 of 628 line columns clip (glints up to ~1000× full
well on the burr flanks), yet burr heights come out right: cog 19.9/40.8/58.8/80.8 µm and the
clip-aware gaussian 20.5/40.3/58.6/80.9 µm for the true 20/40/60/80 µm (truth 19.9/39.9/60.0/80.0);
cog's mean |error| in the saturated segment is 0.032 px (0.5 µm), no worse than elsewhere. So no
edge is falsely rejected against a 50 µm limit by any sub-pixel extractor (``max``, 15 µm steps,
reads 30.5 µm for the 20 µm burr). Why: the burr is a ridge along y, so a glint scales the
whole across-line profile of its column by the same factor; clipping a symmetric profile leaves
cog unbiased, and with the Scheimpflug focus the glint does not spread into neighbouring
columns. Quartering the power cuts clipped columns to 12 (foil line at ~45 counts), a 0.1 specular
weight (polarizer-like, diffuse kept) to 9; heights stay within ±2.7 µm either way.

Contract of Python scenes: ``DEFAULTS`` and ``scene(**params) -> dict`` for ``mitsuba.load_dict``.
``electrode_burr.xml`` is the same scene in Mitsuba XML, which ``laserbench run electrode_burr``
loads (a name resolves to the XML first); ``write_meshes()`` exports its meshes.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from bench.model.camera_model import look_at, scheimpflug_setup
from bench.render import geometry, scene_parts
from bench.render.scene import merged_params

DEFAULTS = {
    "spp": 16,
    "seed": 0,
    "exposure_time_us": 130.0,
    "laser_power": 0.001,
    "speckle_contrast": 0.1,
    "ambient_radiance": 2e-7,
    "f_number": 8.0,
    "gloss_weight": 0.9,
    "gloss_alpha": 0.03,
    "specular_weight": 1.0,
}

FOCAL_LENGTH_MM = 50.0
CAMERA_DISTANCE_MM = 180.0
CAMERA_VIEW_DEG = 30.0
LASER_SLANT_DEG = 30.0
LASER_YAW_DEG = -20.0
LASER_DISTANCE_MM = 150.0

STRIP_WIDTH_MM = 2.0
STRIP_GAP_MM = 0.4
FOIL_THICKNESS_MM = 0.1
BURR_CHORD_MM = 0.2
BURR_HEIGHTS_UM = (20.0, 40.0, 60.0, 80.0)
STRIP_LENGTH_MM = 40.0
FOIL_ALBEDO = 0.5


def strip_lefts() -> np.ndarray:
    """(4,) x of each strip's left edge (mm), the set centred on x = 0."""
    n = len(BURR_HEIGHTS_UM)
    total = n * STRIP_WIDTH_MM + (n - 1) * STRIP_GAP_MM
    return -total / 2 + np.arange(n) * (STRIP_WIDTH_MM + STRIP_GAP_MM)


def burr_extent(i: int) -> tuple[float, float]:
    """(x_left, x_right) of burr ``i`` (mm)."""
    right = strip_lefts()[i] + STRIP_WIDTH_MM
    return right - BURR_CHORD_MM, right


def burr_section(i: int) -> np.ndarray:
    """Counter-clockwise x-z circular-segment section of burr ``i`` on top of its strip (mm)."""
    a, b = burr_extent(i)
    sec = geometry.arc_bump_section((a + b) / 2, BURR_HEIGHTS_UM[i] * 1e-3, BURR_CHORD_MM, segments=120)
    return sec + np.array([0.0, FOIL_THICKNESS_MM])


def meshes() -> dict:
    """trimesh meshes: belt, strips ``foil0..3`` and burrs ``burr0..3``."""
    out = {"belt": geometry.belt(60.0, 60.0, 2.0)}
    for i, x0 in enumerate(strip_lefts()):
        rect = np.array(
            [
                [x0, 0.0],
                [x0 + STRIP_WIDTH_MM, 0.0],
                [x0 + STRIP_WIDTH_MM, FOIL_THICKNESS_MM],
                [x0, FOIL_THICKNESS_MM],
            ]
        )
        out[f"foil{i}"] = geometry.extrude_section(rect, STRIP_LENGTH_MM)
        out[f"burr{i}"] = geometry.extrude_section(burr_section(i), STRIP_LENGTH_MM)
    return out


def write_meshes(folder=None) -> list:
    """Export the meshes as binary PLY for ``electrode_burr.xml`` (run after changing geometry)."""
    return geometry.export_meshes(meshes(), "electrode_burr", folder or Path(__file__).parent / "meshes")


def laser_to_world() -> np.ndarray:
    """4x4 laser frame (emit along local +z, sheet normal local y): from +y at 30°, turned in x."""
    slant, yaw = math.radians(LASER_SLANT_DEG), math.radians(LASER_YAW_DEG)
    down = np.array([0.0, -math.sin(slant), -math.cos(slant)])
    normal = np.array([0.0, math.cos(slant), -math.sin(slant)])
    z = math.cos(yaw) * down + math.sin(yaw) * np.array([1.0, 0.0, 0.0])
    x = np.cross(normal, z)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2] = x, normal, z
    # The centre ray hits the foil top at x = 0 on the line y = 0.
    m[:3, 3] = np.array([0.0, 0.0, FOIL_THICKNESS_MM]) - LASER_DISTANCE_MM * z
    return m


def camera_to_world() -> np.ndarray:
    """4x4 camera frame looking at the line centre from -y at 30° from vertical."""
    view = math.radians(CAMERA_VIEW_DEG)
    target = np.array([0.0, 0.0, FOIL_THICKNESS_MM])
    position = target + CAMERA_DISTANCE_MM * np.array([0.0, -math.sin(view), math.cos(view)])
    return look_at(position, target, (0.0, 0.0, 1.0))


def foil_bsdf(gloss_weight: float, gloss_alpha: float, specular_weight: float) -> dict:
    """Weak diffuse base + copper GGX lobe; ``specular_weight`` scales the lobe only.

    (1 - g)·diffuse(ρ) + g·[(1 - s)·black + s·copper]: a blend inside a blend, so the diffuse term
    stays as made while ``specular_weight`` s scales the copper lobe, and every weight is a plain
    parameter (the XML scene writes the same nesting with ``$gloss_weight``/``$specular_weight``).
    """
    return {
        "type": "blendbsdf",
        "weight": float(gloss_weight),
        "diffuse": {"type": "diffuse", "reflectance": {"type": "spectrum", "value": FOIL_ALBEDO}},
        "specular": {
            "type": "blendbsdf",
            "weight": float(specular_weight),
            "suppressed": {"type": "diffuse", "reflectance": {"type": "spectrum", "value": 0.0}},
            "gloss": {
                "type": "roughconductor",
                "material": "Cu",
                "distribution": "ggx",
                "alpha": float(gloss_alpha),
            },
        },
    }


def scene(**params) -> dict:
    """The scene as a ``mitsuba.load_dict`` dictionary; ``params`` override ``DEFAULTS``."""
    p = merged_params("electrode_burr", DEFAULTS, params)
    if not 0 <= float(p["specular_weight"]) <= 1:
        raise ValueError(f"electrode_burr: 'specular_weight' must be in [0, 1], got {p['specular_weight']}")

    tw = camera_to_world()
    lw = laser_to_world()
    focus, tilt = scheimpflug_setup(tw, FOCAL_LENGTH_MM, lw[:3, 3], lw[:3, 1])
    foil = foil_bsdf(p["gloss_weight"], p["gloss_alpha"], p["specular_weight"])
    belt = {"type": "diffuse", "reflectance": {"type": "spectrum", "value": 0.2}}
    shapes = {
        name: scene_parts.mitsuba_mesh(name, tm, belt if name == "belt" else foil)
        for name, tm in meshes().items()
    }
    return {
        "type": "scene",
        "integrator": {"type": "laser_split", "max_depth": 1},
        "sensor": scene_parts.scheimpflug_sensor(
            tw, focal_length=FOCAL_LENGTH_MM, focus_distance=focus, tilt=tilt, params=p
        ),
        "laser": scene_parts.laser_sheet(
            lw, power=p["laser_power"], fan_angle=6.0, waist=0.03, waist_distance=LASER_DISTANCE_MM
        ),
        "ambient": scene_parts.constant_ambient(p["ambient_radiance"]),
        **shapes,
    }
