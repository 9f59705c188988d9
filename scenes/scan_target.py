"""Scan target: finite parts on a belt, each entering and leaving the sheet during a scan.

Every other bench target is an extrusion along the scan direction, so a scan never sees an object
enter or leave the sheet. Here the belt carries four solids shorter than the scan's travel
(``bench.render.solids``), side by side in x:

* ``prism``: a triangular prism 50 mm long (rounded ridge 30 mm high, 60° flanks), its back end
  face vertical, its front end face sloped at 45°;
* ``dome``: a spherical cap 30 mm high over a 64 mm disc (the circular-arc bump of revolution);
* ``step``: a rectangular block 20 mm high, 30 mm wide, 30 mm long, front and back faces across
  the scan;
* ``pocket``: a 40 mm square block 25 mm high with a 20 mm square pocket 15 mm deep, whose floor
  is partly hidden from the camera and the laser by its walls.

Camera and laser are profile_target's (``bench.render.rigs.PROFILE_RIG``: 10 mW, 660 nm sheet
slanted 5° in y-z, camera 10.6° from vertical in y-z, Scheimpflug focus): behind a face of height
h across the scan the belt line is hidden from the camera over h·tan θ of travel and shadowed from
the laser over h·tan α. The default scan (200 frames, 0.5 mm steps, centred on the parts) sees
each part enter and leave.

World frame: x along the laser line, y the scan direction (belt moves along +y), z up, belt top
z = 0 (mm). Contract: ``DEFAULTS`` and ``scene(**params) -> dict`` for ``mitsuba.load_dict``.
"""

from __future__ import annotations

from bench.render import geometry, scene_parts, solids
from bench.render.rigs import BELT_MATERIAL, PROFILE_RIG
from bench.render.scene import merged_params

# profile_target's sensor and laser (the Scheimpflug tilt for the sheet), plus the sheet's waist.
DEFAULTS = {
    **PROFILE_RIG.defaults,
    # The sheet's 1/e² half-thickness (mm): the width that straddles step edges.
    "waist": PROFILE_RIG.waist,
}

#: Part dimensions (mm, deg), also read by the tests' closed-form checks.
PRISM = {
    "x_apex": -92.0,
    "y_back": -25.0,
    "length": 50.0,
    "height": 30.0,
    "flank_slope_deg": 60.0,
    "apex_radius": 8.0,
    "front_slope_deg": 45.0,
}
DOME = {"x_center": -33.0, "y_center": 0.0, "height": 30.0, "base_diameter": 64.0}
STEP = {"x_center": 20.0, "y_center": 10.0, "size_x": 30.0, "size_y": 30.0, "height": 20.0}
POCKET = {"x_center": 78.0, "y_center": -5.0, "size": 40.0, "height": 25.0, "pocket": 20.0, "depth": 15.0}


def meshes() -> dict:
    """The trimesh meshes: belt and the four riding parts."""
    return {
        "belt": geometry.belt(),
        "prism": solids.prism_with_end_faces(**PRISM),
        "dome": solids.spherical_cap(**DOME),
        "step": solids.block(**STEP),
        "pocket": solids.pocket_block(**POCKET),
    }


MATERIALS = {
    "belt": BELT_MATERIAL,
    "prism": scene_parts.diffuse(0.45),
    "dome": scene_parts.diffuse(0.4),
    "step": scene_parts.diffuse(0.45),
    "pocket": scene_parts.diffuse(0.45),
}


def scene(**params) -> dict:
    """The scene as a ``mitsuba.load_dict`` dictionary; ``params`` override ``DEFAULTS``."""
    p = merged_params("scan_target", DEFAULTS, params)
    shapes = {name: (tm, MATERIALS[name]) for name, tm in meshes().items()}
    return PROFILE_RIG.scene(p, shapes, waist=p["waist"])
