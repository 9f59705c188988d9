"""Ray casts for the ground truth, of one frame or of many frames of a scan in one launch.

A scan moves the riding shapes along +y between frames. Moving the meshes (``mitsuba.traverse``)
means one frame's truth per launch set: ~60 small kernels a frame, mostly launch and Python
overhead (measured: 5 ms of kernel time in a 30 ms truth). A :class:`Tracer` of many frames
instead keeps two geometry-only scenes, the static shapes and the riding shapes at rest, and
meets a ray of frame ``k`` with the riding shapes shifted by ``shifts[k]`` along +y by moving the
ray's origin by ``-shifts[k]`` (the same hit, translated back). Every frame's rays of one stage
of the truth then go out together, whatever the number of frames.

A tracer of one frame is the scene as it stands: its rays are cast unchanged, so the truth of a
single frame is what it always was, to the bit.
"""

from __future__ import annotations

import numpy as np


def _rays(origins: np.ndarray, directions: np.ndarray):
    import mitsuba as mi

    o = np.ascontiguousarray(np.broadcast_to(origins, directions.shape).T, dtype=np.float32)
    d = np.ascontiguousarray(directions.T, dtype=np.float32)
    return mi.Ray3f(mi.Point3f(o), mi.Vector3f(d))


def mesh_scene(meshes: dict[str, tuple[np.ndarray, np.ndarray]]):
    """A geometry-only Mitsuba scene of triangle meshes ``{id: ((V, 3) mm, (T, 3) int)}``."""
    import mitsuba as mi

    shapes = {}
    for name, (vertices, faces) in meshes.items():
        mesh = mi.Mesh(name, len(vertices), len(faces))
        params = mi.traverse(mesh)
        params["vertex_positions"] = mi.Float(np.asarray(vertices, dtype=np.float32).ravel())
        params["faces"] = mi.UInt32(np.asarray(faces, dtype=np.uint32).ravel())
        params.update()
        shapes[f"shape_{len(shapes)}"] = mesh
    return mi.load_dict({"type": "scene", **shapes})


class Tracer:
    """First hits and occlusion for the truth of ``n_frames`` frames.

    ``Tracer(scene)``: one frame, the scene as it stands. ``Tracer(static, riding, shifts)``
    (scenes of :func:`mesh_scene`, ``static`` may be None): frame ``k`` sees the ``riding``
    meshes shifted by ``shifts[k]`` mm along +y.
    Methods take per-ray frame indices ``frames`` ((N,) int; None: frame 0).
    """

    def __init__(self, scene, riding=None, shifts=None):
        self.scene = scene
        self.riding = riding
        self.shifts = np.zeros(1) if shifts is None else np.asarray(shifts, dtype=np.float64)

    @property
    def n_frames(self) -> int:
        return len(self.shifts)

    def _shift_of(self, frames):
        """Per-ray y shift as a Dr.Jit Float (frames: mi.UInt32 or (N,) ints)."""
        import drjit as dr
        import mitsuba as mi

        table = mi.Float(self.shifts.astype(np.float32))
        if isinstance(frames, np.ndarray):
            frames = mi.UInt32(frames.astype(np.uint32))
        return dr.gather(mi.Float, table, frames)

    def hits(self, ray, frames=None):
        """Dr.Jit first hits of ``ray``: (valid mi.Bool, p mi.Point3f, n mi.Normal3f)."""
        import drjit as dr
        import mitsuba as mi

        if self.riding is None:
            si = self.scene.ray_intersect(ray)
            return si.is_valid(), si.p, si.n
        shift = self._shift_of(np.zeros(dr.width(ray.o), dtype=np.int64) if frames is None else frames)
        offset = mi.Vector3f(0.0, shift, 0.0)
        moved = mi.Ray3f(ray.o - offset, ray.d)
        moved.maxt = ray.maxt
        b = self.riding.ray_intersect(moved)
        if self.scene is None:
            return b.is_valid(), b.p + offset, b.n
        a = self.scene.ray_intersect(ray)
        take_b = b.is_valid() & (~a.is_valid() | (b.t < a.t))
        p = dr.select(take_b, b.p + offset, a.p)
        n = dr.select(take_b, b.n, a.n)
        return a.is_valid() | b.is_valid(), p, n

    def blocked(self, ray, frames=None):
        """Dr.Jit occlusion of ``ray`` (mi.Bool)."""
        import drjit as dr
        import mitsuba as mi

        if self.riding is None:
            return self.scene.ray_test(ray)
        shift = self._shift_of(np.zeros(dr.width(ray.o), dtype=np.int64) if frames is None else frames)
        moved = mi.Ray3f(ray.o - mi.Vector3f(0.0, shift, 0.0), ray.d)
        moved.maxt = ray.maxt
        hit = self.riding.ray_test(moved)
        return hit if self.scene is None else hit | self.scene.ray_test(ray)

    def intersect(self, origins: np.ndarray, directions: np.ndarray, frames=None):
        """First hits: (valid (N,) bool, p (N,3) float64, n (N,3) float64 geometric normals).

        A hit on a riding shape comes back in its frame's coordinates with the shift added in
        float64, so ``p`` is as precise as a hit in the moved scene (float32 on the ray)."""
        if len(directions) == 0:  # Dr.Jit cannot trace an empty wavefront
            return np.zeros(0, dtype=bool), np.zeros((0, 3)), np.zeros((0, 3))
        import drjit as dr

        ray = _rays(origins, directions)
        if self.riding is None:
            valid, p, n = self.hits(ray)
            dr.eval(valid, p, n)  # one kernel for all three (each read would launch its own)
            return valid.numpy().astype(bool), p.numpy().T.astype(np.float64), n.numpy().T.astype(np.float64)
        import mitsuba as mi

        frames = np.zeros(len(directions), dtype=np.int64) if frames is None else np.asarray(frames)
        moved = mi.Ray3f(ray.o - mi.Vector3f(0.0, self._shift_of(frames), 0.0), ray.d)
        b = self.riding.ray_intersect(moved)
        if self.scene is None:
            take_b, valid, p, n = b.is_valid(), b.is_valid(), b.p, b.n
        else:
            a = self.scene.ray_intersect(ray)
            take_b = b.is_valid() & (~a.is_valid() | (b.t < a.t))
            valid = a.is_valid() | b.is_valid()
            p = dr.select(take_b, b.p, a.p)  # a riding hit still in its frame's coordinates
            n = dr.select(take_b, b.n, a.n)
        dr.eval(take_b, valid, p, n)
        p64 = p.numpy().T.astype(np.float64)
        p64[:, 1] += np.where(take_b.numpy().astype(bool), self.shifts[frames], 0.0)
        return valid.numpy().astype(bool), p64, n.numpy().T.astype(np.float64)

    def occluded(self, origins: np.ndarray, targets: np.ndarray, frames=None) -> np.ndarray:
        """True where the segment origin -> target is blocked (ends shortened by a relative epsilon)."""
        if len(targets) == 0:
            return np.zeros(0, dtype=bool)
        import mitsuba as mi

        delta = targets - origins
        dist = np.linalg.norm(delta, axis=1)
        d = delta / dist[:, None]
        eps = 1e-4 * np.maximum(dist, 1.0)
        ray = _rays(origins + d * eps[:, None], d)
        ray.maxt = mi.Float((dist - 2 * eps).astype(np.float32))
        return np.array(self.blocked(ray, frames), dtype=bool)
