"""An independent oracle for metric outputs: the top surface of a mesh, rasterised with plain numpy.

No ray caster of the bench is used: each triangle's plane is evaluated at the grid points inside
its (x, y) projection, and every grid point keeps the highest value. Points within ``edge_mm`` of
a height jump are flagged, so tests can leave the step edges out.
"""

from __future__ import annotations

import numpy as np


def top_surface(vertices: np.ndarray, faces: np.ndarray, *, cell_mm: float = 0.1, edge_mm: float = 1.0):
    """Return ``lookup(x, y) -> (top_mm, near_edge)`` for a mesh (V, 3) / (T, 3); 0 mm off the part."""
    tri = np.asarray(vertices, float)[np.asarray(faces)]
    lo, hi = tri[..., :2].min(axis=(0, 1)) - 2.0, tri[..., :2].max(axis=(0, 1)) + 2.0
    nx, ny = (np.ceil((hi - lo) / cell_mm).astype(int) + 1).tolist()
    top = np.zeros((ny, nx))
    for (ax, ay, az), (bx, by, bz), (cx, cy, cz) in tri:
        det = (by - cy) * (ax - cx) + (cx - bx) * (ay - cy)
        if abs(det) < 1e-12:  # a vertical face: no top
            continue
        i0, i1 = int((min(ax, bx, cx) - lo[0]) / cell_mm), int((max(ax, bx, cx) - lo[0]) / cell_mm) + 1
        j0, j1 = int((min(ay, by, cy) - lo[1]) / cell_mm), int((max(ay, by, cy) - lo[1]) / cell_mm) + 1
        gx, gy = np.meshgrid(lo[0] + cell_mm * np.arange(i0, i1 + 1), lo[1] + cell_mm * np.arange(j0, j1 + 1))
        wa = ((by - cy) * (gx - cx) + (cx - bx) * (gy - cy)) / det
        wb = ((cy - ay) * (gx - cx) + (ax - cx) * (gy - cy)) / det
        wc = 1.0 - wa - wb
        inside = (wa >= -1e-9) & (wb >= -1e-9) & (wc >= -1e-9)
        z = wa * az + wb * bz + wc * cz
        block = top[j0 : j1 + 1, i0 : i1 + 1]
        block[inside] = np.maximum(block[inside], z[inside])
    reach = max(1, int(round(edge_mm / cell_mm)))
    padded = np.pad(top, reach, mode="edge")
    windows = np.lib.stride_tricks.sliding_window_view(padded, (2 * reach + 1, 2 * reach + 1))
    near_edge = (windows.max(axis=(-1, -2)) - windows.min(axis=(-1, -2))) > 0.2

    def lookup(x, y):
        i = np.clip(np.rint((np.asarray(x, float) - lo[0]) / cell_mm).astype(int), 0, nx - 1)
        j = np.clip(np.rint((np.asarray(y, float) - lo[1]) / cell_mm).astype(int), 0, ny - 1)
        return top[j, i], near_edge[j, i]

    return lookup
