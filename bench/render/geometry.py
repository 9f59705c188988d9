"""Target meshes built with trimesh (mm).

World frame of every bench scene: x runs along the laser line (image columns), y is the scan
direction (the belt moves along +y), z is up; the belt top is the plane z = 0. Objects are
extrusions of an x-z cross-section along y, so the laser sheet (which contains the x axis) cuts
their cross-sections.

Cross-sections are convex polygons, triangulated as a fan, so neither shapely nor a triangulation
library is needed. Curved parts are tessellated finely (``segments``) and rendered with face
normals, so the rendered facets and the ray-cast ground truth see exactly the same surface.
"""

from __future__ import annotations

import math

import numpy as np
import trimesh


def extrude_section(section_xz: np.ndarray, length_y: float, y_center: float = 0.0) -> trimesh.Trimesh:
    """Extrude a convex x-z cross-section (counter-clockwise in x-z) along y.

    Parameters
    ----------
    section_xz : (N, 2) float
        Polygon vertices (x, z) in mm, convex, without repeating the first vertex.
    length_y : float
        Extrusion length along y (mm), centred on ``y_center``.
    """
    section_xz = np.asarray(section_xz, dtype=np.float64)
    n = len(section_xz)
    faces = np.array([[0, i, i + 1] for i in range(1, n - 1)])
    # trimesh extrudes an x-y polygon along +z; map (X, Y, Z) -> (x = X, y = y_center + L/2 - Z, z = Y).
    transform = np.array(
        [[1, 0, 0, 0], [0, 0, -1, y_center + length_y / 2], [0, 1, 0, 0], [0, 0, 0, 1]], dtype=np.float64
    )
    mesh = trimesh.creation.extrude_triangulation(section_xz, faces, length_y, transform=transform)
    mesh.fix_normals()
    return mesh


def belt(width_x: float = 400.0, length_y: float = 400.0, thickness: float = 10.0) -> trimesh.Trimesh:
    """Conveyor belt slab whose top face is the plane z = 0."""
    mesh = trimesh.creation.box(extents=(width_x, length_y, thickness))
    mesh.apply_translation((0.0, 0.0, -thickness / 2))
    return mesh


def rounded_prism_section(
    x_apex: float,
    height: float,
    left_slope_deg: float,
    right_slope_deg: float,
    apex_radius: float,
    segments: int = 240,
) -> np.ndarray:
    """Cross-section of a triangular prism whose apex is rounded with radius ``apex_radius``.

    The top of the rounding is at exactly ``height`` above the belt, at x = ``x_apex``. Slopes are
    measured from the horizontal. Returns (N, 2) x-z vertices, counter-clockwise.
    """
    a_left, a_right = math.radians(left_slope_deg), math.radians(right_slope_deg)
    cx, cz = x_apex, height - apex_radius
    # Arc from the right tangent point (normal tilted a_right toward +x) to the left one.
    t = np.linspace(-a_right, a_left, segments + 1)
    arc = np.column_stack([cx - apex_radius * np.sin(t), cz + apex_radius * np.cos(t)])
    right_foot = arc[0, 0] + arc[0, 1] / math.tan(a_right)
    left_foot = arc[-1, 0] - arc[-1, 1] / math.tan(a_left)
    return np.vstack([[left_foot, 0.0], [right_foot, 0.0], arc])


def arc_bump_section(x_center: float, height: float, chord: float, segments: int = 240) -> np.ndarray:
    """Circular-segment cross-section: a bump of ``height`` over a ``chord`` wide base (mm)."""
    if not 0 < height <= chord / 2:
        raise ValueError(f"arc bump height must be in (0, chord/2], got height={height}, chord={chord}")
    radius = (chord**2 / 4 + height**2) / (2 * height)
    half = math.asin(chord / (2 * radius))
    t = np.linspace(half, -half, segments + 1)
    cz = height - radius
    arc = np.column_stack([x_center + radius * np.sin(t), cz + radius * np.cos(t)])
    arc[0, 1] = arc[-1, 1] = 0.0
    return arc


def export_meshes(meshes: dict, prefix: str, folder) -> list:
    """Write ``{name: Trimesh}`` as binary PLY ``folder/<prefix>_<name>.ply`` for a scene's XML form.

    Returns the written paths. Scenes call this from their ``write_meshes()`` after a geometry change.
    """
    from pathlib import Path

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, mesh in meshes.items():
        path = folder / f"{prefix}_{name}.ply"
        mesh.export(path, encoding="binary")
        paths.append(path)
    return paths
