"""Glossy V-groove: the laser's first reflection paints a second, fainter ghost line.

The profile target's laser and Scheimpflug camera (``bench.render.rigs.PROFILE_RIG``) look at a 90° V-groove
machined into a glossy metal block on the belt: two blocks whose inner flanks (45°, from
x = -40 to 0 and 0 to +40 mm, groove bottom at z = 10 mm, rim at z = 50 mm) face each other.
The paint is a blend of a diffuse base (albedo 0.5) and a GGX aluminium lobe (weight
``gloss_weight``, alpha ``gloss_alpha`` = 0.05). A 90° corner is a 2-D retro-reflector: laser
light mirrored by one flank lands on the other, a little off the laser plane (the flanks'
normals are not in the slanted sheet), and its diffuse part shows there as a second line a few
rows from the true one. The integrator follows one interreflection (``laser_split``,
``max_depth`` 2).

The ground truth (``bench.render.truth``) is the direct line only: the ghost is not in ``truth.csv``;
an extractor that reports it scores as an error in those columns.

Measured finding (``tools/findings/measure_ghost.py``, CPU ``llvm_ad_mono``, 64 spp, seed 0;
details in ``results/findings/ghost_corner.md``): the ghost is a broad, noisy band below the
direct V; 192 of 594 flank columns (32 %) have a second radiance peak (>= 30 % of the direct
one, > 3 px away). Under ``brightest`` the extractors report the ghost (> 3 px from the true row)
in 14-25 % of flank columns (cog 24.6 %, gaussian 17.2 %, steger 13.5 %); ``last`` is worst
(30-35 %, the ghost is always below), ``continuity`` does not help (25-33 %: the ghost band is
itself continuous and joins the true line at the groove bottom), ``first`` avoids the ghost but
picks a faint ambient reflection ~255 rows above the line in ~30 % of columns at the default
threshold (steger: 7.9 %). Full-frame render ~11 s (not cheap enough for the default suite).

Contract of Python scenes: ``DEFAULTS`` and ``scene(**params) -> dict`` for ``mitsuba.load_dict``.
``ghost_corner.xml`` is the same scene in Mitsuba XML, which ``laserbench run ghost_corner``
loads (a name resolves to the XML first); ``write_meshes()`` exports its meshes.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bench.render import geometry, scene_parts
from bench.render.rigs import BELT_MATERIAL, PROFILE_RIG
from bench.render.scene import merged_params

DEFAULTS = {
    **PROFILE_RIG.defaults,
    "spp": 64,
    "gloss_weight": 0.5,
    "gloss_alpha": 0.05,
    "max_depth": 2,
}

GROOVE_BOTTOM_MM = 10.0
GROOVE_HALF_WIDTH_MM = 40.0
BLOCK_LENGTH_MM = 200.0


def flank_sections() -> dict:
    """Counter-clockwise x-z sections of the two blocks (mm); their inner faces are the groove."""
    b, w = GROOVE_BOTTOM_MM, GROOVE_HALF_WIDTH_MM
    top = b + w  # 45° flanks
    # Outer faces vertical, so no horizontal glossy rim faces the half-angle (it would clip).
    left = np.array([[-w, 0.0], [0.0, 0.0], [0.0, b], [-w, top]])
    right = np.array([[0.0, 0.0], [w, 0.0], [w, top], [0.0, b]])
    return {"groove_left": left, "groove_right": right}


def meshes() -> dict:
    """trimesh meshes: belt and the two groove blocks."""
    out = {"belt": geometry.belt()}
    for name, sec in flank_sections().items():
        out[name] = geometry.extrude_section(sec, BLOCK_LENGTH_MM)
    return out


def write_meshes(folder=None) -> list:
    """Export the meshes as binary PLY for ``ghost_corner.xml`` (run after changing geometry)."""
    return geometry.export_meshes(meshes(), "ghost_corner", folder or Path(__file__).parent / "meshes")


def scene(**params) -> dict:
    """The scene as a ``mitsuba.load_dict`` dictionary; ``params`` override ``DEFAULTS``."""
    p = merged_params("ghost_corner", DEFAULTS, params)
    paint = {
        "type": "blendbsdf",
        "weight": float(p["gloss_weight"]),
        "diffuse": scene_parts.diffuse(0.5),
        "gloss": {
            "type": "roughconductor",
            "material": "Al",
            "distribution": "ggx",
            "alpha": float(p["gloss_alpha"]),
        },
    }
    shapes = {name: (tm, BELT_MATERIAL if name == "belt" else paint) for name, tm in meshes().items()}
    integrator = {"type": "laser_split", "max_depth": int(p["max_depth"])}
    return PROFILE_RIG.scene(p, shapes, integrator=integrator)
