"""Glossy wedge: a small roof-shaped aluminium-paint target on the belt, for render regression.

The profile target's camera and laser (``scenes/profile_target.py``) look at a symmetric wedge
20 mm tall with 60 mm flanks (x = -60 .. 60 mm), extruded 200 mm along the scan direction y. The
wedge's paint is strongly glossy (60 % GGX aluminium lobe, alpha 0.1, over a 0.4 albedo diffuse
base), so the flank facing the half-angle between laser and camera carries a specular glint on top
of the diffuse line: the high-variance Monte Carlo case of the regression suite. The belt is matte.

Contract of Python scenes: ``DEFAULTS`` and ``scene(**params) -> dict`` for ``mitsuba.load_dict``.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

from bench.render import geometry, scene_parts

DEFAULTS = {
    "spp": 16,
    "seed": 0,
    "exposure_time_us": 1102.0,
    "laser_power": 0.01,
    "speckle_contrast": 0.0,
    "ambient_radiance": 6.23e-7,
    "gloss_alpha": 0.1,
}

WEDGE_HALF_WIDTH_MM = 60.0
WEDGE_HEIGHT_MM = 15.0
WEDGE_LENGTH_MM = 200.0


def _profile_target():
    """``scenes/profile_target.py`` loaded by path (this file lives outside ``scenes/``)."""
    path = Path(__file__).resolve().parents[3] / "scenes" / "profile_target.py"
    spec = importlib.util.spec_from_file_location("laserbench_glossy_wedge_base", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def wedge_section() -> np.ndarray:
    """(3, 2) float64 (x, z) outline of the wedge cross-section, mm."""
    w, h = WEDGE_HALF_WIDTH_MM, WEDGE_HEIGHT_MM
    return np.array([[-w, 0.0], [w, 0.0], [0.0, h]])


def scene(**params) -> dict:
    """The scene as a ``mitsuba.load_dict`` dictionary; ``params`` override ``DEFAULTS``."""
    unknown = set(params) - set(DEFAULTS)
    if unknown:
        raise ValueError(f"glossy_wedge: unknown parameter(s) {sorted(unknown)}; known: {sorted(DEFAULTS)}")
    p = {**DEFAULTS, **params}
    base = _profile_target()
    d = base.scene(
        spp=int(p["spp"]),
        seed=int(p["seed"]),
        exposure_time_us=float(p["exposure_time_us"]),
        laser_power=float(p["laser_power"]),
        speckle_contrast=float(p["speckle_contrast"]),
        ambient_radiance=float(p["ambient_radiance"]),
    )
    for key in ("prism", "bump"):
        d.pop(key)
    wedge = geometry.extrude_section(wedge_section(), WEDGE_LENGTH_MM)
    bsdf = {
        "type": "blendbsdf",
        "weight": 0.6,
        "diffuse": {"type": "diffuse", "reflectance": {"type": "spectrum", "value": 0.4}},
        "gloss": {
            "type": "roughconductor",
            "material": "Al",
            "distribution": "ggx",
            "alpha": float(p["gloss_alpha"]),
        },
    }
    d["wedge"] = scene_parts.mitsuba_mesh("wedge", wedge, bsdf)
    return d
