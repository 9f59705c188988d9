"""What a scan's truth says beyond heights: per-pixel states and the cloud's distance to the meshes.

``pixel_state`` reduces a frame's truth table to one state per column (the order of
:data:`STATE_ORDER` decides for a column with several crossings), ``truth_states`` counts them over
a scan, and ``cloud_to_mesh`` measures how far each measured point lies from the true surface of
the moved meshes (exact point-to-triangle distances; see the function).
"""

from __future__ import annotations

import functools
import itertools
import math

import numpy as np

#: A column with crossings in several states counts as the first of these.
STATE_ORDER = ("edge", "valid", "laser_shadow", "camera_occluded", "no_target")
#: Meshes are split into triangles no longer than this (mm) before the nearest-triangle search.
MAX_EDGE_MM = 4.0


def frame_truth(table, width: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per column of one frame: (height (W,) mm NaN where none, edge (W,) bool, state index (W,)).

    The height is the highest crossing the centre plane sees lit (``valid``, or ``edge`` where the
    centre plane's crossing is valid); the state index points into :data:`STATE_ORDER`.
    """
    height = np.full(width, np.nan)
    seen = ((table.state == "valid") | (table.state == "edge")) & np.isfinite(table.height_mm)
    np.fmax.at(height, table.cols[seen], table.height_mm[seen])
    state = np.full(width, len(STATE_ORDER) - 1)
    for index in range(len(STATE_ORDER) - 1, -1, -1):
        hit = table.state == STATE_ORDER[index]
        state[table.cols[hit]] = np.minimum(state[table.cols[hit]], index)
    edge = state == 0
    return height, edge, state


def truth_states(states: np.ndarray) -> dict[str, int]:
    """Pixel counts per state over a scan, from (F, W) state indices."""
    counts = np.bincount(np.asarray(states).ravel(), minlength=len(STATE_ORDER))
    return {name: int(counts[i]) for i, name in enumerate(STATE_ORDER)}


def scene_meshes(params) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """{shape id: ((V, 3) float64 vertices, (T, 3) int64 faces)} of every mesh in a
    ``mitsuba.traverse`` of the scene, as loaded (before any scan motion)."""
    out = {}
    for key in params.keys():
        if key.endswith(".vertex_positions"):
            name = key[: -len(".vertex_positions")]
            if name + ".faces" not in params.keys():
                continue
            faces = params[name + ".faces"]
            out[name] = (
                np.array(params[key], dtype=np.float64).reshape(-1, 3),
                np.array(faces, dtype=np.int64).reshape(-1, 3),
            )
    return out


@functools.cache
def _pair_distance_kernel():
    """numba kernel: distance of point ``q[i]`` to triangle ``tri[i]`` for every pair (mm).

    Ericson, Real-Time Collision Detection (2005), 5.1.5: the closest point is found from the
    barycentric region of the projection. numba, because numpy's masked form of it (trimesh's
    ``closest_point``) took 40 s for one scan's 10^6 candidate pairs.
    """
    import numba

    @numba.njit(cache=True, fastmath=False)
    def kernel(a, b, c, q):  # pragma: no cover - compiled
        n = q.shape[0]
        out = np.empty(n)
        for i in range(n):
            ab = b[i] - a[i]
            ac = c[i] - a[i]
            ap = q[i] - a[i]
            d1 = ab @ ap
            d2 = ac @ ap
            if d1 <= 0.0 and d2 <= 0.0:
                p = a[i]
            else:
                bp = q[i] - b[i]
                d3 = ab @ bp
                d4 = ac @ bp
                vc = d1 * d4 - d3 * d2
                cp = q[i] - c[i]
                d5 = ab @ cp
                d6 = ac @ cp
                vb = d5 * d2 - d1 * d6
                va = d3 * d6 - d5 * d4
                if d3 >= 0.0 and d4 <= d3:
                    p = b[i]
                elif vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
                    p = a[i] + ab * (d1 / (d1 - d3))
                elif d6 >= 0.0 and d5 <= d6:
                    p = c[i]
                elif vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
                    p = a[i] + ac * (d2 / (d2 - d6))
                elif va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
                    p = b[i] + (c[i] - b[i]) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)))
                else:
                    denom = 1.0 / (va + vb + vc)
                    p = a[i] + ab * (vb * denom) + ac * (vc * denom)
            e = q[i] - p
            out[i] = np.sqrt(e @ e)
        return out

    return kernel


class _NearestTriangle:
    """Exact distance from points to a triangle soup.

    Triangles are subdivided to at most :data:`MAX_EDGE_MM`. For each point the triangle of the
    nearest centroid gives an upper bound ``d``; the true nearest triangle's centroid lies within
    ``d + r_max`` of the point (``r_max`` the largest centroid-to-vertex distance), so every
    centroid within that radius is examined and the smallest distance is exact.
    """

    def __init__(self, meshes: list[tuple[np.ndarray, np.ndarray]]):
        import trimesh
        from scipy.spatial import cKDTree

        tris = []
        for vertices, faces in meshes:
            v, f = trimesh.remesh.subdivide_to_size(vertices, faces, max_edge=MAX_EDGE_MM, max_iter=20)
            tris.append(v[f])
        self.triangles = np.ascontiguousarray(np.concatenate(tris) if tris else np.zeros((0, 3, 3)))
        centroids = self.triangles.mean(axis=1)
        self.r_max = float(np.linalg.norm(self.triangles - centroids[:, None], axis=2).max(initial=0.0))
        self.tree = cKDTree(centroids)

    def _pairs(self, tri: np.ndarray, q: np.ndarray) -> np.ndarray:
        t = self.triangles[tri]
        return _pair_distance_kernel()(
            np.ascontiguousarray(t[:, 0]), np.ascontiguousarray(t[:, 1]), np.ascontiguousarray(t[:, 2]), q
        )

    def distance(self, points: np.ndarray) -> np.ndarray:
        """(N,) float64 distances (mm) of (N, 3) points to the nearest triangle."""
        points = np.ascontiguousarray(points, dtype=np.float64)
        if not len(points) or not len(self.triangles):
            return np.full(len(points), np.inf)
        _, nearest = self.tree.query(points, k=1)
        d = self._pairs(nearest, points)
        lists = self.tree.query_ball_point(points, d + self.r_max)
        counts = np.fromiter((len(x) for x in lists), dtype=np.int64, count=len(lists))
        owner = np.repeat(np.arange(len(points)), counts)
        tri = np.fromiter(itertools.chain.from_iterable(lists), dtype=np.int64, count=int(counts.sum()))
        np.minimum.at(d, owner, self._pairs(tri, points[owner]))
        return d


def cloud_to_mesh(
    points_by_frame: np.ndarray,
    shifts_mm: np.ndarray,
    static: list[tuple[np.ndarray, np.ndarray]],
    riding: list[tuple[np.ndarray, np.ndarray]],
) -> dict[str, float | int]:
    """Distance of each measured point to the true surface of the meshes where they were.

    Parameters
    ----------
    points_by_frame : (F, W, 3) float64, world mm, NaN where nothing was measured
        The measured points of each frame, in the world frame of that frame.
    shifts_mm : (F,) float64
        The riding meshes' y shift at each frame (mm).
    static, riding : lists of ((V, 3) vertices, (T, 3) faces) at rest
        Meshes that stay (the belt) and meshes that ride the belt.

    Returns
    -------
    dict: ``mean``, ``p95``, ``max`` (mm; NaN without points), ``points`` (count).
    """
    valid = np.isfinite(points_by_frame).all(axis=2)
    frames = np.nonzero(valid)[0]
    pts = points_by_frame[valid]
    d = np.full(len(pts), np.inf)
    if len(pts) and static:
        d = np.minimum(d, _NearestTriangle(static).distance(pts))
    if len(pts) and riding:
        # Back into the riding meshes' rest frame: subtract the frame's shift along y.
        rest = pts - np.column_stack([np.zeros(len(pts)), shifts_mm[frames], np.zeros(len(pts))])
        d = np.minimum(d, _NearestTriangle(riding).distance(rest))
    if not len(pts):
        return {"mean": math.nan, "p95": math.nan, "max": math.nan, "points": 0}
    return {
        "mean": float(d.mean()),
        "p95": float(np.percentile(d, 95)),
        "max": float(d.max()),
        "points": int(len(pts)),
    }
