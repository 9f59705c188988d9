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

:class:`MovingHits` answers the same questions for many frames of a scan at once: every ray
carries its frame, the shapes that ride the belt are intersected at rest with the ray moved back
by that frame's shift (a translation along y moves a shape by what it moves the ray the other
way), the still shapes as they are, and the nearer hit is kept. So the truth of 50 frames is one
wavefront per step instead of 50 small ones (:func:`bench.render.truth.compute_truths`).
"""

from __future__ import annotations

import numpy as np

#: Byte alignment of the numpy buffers handed to Dr.Jit. Dr.Jit reads a numpy array's memory
#: where it lies and compiles an unaligned load for a buffer not aligned to its vector width, so
#: the same kernel has a second form whose use depends on where numpy's allocator put an input:
#: a fresh ~0.6 s compile at random in a scan (measured on the step-edge kernel). 128 bytes is a
#: 16-lane vector of float64, the widest the LLVM backend uses.
JIT_ALIGNMENT = 128


def jit_array(kind, values, dtype):
    """A Dr.Jit ``kind`` (``mi.Float64``, ``mi.UInt32``, …) of the 1-D ``values`` as ``dtype``,
    read from a buffer aligned to :data:`JIT_ALIGNMENT` bytes (a copy when ``values`` is not)."""
    values = np.asarray(values, dtype=dtype)
    if values.ctypes.data % JIT_ALIGNMENT or not values.flags.c_contiguous:
        raw = np.empty(values.nbytes + JIT_ALIGNMENT, dtype=np.uint8)
        start = -raw.ctypes.data % JIT_ALIGNMENT
        aligned = raw[start : start + values.nbytes].view(values.dtype)
        aligned[:] = values.ravel()
        values = aligned
    return kind(values)


def _columns(kind, values: np.ndarray):
    """A Dr.Jit 3-vector ``kind`` of (N, 3) values, component by component.

    Converting the (3, N) array whole makes a kernel that holds N (its rows' offsets) and so is
    compiled again for every new ray count (~60 ms with the hit that consumes it, measured);
    three contiguous columns are copied, and the kernels that use them are the same for any N.
    """
    import mitsuba as mi

    return kind(*(jit_array(mi.Float64, values[:, i], np.float64) for i in range(3)))


def _rows(vector) -> np.ndarray:
    """(N, 3) float64 of an evaluated Dr.Jit 3-vector, component by component (see :func:`_columns`)."""
    return np.stack([np.asarray(vector[i].numpy(), dtype=np.float64) for i in range(3)], axis=1)


def _points(values: np.ndarray):
    """``mi.Point3d`` of (N, 3) world points, or of one (3,) point as an opaque value (a point
    shared by every ray, the lens centre or the laser: another one compiles nothing)."""
    import drjit as dr
    import mitsuba as mi

    values = np.asarray(values, dtype=np.float64)
    if values.ndim == 1:
        return mi.Point3d(*(dr.opaque(mi.Float64, float(c)) for c in values))
    return _columns(mi.Point3d, values)


def _rays(origins, directions: np.ndarray):
    """The float64 origins and directions of a ray wavefront (``Point3d``, ``Vector3d``)."""
    import mitsuba as mi

    return _points(origins), _columns(mi.Vector3d, np.asarray(directions))


def all_triangle_meshes(scene) -> bool:
    """True when every shape of ``scene`` is a triangle mesh (the exact hits need its triangles)."""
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
        self.exact = all_triangle_meshes(scene)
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

    def first(self, origins: np.ndarray, directions: np.ndarray, frames=None):
        """First hits: (valid (N,) bool, p (N, 3) float64 mm, n (N, 3) float64 unit geometric normals).

        ``origins`` (3,) or (N, 3), ``directions`` (N, 3) world mm (need not be unit length);
        ``frames`` is ignored (one still scene: the interface :class:`MovingHits` shares).
        """
        return _evaluated_hits(self, origins, directions, frames)

    def plane_hit(self, o, d, frames=None):
        """Dr.Jit, not evaluated: ``(valid, point, normal)`` of the rays ``o`` (``Point3d``) +
        t ``d`` (``Vector3d``): the float64 point on the plane of the hit triangle (of the
        float32 surface interaction in a scene that is not all triangle meshes), NaN where the
        ray escapes. ``frames`` is ignored, as in :meth:`first`."""
        import drjit as dr
        import mitsuba as mi

        if not self.exact:
            return self._surface_plane_hit(o, d)
        hit = self.scene.ray_intersect_preliminary(mi.Ray3f(mi.Point3f(o), mi.Vector3f(d)), False)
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
        return valid, dr.select(valid, o + along * d, nan), dr.select(valid, normal, nan)

    def _surface_plane_hit(self, o, d):
        """:meth:`plane_hit` from the full surface interaction: the float64 point where the ray
        meets the plane of the float32 hit point and normal."""
        import drjit as dr
        import mitsuba as mi

        si = self.scene.ray_intersect(mi.Ray3f(mi.Point3f(o), mi.Vector3f(d)))
        valid, normal = si.is_valid(), mi.Vector3d(si.n)
        along = dr.dot(mi.Point3d(si.p) - o, normal) / dr.dot(d, normal)
        nan = mi.Vector3d(dr.nan)
        return valid, dr.select(valid, o + along * d, nan), dr.select(valid, normal, nan)

    def first_distance(self, ray, frames=None):
        """Dr.Jit ``Float``: the distance along each ray of ``ray`` (``mi.Ray3f``) to its first hit,
        infinite where it escapes (not evaluated); ``frames`` is ignored, as in :meth:`first`."""
        import drjit as dr

        hit = self.scene.ray_intersect_preliminary(ray, True)  # coherent: neighbouring chief rays
        return dr.select(hit.is_valid(), hit.t, dr.inf)

    def first_in_every_frame(self, origin: np.ndarray, directions: np.ndarray, n_frames: int = 1):
        """``(valid, point)`` of :meth:`first` (no normals: no caller needs them) for the same
        rays (one ``origin`` (3,), ``directions`` (N, 3)) in each of ``n_frames`` frames,
        frame-major ((F * N,) and (F * N, 3)); a still scene answers alike."""
        valid, point, _ = self.first(origin, directions)
        return np.tile(valid, n_frames), np.tile(point, (n_frames, 1))

    def distance_in_every_frame(self, ray, n_frames: int = 1):
        """:meth:`first_distance` of the same rays ``ray`` (N lanes) in each of ``n_frames``
        frames, frame-major (F * N lanes, Dr.Jit, not evaluated)."""
        import drjit as dr
        import mitsuba as mi

        t = self.first_distance(ray)
        if n_frames == 1:
            return t
        dr.eval(t)
        return dr.gather(mi.Float, t, dr.arange(mi.UInt32, n_frames * dr.width(t)) % dr.width(t))

    def occluded(self, origins: np.ndarray, targets: np.ndarray, frames=None) -> np.ndarray:
        """(N,) bool: True where the segment origin -> target is blocked (ends shortened by a
        relative epsilon, so the surfaces the segment starts or ends on do not count).

        ``origins`` (N, 3), ``targets`` (N, 3) or (3,) world mm; the segments are built in Dr.Jit.
        ``frames`` is ignored, as in :meth:`first`.
        """
        return _evaluated_blocked(self, origins, targets, frames)

    def blocked(self, start, end, frames=None):
        """Dr.Jit, not evaluated: ``Bool``, True where the segment ``start`` -> ``end``
        (``Point3d``) is blocked, its ends shortened as in :meth:`occluded`. ``frames`` is
        ignored, as in :meth:`first`."""
        import drjit as dr
        import mitsuba as mi

        # In float64, then rounded to the float32 ray (as the hits' points are float64).
        delta = end - start
        dist = dr.norm(delta)
        d = delta / dist
        eps = 1e-4 * dr.maximum(dist, 1.0)
        ray = mi.Ray3f(mi.Point3f(start + d * eps), mi.Vector3f(d))
        ray.maxt = mi.Float(dist - 2 * eps)
        return self.scene.ray_test(ray)


def _evaluated_hits(hits, origins, directions, frames):
    """``hits.first``: the Dr.Jit :meth:`plane_hit` of a numpy ray wavefront, in one kernel."""
    directions = np.asarray(directions, dtype=np.float64)
    if len(directions) == 0:  # Dr.Jit cannot trace an empty wavefront
        return np.zeros(0, dtype=bool), np.zeros((0, 3)), np.zeros((0, 3))
    import drjit as dr

    valid, point, normal = hits.plane_hit(*_rays(origins, directions), frames)
    dr.eval(valid, point, normal)  # one kernel for the hit and its plane
    return valid.numpy().astype(bool), _rows(point), _rows(normal)


def _evaluated_blocked(hits, origins, targets, frames):
    """``hits.occluded``: the Dr.Jit :meth:`blocked` of numpy segments, as a bool array."""
    if len(origins) == 0:
        return np.zeros(0, dtype=bool)
    return hits.blocked(_points(origins), _points(targets), frames).numpy().astype(bool)


def _nearer(o, d, found, candidate):
    """Dr.Jit ``(valid, point, ...)``: lane by lane the nearer along ``d`` from ``o`` of two hits
    ``found`` and ``candidate`` (each ``(valid, point)`` and any further per-hit values, e.g.
    the normal; a tie keeps ``found``)."""
    import drjit as dr

    valid, point, *more = found
    hit, p, *candidate_more = candidate
    nearer = hit & (~valid | (dr.dot(p - o, d) < dr.dot(point - o, d)))
    chosen = (dr.select(nearer, c, f) for c, f in zip(candidate_more, more, strict=True))
    return (valid | nearer, dr.select(nearer, p, point), *chosen)


def mesh_scene(meshes: dict):
    """A Mitsuba scene of bare triangle meshes (no BSDF, emitter or sensor: geometry for hit
    queries), from ``{name: ((V, 3) vertices mm, (T, 3) faces)}``."""
    import mitsuba as mi

    shapes = {}
    for i, (name, (vertices, faces)) in enumerate(meshes.items()):
        mesh = mi.Mesh(str(name), len(vertices), len(faces))
        params = mi.traverse(mesh)
        params["vertex_positions"] = mi.Float(np.asarray(vertices, dtype=np.float32).ravel())
        params["faces"] = mi.UInt32(np.asarray(faces, dtype=np.uint32).ravel())
        params.update()
        shapes[f"mesh_{i}"] = mesh
    return mi.load_dict({"type": "scene", **shapes})


class MovingHits:
    """First hits and occlusion tests at many frames of a scan in one wavefront.

    Frame ``k`` is the scene with every riding shape moved by ``shifts[k]`` mm along +y and the
    still ones where they are. Every query takes ``frames`` (the frame of each ray or segment);
    the answers are those a :class:`SceneHits` of that frame's scene gives (the same float64
    points, from the same float32 triangles at rest).

    Parameters
    ----------
    still, riding : {name: ((V, 3) float64 vertices mm, (T, 3) int faces)}, the meshes at rest
        (``bench.metrics.scan_truth.scene_meshes``); either may be empty.
    shifts : (F,) float, mm along +y of the riding shapes at each frame
    """

    exact = True

    def __init__(self, still: dict, riding: dict, shifts):
        self.still = SceneHits(mesh_scene(still)) if still else None
        self.riding = SceneHits(mesh_scene(riding)) if riding else None
        self.shifts = np.asarray(shifts, dtype=np.float64)

    def _offsets(self, frames):
        """Dr.Jit ``Vector3d``: how far frame ``frames[i]`` (numpy or Dr.Jit ``UInt32``) has moved
        the riding shapes."""
        import drjit as dr
        import mitsuba as mi

        index = frames if isinstance(frames, mi.UInt32) else jit_array(mi.UInt32, frames, np.uint32)
        return mi.Vector3d(0.0, dr.gather(mi.Float64, mi.Float64(self.shifts), index), 0.0)

    def first(self, origins: np.ndarray, directions: np.ndarray, frames):
        """As :meth:`SceneHits.first`, ray ``i`` in frame ``frames[i]``: both scenes in one kernel."""
        return _evaluated_hits(self, origins, directions, frames)

    def plane_hit(self, o, d, frames):
        """As :meth:`SceneHits.plane_hit` (Dr.Jit, not evaluated), ray ``i`` in frame
        ``frames[i]`` (numpy or Dr.Jit ``UInt32``): the nearer of the still and riding hits."""
        import drjit as dr
        import mitsuba as mi

        found = (mi.Bool(False), mi.Vector3d(dr.nan), mi.Vector3d(dr.nan))
        if self.still is not None:
            found = _nearer(o, d, found, self.still.plane_hit(o, d))
        if self.riding is not None:
            found = _nearer(o, d, found, self._riding_hit(o, d, self._offsets(frames)))
        return found

    def _riding_hit(self, o, d, offset):
        """Dr.Jit ``(valid, point, normal)`` of the rays in the riding scene moved by ``offset``
        (``Vector3d``): cast at rest with the ray moved back, the hit moved forward again."""
        hit, p, n = self.riding.plane_hit(o - offset, d)
        return hit, p + offset, n

    def first_in_every_frame(self, origin: np.ndarray, directions: np.ndarray, n_frames: int):
        """As :meth:`SceneHits.first_in_every_frame`: the still scene is cast once (its hits are
        the same in every frame), the riding one in every frame, in one more kernel."""
        directions = np.asarray(directions, dtype=np.float64)
        n_rays = len(directions)
        if n_rays == 0 or self.still is None:
            frames = np.repeat(np.arange(n_frames), n_rays)
            return self.first(origin, np.tile(directions, (n_frames, 1)), frames)[:2]
        import drjit as dr
        import mitsuba as mi

        o, d = _rays(origin, directions)  # one origin: the same Point3d on every lane
        valid, point, _ = self.still.plane_hit(o, d)
        dr.eval(valid, point)
        lane = dr.arange(mi.UInt32, n_frames * n_rays)
        ray_index = lane % n_rays
        found = (dr.gather(mi.Bool, valid, ray_index), dr.gather(mi.Vector3d, point, ray_index))
        if self.riding is not None:
            d_all = dr.gather(mi.Vector3d, d, ray_index)
            riding = self._riding_hit(o, d_all, self._offsets(lane // n_rays))[:2]
            found = _nearer(o, d_all, found, riding)
        dr.eval(*found)
        return found[0].numpy().astype(bool), _rows(found[1])

    def distance_in_every_frame(self, ray, n_frames: int):
        """As :meth:`SceneHits.distance_in_every_frame` for rays sharing one origin: the still
        scene cast once, the riding one with every frame's rays moved back by its shift."""
        import drjit as dr
        import mitsuba as mi

        n_rays = dr.width(ray.d)
        lane = dr.arange(mi.UInt32, n_frames * n_rays)
        ray_index = lane % n_rays
        t = mi.Float(dr.inf)
        if self.still is not None:
            t = self.still.distance_in_every_frame(ray, n_frames)
        if self.riding is not None:
            dr.eval(ray.d)
            d = dr.gather(mi.Vector3f, ray.d, ray_index)
            moved = mi.Ray3f(ray.o - mi.Vector3f(self._offsets(lane // n_rays)), d)
            t = dr.minimum(t, self.riding.first_distance(moved))
        return t

    def occluded(self, origins: np.ndarray, targets: np.ndarray, frames) -> np.ndarray:
        """As :meth:`SceneHits.occluded`, segment ``i`` in frame ``frames[i]``: one kernel."""
        return _evaluated_blocked(self, origins, targets, frames)

    def blocked(self, start, end, frames):
        """As :meth:`SceneHits.blocked` (Dr.Jit, not evaluated), segment ``i`` in frame
        ``frames[i]``: blocked in the still scene or in the riding one moved to that frame."""
        import mitsuba as mi

        blocked = mi.Bool(False)
        if self.still is not None:
            blocked |= self.still.blocked(start, end)
        if self.riding is not None:
            offset = self._offsets(frames)
            blocked |= self.riding.blocked(start - offset, end - offset)
        return blocked
