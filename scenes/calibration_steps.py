"""Calibration step target: a staircase of known heights across the laser line.

The profile target's laser and Scheimpflug camera (``bench.render.rigs.PROFILE_RIG``) look at five matte
blocks on the belt, 32 mm wide along x and 200 mm long along y, stepping up from left to right
(toward the camera's side away from the laser, so no riser shadows a tread): heights 5, 10, 20,
30 and 40 mm, plus the belt itself (0 mm) left of the staircase and right of its 40 mm tread's
laser shadow. ``STEPS`` lists the treads as (x_left, x_right, height) in mm: that is the known
geometry ``bench.pipeline.jobs.calibrate.calibrate_scene`` pairs the extracted line with.

Measured finding (``bench.pipeline.jobs.calibrate.calibrate_scene``, CPU ``llvm_ad_mono``, gaussian extractor,
default 16 spp frame, seed 0; ``results/findings/calibration_steps.md``): 489 columns pair with a
tread (3 mm kept clear of every edge), no outliers; the fitted homography reproduces the known
heights to 0.116 mm rms (max 0.56 mm; per-tread mean residual within ±0.006 mm, i.e. the rms is
the extractor's per-column noise, ~0.09 px), and agrees with the camera model's homography to
0.024 mm over the calibrated rows (0-40 mm, all columns) and 0.29 mm over the whole image (an
extrapolation to 255 mm above the belt).

Contract of Python scenes: ``DEFAULTS`` and ``scene(**params) -> dict`` for ``mitsuba.load_dict``.
``calibration_steps.xml`` is the same scene in Mitsuba XML, which ``laserbench run calibration_steps``
loads (a name resolves to the XML first); ``write_meshes()`` exports its meshes.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bench.render import geometry, scene_parts
from bench.render.rigs import BELT_MATERIAL, PROFILE_RIG
from bench.render.scene import merged_params

DEFAULTS = dict(PROFILE_RIG.defaults)

#: Step edges along x (mm) and the heights of the blocks between them (mm).
STEP_EDGES_MM = (-80.0, -48.0, -16.0, 16.0, 48.0, 80.0)
STEP_HEIGHTS_MM = (5.0, 10.0, 20.0, 30.0, 40.0)
BLOCK_LENGTH_MM = 200.0
#: Known treads (x_left, x_right, height_mm): belt left of the stairs, the five block tops, and the
#: belt right of the 40 mm block's laser shadow (40 mm · 195/450 ≈ 17 mm; 25 mm kept clear).
STEPS = (
    (-200.0, STEP_EDGES_MM[0], 0.0),
    *((a, b, h) for a, b, h in zip(STEP_EDGES_MM[:-1], STEP_EDGES_MM[1:], STEP_HEIGHTS_MM, strict=True)),
    (STEP_EDGES_MM[-1] + 25.0, 200.0, 0.0),
)
#: What ``bench.pipeline.jobs.calibrate`` reads: the treads of the target.
CALIBRATION_TARGET = STEPS

MATERIAL = scene_parts.diffuse(0.4)


def block_section(x_left: float, x_right: float, height: float) -> np.ndarray:
    """(4, 2) counter-clockwise x-z rectangle of one block (mm)."""
    return np.array([[x_left, 0.0], [x_right, 0.0], [x_right, height], [x_left, height]])


def meshes() -> dict:
    """trimesh meshes of the belt and the five blocks (ids ``step1`` .. ``step5``)."""
    out = {"belt": geometry.belt()}
    for i, (a, b, h) in enumerate(STEPS[1:-1], start=1):
        out[f"step{i}"] = geometry.extrude_section(block_section(a, b, h), BLOCK_LENGTH_MM)
    return out


def write_meshes(folder=None) -> list:
    """Export the meshes as binary PLY for ``calibration_steps.xml`` (run after changing geometry)."""
    return geometry.export_meshes(meshes(), "calibration_steps", folder or Path(__file__).parent / "meshes")


def scene(**params) -> dict:
    """The scene as a ``mitsuba.load_dict`` dictionary; ``params`` override ``DEFAULTS``."""
    p = merged_params("calibration_steps", DEFAULTS, params)
    shapes = {name: (tm, BELT_MATERIAL if name == "belt" else MATERIAL) for name, tm in meshes().items()}
    return PROFILE_RIG.scene(p, shapes)
