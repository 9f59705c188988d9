"""Profile target, authored in Python (the same scene as ``profile_target.xml``).

A conveyor belt carries a triangular prism 50 mm tall (apex rounded, r = 20 mm, glossy
aluminium-coated paint) and a circular-arc bump 30 mm tall (matte), long axes along the scan
direction y. A 10 mW, 660 nm line laser strikes from above at a slant (5° in y-z, from the left in
x-z), so the prism's steep right flank is shadowed from the laser by its own ridge. A Scheimpflug
camera (f = 8 mm, F/4, 6 µm pixels, 640×480) looks down from the other side; the belt line lands
near row 360 with about 0.8 px/mm height sensitivity. The glossy lobe of the rounded apex, seen at
the half-angle between laser and camera, clips a run of columns at full scale.

World frame: x along the laser line, y the scan direction, z up, belt top z = 0 (mm). The camera,
the laser and the sensor settings are ``bench.render.rigs.PROFILE_RIG`` (shared with the scenes
built on this one); ``profile_target.xml`` writes the same numbers literally.

The module's contract for Python scenes: ``DEFAULTS`` (the same ``<default>`` values as the XML)
and ``scene(**params) -> dict`` for ``mitsuba.load_dict``.
"""

from __future__ import annotations

from pathlib import Path

from bench.render import geometry, scene_parts
from bench.render.rigs import BELT_MATERIAL, PROFILE_RIG
from bench.render.scene import merged_params

#: The rig's declared parameters, plus the sensor tilt (None: the Scheimpflug tilt for the sheet).
DEFAULTS = {**PROFILE_RIG.defaults, "tilt": None}

#: The two targets' sections (mm, deg); the camera and laser are ``bench.render.rigs.PROFILE_RIG``.
PRISM = {"x_apex": 45.0, "height": 50.0, "left_slope_deg": 55.0, "right_slope_deg": 80.0, "apex_radius": 20.0}
BUMP = {"x_center": -70.0, "height": 30.0, "chord": 80.0}


def meshes() -> dict:
    """The three trimesh meshes of the target: belt, prism, bump."""
    return {
        "belt": geometry.belt(),
        "prism": geometry.extrude_section(geometry.rounded_prism_section(**PRISM), 200.0),
        "bump": geometry.extrude_section(geometry.arc_bump_section(**BUMP), 200.0),
    }


MATERIALS = {
    "belt": BELT_MATERIAL,
    "prism": {
        "type": "blendbsdf",
        "weight": 0.3,
        "diffuse": scene_parts.diffuse(0.5),
        "gloss": {"type": "roughconductor", "material": "Al", "distribution": "ggx", "alpha": 0.15},
    },
    # Darker than the belt: its crown faces the laser from 420 mm, the brightest diffuse spot.
    "bump": scene_parts.diffuse(0.42),
}


def scene(**params) -> dict:
    """The scene as a ``mitsuba.load_dict`` dictionary; ``params`` override ``DEFAULTS``."""
    p = merged_params("profile_target", DEFAULTS, params)
    shapes = {name: (tm, MATERIALS[name]) for name, tm in meshes().items()}
    return PROFILE_RIG.scene(p, shapes, tilt=p["tilt"])


def write_meshes(folder=None) -> list:
    """Export the meshes as binary PLY for ``profile_target.xml`` (run after changing geometry)."""
    return geometry.export_meshes(meshes(), "profile_target", folder or Path(__file__).parent / "meshes")
