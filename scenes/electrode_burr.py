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

from pathlib import Path

import numpy as np

from bench.render import geometry, rigs, scene_parts
from bench.render.scene import merged_params

STRIP_WIDTH_MM = 2.0
STRIP_GAP_MM = 0.4
FOIL_THICKNESS_MM = 0.1
BURR_CHORD_MM = 0.2
BURR_HEIGHTS_UM = (20.0, 40.0, 60.0, 80.0)
STRIP_LENGTH_MM = 40.0
FOIL_ALBEDO = 0.5

#: Camera and laser (``bench.render.rigs.electrode_rig``), both centred on the foil top at x = 0.
RIG = rigs.electrode_rig(aim_height=FOIL_THICKNESS_MM)

DEFAULTS = {**RIG.defaults, "gloss_weight": 0.9, "gloss_alpha": 0.03, "specular_weight": 1.0}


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


def foil_bsdf(gloss_weight: float, gloss_alpha: float, specular_weight: float) -> dict:
    """Weak diffuse base + copper GGX lobe; ``specular_weight`` scales the lobe only.

    (1 - g)·diffuse(ρ) + g·[(1 - s)·black + s·copper]: a blend inside a blend, so the diffuse term
    stays as made while ``specular_weight`` s scales the copper lobe, and every weight is a plain
    parameter (the XML scene writes the same nesting with ``$gloss_weight``/``$specular_weight``).
    """
    return {
        "type": "blendbsdf",
        "weight": float(gloss_weight),
        "diffuse": scene_parts.diffuse(FOIL_ALBEDO),
        "specular": {
            "type": "blendbsdf",
            "weight": float(specular_weight),
            "suppressed": scene_parts.diffuse(0.0),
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

    foil = foil_bsdf(p["gloss_weight"], p["gloss_alpha"], p["specular_weight"])
    belt = scene_parts.diffuse(0.2)
    return RIG.scene(p, {name: (tm, belt if name == "belt" else foil) for name, tm in meshes().items()})
