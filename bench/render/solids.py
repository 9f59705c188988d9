"""Finite solids for scan targets, built with trimesh (mm): objects that enter and leave the sheet.

World frame as in :mod:`bench.render.geometry`: x along the laser line, y the scan direction (the
belt moves along +y), z up, belt top z = 0. Unlike the extrusions there, these solids are shorter
than a scan's travel and have faces across the scan (normal along ±y), which is where camera
occlusion and laser shadow run along the scan.

Convex solids are built as the convex hull of their corner points (trimesh's ``convex_hull``,
qhull via scipy), so they are watertight with outward normals without a boolean library. Curved
surfaces are tessellated finely; the scenes render them with face normals so that the rendered
facets and the ray-cast truth see exactly the same surface.
"""

from __future__ import annotations

import math

import numpy as np
import trimesh

from bench.render import geometry


def prism_with_end_faces(
    x_apex: float,
    y_back: float,
    length: float,
    height: float,
    flank_slope_deg: float,
    apex_radius: float,
    front_slope_deg: float,
    segments: int = 96,
) -> trimesh.Trimesh:
    """A triangular prism (rounded ridge) along y with a vertical back face and a sloped front.

    Parameters
    ----------
    x_apex : float
        x of the ridge (mm).
    y_back, length : float
        The vertical end face lies in the plane y = ``y_back``; the prism's base runs to
        ``y_back + length`` (mm).
    height : float
        Top of the rounded ridge above the belt (mm).
    flank_slope_deg : float
        Both flanks' slope from the horizontal (deg).
    apex_radius : float
        Radius of the ridge's rounding (mm); its top is exactly at ``height``.
    front_slope_deg : float
        The front end face leans back from the base edge at y = ``y_back + length`` at this angle
        from the horizontal (deg), so the ridge ends at ``y_back + length - height / tan``.
    """
    section = geometry.rounded_prism_section(
        x_apex, height, flank_slope_deg, flank_slope_deg, apex_radius, segments=segments
    )
    run = 1.0 / math.tan(math.radians(front_slope_deg))
    back = [(x, y_back, z) for x, z in section]
    front = [(x, y_back + length - z * run, z) for x, z in section]
    return _hull(np.array(back + front))


def spherical_cap(x_center: float, y_center: float, height: float, base_diameter: float, sections: int = 64):
    """A dome: the circular-arc bump of revolution, ``height`` over a ``base_diameter`` disc (mm).

    The apex (a vertex of the mesh) is at exactly ``height`` above (x_center, y_center). 64
    sections (and 32 rings) keep the facets within 0.04 mm of the sphere at a 64 mm base and the
    mesh at 4k triangles: every scan frame rebuilds the scene's BVH after moving it (16k
    triangles cost ~60 ms a frame).
    """
    a = base_diameter / 2
    if not 0 < height <= a:
        raise ValueError(f"spherical cap height must be in (0, base radius], got {height} over {a}")
    radius = (a * a + height * height) / (2 * height)
    top = math.asin(a / radius)
    t = np.linspace(top, 0.0, max(16, sections // 2) + 1)
    arc = np.column_stack([radius * np.sin(t), height - radius + radius * np.cos(t)])
    arc[0, 1] = 0.0
    profile = np.vstack([[0.0, 0.0], arc])  # (r, z) from the base centre out, up to the apex
    mesh = trimesh.creation.revolve(profile, sections=sections)
    mesh.merge_vertices()
    mesh.fix_normals()
    mesh.apply_translation((x_center, y_center, 0.0))
    return mesh


def block(x_center: float, y_center: float, size_x: float, size_y: float, height: float) -> trimesh.Trimesh:
    """A rectangular block standing on the belt; its front and back faces lie across the scan."""
    mesh = trimesh.creation.box(extents=(size_x, size_y, height))
    mesh.apply_translation((x_center, y_center, height / 2))
    return mesh


def pocket_block(
    x_center: float,
    y_center: float,
    size: float,
    height: float,
    pocket: float,
    depth: float,
) -> trimesh.Trimesh:
    """A square block with a square pocket ``pocket`` wide and ``depth`` deep in its top (mm).

    Built from five boxes (floor and four walls) in one mesh: the pocket's walls hide part of its
    floor from the camera and from the laser. The boxes touch and overlap inside the solid, which
    the ray caster and the renderer never see (only first hits from outside count).
    """
    if not 0 < pocket < size or not 0 < depth < height:
        raise ValueError(f"pocket {pocket} x {depth} mm must fit inside the {size} x {height} mm block")
    wall = (size - pocket) / 2
    floor = height - depth
    parts = [block(x_center, y_center, size, size, floor)]
    for dx, dy, sx, sy in (
        (-(pocket + wall) / 2, 0.0, wall, size),
        ((pocket + wall) / 2, 0.0, wall, size),
        (0.0, -(pocket + wall) / 2, pocket, wall),
        (0.0, (pocket + wall) / 2, pocket, wall),
    ):
        parts.append(block(x_center + dx, y_center + dy, sx, sy, height))
    return trimesh.util.concatenate(parts)


def _hull(points: np.ndarray) -> trimesh.Trimesh:
    mesh = trimesh.convex.convex_hull(points)
    mesh.fix_normals()
    return mesh
