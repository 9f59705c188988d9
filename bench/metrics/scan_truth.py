"""What a scan's truth says beyond heights: per-pixel states and the cloud's distance to the meshes.

``pixel_state`` reduces a frame's truth table to one state per column (the order of
:data:`STATE_ORDER` decides for a column with several crossings), ``truth_states`` counts them over
a scan, and ``cloud_to_mesh`` measures how far each measured point lies from the true surface of
the moved meshes (exact point-to-triangle distances; see the function).
"""

from __future__ import annotations

import math

import numpy as np

#: A column with crossings in several states counts as the first of these.
STATE_ORDER = ("edge", "valid", "laser_shadow", "camera_occluded", "no_target")
#: Triangles per node of the nearest-triangle search: neighbours in a KD-tree's leaf order, so a
#: node's bounding box is small and a point skips most nodes with one box test.
NODE_TRIANGLES = 32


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


def truth_rows(table, width: int, heights: np.ndarray) -> np.ndarray:
    """(W,) float64 true subpixel row of each column's chosen crossing (the one
    :func:`frame_truth` took its height from), NaN where the column has none."""
    rows = np.full(width, np.nan)
    h = np.asarray(heights, dtype=np.float64)
    seen = ((table.state == "valid") | (table.state == "edge")) & np.isfinite(table.height_mm)
    chosen = seen & (table.height_mm == h[table.cols])
    rows[table.cols[chosen]] = table.rows[chosen]
    return rows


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


class _NearestTriangle:
    """Exact distance from points to a triangle soup.

    Triangles are kept as they are, ordered as the leaves of a KD-tree over their centroids and
    grouped into nodes of :data:`NODE_TRIANGLES` with one bounding box each. A point's distance to
    the triangle of its nearest centroid is an upper bound; every node and triangle whose box is
    nearer than the best distance so far is then examined (a box is never farther than what it
    holds), so the smallest distance is exact. Replaced a ball search over centroids of meshes
    subdivided to 20 mm: long thin triangles (a tessellated arc extruded across the belt) became
    44 k slivers, ~900 candidates a point, 54 ms of every scan frame.
    """

    def __init__(self, meshes: list[tuple[np.ndarray, np.ndarray]]):
        from scipy.spatial import cKDTree

        tris = [np.asarray(v, dtype=np.float64)[np.asarray(f, dtype=np.int64)] for v, f in meshes]
        triangles = np.concatenate(tris) if tris else np.zeros((0, 3, 3))
        self.triangles = triangles
        if not len(triangles):
            return
        # One tree: its leaf order sorts the triangles into nodes, and it finds each point's
        # nearest centroid (an index of the input order, mapped to the sorted one by ``rank``).
        self.centroids = cKDTree(triangles.mean(axis=1), leafsize=NODE_TRIANGLES)
        order = self.centroids.indices
        self.rank = np.empty_like(order)
        self.rank[order] = np.arange(len(order))
        self.triangles = np.ascontiguousarray(triangles[order])
        self.lo = np.ascontiguousarray(self.triangles.min(axis=1))
        self.hi = np.ascontiguousarray(self.triangles.max(axis=1))
        starts = np.arange(0, len(self.triangles), NODE_TRIANGLES)
        self.node_lo = np.ascontiguousarray(np.minimum.reduceat(self.lo, starts))
        self.node_hi = np.ascontiguousarray(np.maximum.reduceat(self.hi, starts))

    def distance(self, points: np.ndarray) -> np.ndarray:
        """(N,) float64 distances (mm) of (N, 3) points to the nearest triangle."""
        from bench.metrics.triangle_distance import nearest_distances, pair_distances

        points = np.ascontiguousarray(points, dtype=np.float64)
        if not len(points) or not len(self.triangles):
            return np.full(len(points), np.inf)
        _, nearest = self.centroids.query(points, k=1)
        bound = pair_distances(
            self.triangles, points, self.rank[nearest].astype(np.int64), np.arange(len(points))
        )
        return nearest_distances(
            self.triangles, self.lo, self.hi, self.node_lo, self.node_hi, NODE_TRIANGLES, points, bound
        )


class CloudToMesh:
    """Distances of measured points to the true surface, gathered frame by frame.

    The trees are built once (:class:`_NearestTriangle` per mesh); :meth:`add` takes one frame's
    points, so a scan can measure each frame while the next one renders.

    Parameters
    ----------
    static, riding : lists of ((V, 3) vertices, (T, 3) faces) at rest
        Meshes that stay (the belt) and meshes that ride the belt.
    """

    def __init__(self, static: list, riding: list):
        self.meshes = [(_NearestTriangle([m]), m[0].min(axis=0), m[0].max(axis=0), False) for m in static]
        self.meshes += [(_NearestTriangle([m]), m[0].min(axis=0), m[0].max(axis=0), True) for m in riding]
        self.distances: list[np.ndarray] = []

    def add(self, points: np.ndarray, shift_mm: float) -> None:
        """One frame's (N, 3) world points, mm (NaN rows are skipped); the riding meshes are
        ``shift_mm`` along y from their rest position in that frame."""
        pts = points[np.isfinite(points).all(axis=1)]
        if not len(pts):
            return
        rest = pts - np.array([0.0, shift_mm, 0.0])
        d = np.full(len(pts), np.inf)
        for tree, lo, hi, rides in self.meshes:
            frame_points = rest if rides else pts
            # Only points that could be nearer this mesh than to what they have (bounding box test).
            gap = np.linalg.norm(np.maximum(np.maximum(lo - frame_points, frame_points - hi), 0.0), axis=1)
            near = np.nonzero(gap < d)[0]
            if near.size:
                d[near] = np.minimum(d[near], tree.distance(frame_points[near]))
        self.distances.append(d)

    def summary(self) -> dict[str, float | int]:
        """``mean``, ``p95``, ``max`` (mm; NaN without points) and ``points`` (count)."""
        d = np.concatenate(self.distances) if self.distances else np.zeros(0)
        if not len(d):
            return {"mean": math.nan, "p95": math.nan, "max": math.nan, "points": 0}
        return {
            "mean": float(d.mean()),
            "p95": float(np.percentile(d, 95)),
            "max": float(d.max()),
            "points": int(len(d)),
        }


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
    c2m = CloudToMesh(static, riding)
    for frame_points, shift in zip(points_by_frame, shifts_mm, strict=True):
        c2m.add(frame_points, float(shift))
    return c2m.summary()
