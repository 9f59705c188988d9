"""Profile target, authored in Python (the same scene as ``profile_target.xml``).

A conveyor belt carries a triangular prism 50 mm tall (apex rounded, r = 20 mm, glossy
aluminium-coated paint) and a circular-arc bump 30 mm tall (matte), long axes along the scan
direction y. A 10 mW, 660 nm line laser strikes from above at a slant (5° in y-z, from the left in
x-z), so the prism's steep right flank is shadowed from the laser by its own ridge. A Scheimpflug
camera (f = 8 mm, F/4, 6 µm pixels, 640×480) looks down from the other side; the belt line lands
near row 360 with about 0.8 px/mm height sensitivity. The glossy lobe of the rounded apex, seen at
the half-angle between laser and camera, clips a run of columns at full scale.

World frame: x along the laser line, y the scan direction, z up, belt top z = 0 (mm).

The module's contract for Python scenes: ``DEFAULTS`` (the same ``<default>`` values as the XML)
and ``scene(**params) -> dict`` for ``mitsuba.load_dict``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from bench.render import geometry, scene_parts
from bench.render.scene import merged_params

DEFAULTS = {
    "spp": 16,
    "seed": 0,
    "exposure_time_us": 1102.0,
    "laser_power": 0.01,
    "speckle_contrast": 0.1,
    "ambient_radiance": 6.23e-7,
    "f_number": 4.0,
    "tilt": None,  # None: the Scheimpflug tilt for the laser sheet
}

#: Geometry constants (mm, deg); the XML carries the same numbers literally.
LASER_SLANT_DEG = -5.0  # sheet tilt from vertical in y-z
LASER_ORIGIN = (-115.0, 450.0)  # (x, height) of the virtual origin
LASER_YAW_DEG = 12.0  # fan axis turned toward +x within the sheet
CAMERA_VIEW_DEG = 10.6  # chief ray to the belt line, from vertical in y-z
CAMERA_DISTANCE = 505.0
PRISM = {"x_apex": 45.0, "height": 50.0, "left_slope_deg": 55.0, "right_slope_deg": 80.0, "apex_radius": 20.0}
BUMP = {"x_center": -70.0, "height": 30.0, "chord": 80.0}


def laser_to_world() -> np.ndarray:
    """4x4 laser frame: emits along local +z within the sheet, sheet normal local y."""
    slant, yaw = math.radians(LASER_SLANT_DEG), math.radians(LASER_YAW_DEG)
    down = np.array([0.0, math.sin(slant), -math.cos(slant)])
    normal = np.array([0.0, math.cos(slant), math.sin(slant)])
    z = math.cos(yaw) * down + math.sin(yaw) * np.array([1.0, 0.0, 0.0])
    x = np.cross(normal, z)
    x0, h0 = LASER_ORIGIN
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2] = x, normal, z
    m[:3, 3] = (x0, -h0 * math.tan(slant), h0)
    return m


def camera_to_world(
    focal_length: float = 8.0, pixel_pitch_um: float = 6.0, belt_row: float = 360.0
) -> np.ndarray:
    """4x4 camera frame: the belt line (x axis) is imaged near ``belt_row``."""
    from bench.model.camera_model import image_distance, look_at

    view = math.radians(CAMERA_VIEW_DEG)
    position = CAMERA_DISTANCE * np.array([0.0, -math.sin(view), math.cos(view)])
    # Aim above the line so it lands below the image centre.
    si = image_distance(focal_length, CAMERA_DISTANCE)
    delta = math.atan((belt_row + 0.5 - 240) * pixel_pitch_um * 1e-3 / si)
    axis = np.array([0.0, math.sin(view + delta), -math.cos(view + delta)])
    return look_at(position, position + axis, (0.0, 0.0, 1.0))


def meshes() -> dict:
    """The three trimesh meshes of the target: belt, prism, bump."""
    return {
        "belt": geometry.belt(),
        "prism": geometry.extrude_section(geometry.rounded_prism_section(**PRISM), 200.0),
        "bump": geometry.extrude_section(geometry.arc_bump_section(**BUMP), 200.0),
    }


MATERIALS = {
    "belt": {"type": "diffuse", "reflectance": {"type": "spectrum", "value": 0.5}},
    "prism": {
        "type": "blendbsdf",
        "weight": 0.3,
        "diffuse": {"type": "diffuse", "reflectance": {"type": "spectrum", "value": 0.5}},
        "gloss": {"type": "roughconductor", "material": "Al", "distribution": "ggx", "alpha": 0.15},
    },
    # Darker than the belt: its crown faces the laser from 420 mm, the brightest diffuse spot.
    "bump": {"type": "diffuse", "reflectance": {"type": "spectrum", "value": 0.42}},
}


def scene(**params) -> dict:
    """The scene as a ``mitsuba.load_dict`` dictionary; ``params`` override ``DEFAULTS``."""
    p = merged_params("profile_target", DEFAULTS, params)

    tw = camera_to_world()
    focus, scheimpflug_tilt = _focus_and_tilt(tw)
    tilt = scheimpflug_tilt if p["tilt"] is None else float(p["tilt"])
    shapes = {name: scene_parts.mitsuba_mesh(name, tm, MATERIALS[name]) for name, tm in meshes().items()}
    return {
        "type": "scene",
        "integrator": {"type": "laser_split", "max_depth": 1},
        "sensor": scene_parts.scheimpflug_sensor(
            tw, focal_length=8.0, focus_distance=focus, tilt=tilt, params=p
        ),
        "laser": scene_parts.laser_sheet(
            laser_to_world(), power=p["laser_power"], fan_angle=60.0, waist=1.2, waist_distance=450.0
        ),
        "ambient": scene_parts.constant_ambient(p["ambient_radiance"]),
        **shapes,
    }


def _focus_and_tilt(to_world: np.ndarray) -> tuple[float, float]:
    """Axial distance to the laser sheet (mm) and the Scheimpflug tilt (deg) that focuses it."""
    from bench.model.camera_model import scheimpflug_setup

    m = laser_to_world()
    return scheimpflug_setup(to_world, 8.0, m[:3, 3], m[:3, 1])


def write_meshes(folder=None) -> list:
    """Export the meshes as binary PLY for ``profile_target.xml`` (run after changing geometry)."""
    return geometry.export_meshes(meshes(), "profile_target", folder or Path(__file__).parent / "meshes")
