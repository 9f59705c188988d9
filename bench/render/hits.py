"""First hits of the truth's rays, in float64, from the smallest Dr.Jit kernel.

The ray-cast truth (:mod:`bench.render.truth`, :mod:`bench.render.step_edges`) casts ~20 small
batches of rays a frame (640 to 40k rays). A full ``scene.ray_intersect`` records and hashes the
whole surface-interaction computation of every shape each time (~0.6 ms a batch, most of it not
tracing), while the truth needs only where each ray meets which triangle. :class:`SceneHits`
asks Dr.Jit for the preliminary intersection alone (distance, triangle index, shape) and builds
the hit in numpy from the meshes' own vertices: the point is the ray's float64 intersection with
the hit triangle's plane, the normal that triangle's geometric normal. That is also more exact
than a float32 surface interaction (its point is rounded to ~2e-5 mm at 400 mm).

A scene with any shape that is not a triangle mesh (a ``rectangle``, a ``sphere``, an instance)
takes the full surface interaction for every ray, with the float64 plane of the hit point's
float32 position and normal: the truth's rule before this module existed.
"""

from __future__ import annotations

import numpy as np


def _points(values: np.ndarray):
    """``mi.Point3d`` of (N, 3) world points, or of one (3,) point as an opaque value (a point
    shared by every ray, the lens centre or the laser: another one compiles nothing)."""
    import drjit as dr
    import mitsuba as mi

    values = np.asarray(values, dtype=np.float64)
    if values.ndim == 1:
        return mi.Point3d(*(dr.opaque(mi.Float64, float(c)) for c in values))
    return mi.Point3d(np.ascontiguousarray(values.T))


def _ray(origins, directions: np.ndarray):
    """The float32 ray wavefront and its float64 origins and directions (``Point3d``, ``Vector3d``)."""
    import mitsuba as mi

    o, d = _points(origins), mi.Vector3d(np.ascontiguousarray(directions.T))
    return mi.Ray3f(mi.Point3f(o), mi.Vector3f(d)), o, d


def _all_triangle_meshes(scene) -> bool:
    import mitsuba as mi

    return all(isinstance(shape, mi.Mesh) for shape in scene.shapes())


class SceneHits:
    """First hits and occlusion tests in a Mitsuba scene as it stands now.

    Built once per frame (it reads the meshes' current vertex positions: build it again after
    moving a shape).

    Parameters
    ----------
    scene : mitsuba.Scene
    """

    def __init__(self, scene):
        import drjit as dr
        import mitsuba as mi

        self.scene = scene
        self.exact = _all_triangle_meshes(scene)
        if self.exact:
            # Every mesh's vertices (float64 world mm) and triangles in one Dr.Jit table; a hit's
            # triangle is row base[shape registry id] + its triangle index.
            registry = np.asarray(dr.reinterpret_array(mi.UInt32, scene.shapes_dr()).numpy(), dtype=np.int64)
            vertices, faces, first_face = [], [], []
            n_vertices = n_faces = 0
            for shape in scene.shapes():
                v = np.array(shape.vertex_positions_buffer(), dtype=np.float64).reshape(-1, 3)
                f = np.array(shape.faces_buffer(), dtype=np.int64).reshape(-1, 3)
                vertices.append(v)
                faces.append(f + n_vertices)
                first_face.append(n_faces)
                n_vertices, n_faces = n_vertices + len(v), n_faces + len(f)
            self._vertices = mi.Float64(np.concatenate(vertices).ravel())
            self._faces = mi.UInt32(np.concatenate(faces).ravel().astype(np.uint32))
            base = np.zeros(int(registry.max(initial=0)) + 1, dtype=np.uint32)
            base[registry] = first_face
            self._base = mi.UInt32(base)

    def first(self, origins: np.ndarray, directions: np.ndarray):
        """First hits: (valid (N,) bool, p (N, 3) float64 mm, n (N, 3) float64 unit geometric normals).

        ``origins`` (3,) or (N, 3), ``directions`` (N, 3) world mm (need not be unit length).
        """
        directions = np.asarray(directions, dtype=np.float64)
        n_rays = len(directions)
        if n_rays == 0:  # Dr.Jit cannot trace an empty wavefront
            return np.zeros(0, dtype=bool), np.zeros((0, 3)), np.zeros((0, 3))
        if not self.exact:
            return self._surface_interaction(origins, directions)
        import drjit as dr
        import mitsuba as mi

        ray, o, d = _ray(origins, directions)
        hit = self.scene.ray_intersect_preliminary(ray, False)
        valid = hit.is_valid()
        # The hit triangle's corners, gathered in float64 from the table.
        shape_id = dr.reinterpret_array(mi.UInt32, hit.shape)
        row = dr.gather(mi.UInt32, self._base, shape_id, valid) + hit.prim_index
        # A gather of a 3-vector type reads three consecutive entries (a triangle, a vertex).
        corner = dr.gather(mi.Vector3u, self._faces, row, valid)
        p0, p1, p2 = (dr.gather(mi.Vector3d, self._vertices, corner[k], valid) for k in range(3))
        normal = dr.normalize(dr.cross(p1 - p0, p2 - p0))
        along = dr.dot(p0 - o, normal) / dr.dot(d, normal)
        # A degenerate (zero-area) triangle has no plane: its float32 distance stands.
        along = dr.select(dr.isfinite(along), along, mi.Float64(hit.t))
        nan = mi.Vector3d(dr.nan)
        point = dr.select(valid, o + along * d, nan)
        normal = dr.select(valid, normal, nan)
        dr.eval(valid, point, normal)  # one kernel for the hit and its plane
        return valid.numpy().astype(bool), point.numpy().T, normal.numpy().T

    def _surface_interaction(self, origins, directions):
        import drjit as dr

        si = self.scene.ray_intersect(_ray(origins, directions)[0])
        valid, p, n = si.is_valid(), si.p, si.n
        dr.eval(valid, p, n)  # one kernel for all three (each read would launch its own)
        valid = valid.numpy().astype(bool)
        p = p.numpy().T.astype(np.float64)
        n = n.numpy().T.astype(np.float64)
        origins = np.broadcast_to(np.asarray(origins, dtype=np.float64), directions.shape)
        # The float64 point where the ray meets the plane of the float32 hit.
        with np.errstate(divide="ignore", invalid="ignore"):
            along = np.einsum("ij,ij->i", p - origins, n) / np.einsum("ij,ij->i", directions, n)
        point = np.where(valid[:, None], origins + along[:, None] * directions, np.nan)
        return valid, point, np.where(valid[:, None], n, np.nan)

    def occluded(self, origins: np.ndarray, targets: np.ndarray) -> np.ndarray:
        """(N,) bool: True where the segment origin -> target is blocked (ends shortened by a
        relative epsilon, so the surfaces the segment starts or ends on do not count).

        ``origins`` (N, 3), ``targets`` (N, 3) or (3,) world mm; the segments are built in Dr.Jit.
        """
        if len(origins) == 0:
            return np.zeros(0, dtype=bool)
        import drjit as dr
        import mitsuba as mi

        # In float64, then rounded to the float32 ray (as the hits' points are float64).
        start, end = _points(origins), _points(targets)
        delta = end - start
        dist = dr.norm(delta)
        d = delta / dist
        eps = 1e-4 * dr.maximum(dist, 1.0)
        ray = mi.Ray3f(mi.Point3f(start + d * eps), mi.Vector3f(d))
        ray.maxt = mi.Float(dist - 2 * eps)
        return self.scene.ray_test(ray).numpy().astype(bool)
