"""Translucent block: subsurface scattering broadens and shifts the laser line.

The profile target's laser and Scheimpflug camera (``bench.render.rigs.PROFILE_RIG``) look at a block of a
milky plastic (20 mm tall, x = -60 .. 60 mm, 200 mm along y) on the matte belt. The block is a
rough dielectric boundary (IOR 1.49, GGX alpha 0.3: a satin finish, so the surface glint stays
below full scale) around a homogeneous, isotropically scattering medium (``sigma_t`` per mm,
single-scattering ``albedo``). The block floats 0.01 mm above the belt so its bottom face and
the belt top are never coplanar.

The bench's ``laser_split`` integrator does not trace media, and the laser is a delta light that
only next-event estimation can reach; so this scene brings its own integrator,
``laser_subsurface`` (``bench/render/plugins/laser_subsurface.py``, registered with the bench's other
plugins, so ``translucent_block.xml`` loads too): a path tracer with one homogeneous
medium inside every transmissive surface. Inside, it samples free flights
(``t = -ln(1-u)/sigma_t``) and isotropic scattering; at every surface hit (either side) it
connects to the laser by next-event estimation through the surface BSDF, so light entering the
block at the lit strip, scattering and leaving elsewhere is found from the camera side (a
connection from a medium point to the laser would cross the refracting boundary, which NEE
cannot do). Ambient light: paths escaping to the environment. No Russian roulette: a path stops
after ``max_depth`` events (default 32; at albedo 0.9 the rest carries 0.9^32 ≈ 3 %).

The ground truth is the surface line (where the laser plane meets the block top).

Measured finding (``tools/findings/measure_translucent.py``, CPU ``llvm_ad_mono``, 64 spp,
seed 0, 231 block-top columns; ``results/findings/translucent_block.md``): at albedo 0.9 and
sigma_t 2 /mm the line is 2.31 px RMS wide (opaque surfaces here: ~1.65 px) and its radiance
centroid sits 0.14 px below the surface line; every extractor reads the surface low: cog and
gaussian +0.19 px (-0.24 mm), steger +0.17, robust +0.15, max +0.26 px (-0.34 mm). At albedo
0.5: width 1.75 px, cog +0.08 px (-0.10 mm), gaussian +0.14 px. A frame takes ~50 s on 2 cores
(not for the default suite).

Contract of Python scenes: ``DEFAULTS`` and ``scene(**params) -> dict`` for ``mitsuba.load_dict``.
``translucent_block.xml`` is the same scene in Mitsuba XML, which ``laserbench run translucent_block``
loads (a name resolves to the XML first); ``write_meshes()`` exports its meshes.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bench.render import geometry
from bench.render.rigs import BELT_MATERIAL, PROFILE_RIG
from bench.render.scene import merged_params

DEFAULTS = {
    **PROFILE_RIG.defaults,
    "spp": 64,
    "sigma_t": 2.0,
    "albedo": 0.9,
    "max_depth": 32,
}

BLOCK = {"x_left": -60.0, "x_right": 60.0, "height": 20.0, "lift": 0.01, "length": 200.0}


def block_section() -> np.ndarray:
    """(4, 2) counter-clockwise x-z rectangle of the block (mm)."""
    a, b, h, z0 = BLOCK["x_left"], BLOCK["x_right"], BLOCK["height"], BLOCK["lift"]
    return np.array([[a, z0], [b, z0], [b, h], [a, h]])


def meshes() -> dict:
    """trimesh meshes: belt and block."""
    return {"belt": geometry.belt(), "block": geometry.extrude_section(block_section(), BLOCK["length"])}


def write_meshes(folder=None) -> list:
    """Export the meshes as binary PLY for ``translucent_block.xml`` (run after changing geometry)."""
    return geometry.export_meshes(meshes(), "translucent_block", folder or Path(__file__).parent / "meshes")


def scene(**params) -> dict:
    """The scene as a ``mitsuba.load_dict`` dictionary; ``params`` override ``DEFAULTS``."""
    p = merged_params("translucent_block", DEFAULTS, params)
    from bench.render import plugins

    plugins.register()  # laser_subsurface (bench/render/plugins/laser_subsurface.py)
    integrator = {
        "type": "laser_subsurface",
        "max_depth": int(p["max_depth"]),
        "sigma_t": float(p["sigma_t"]),
        "albedo": float(p["albedo"]),
    }
    plastic = {
        "type": "roughdielectric",
        "distribution": "ggx",
        "alpha": 0.3,
        "int_ior": 1.49,
        "ext_ior": 1.0,
    }
    meshes_ = meshes()
    shapes = {"belt": (meshes_["belt"], BELT_MATERIAL), "block": (meshes_["block"], plastic)}
    return PROFILE_RIG.scene(p, shapes, integrator=integrator)
