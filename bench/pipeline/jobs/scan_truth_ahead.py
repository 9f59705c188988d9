"""A scan's ground truth, cast in chunks of frames ahead of the renders that need it.

The windowed render of a frame (``bench.render.radiance.render_windowed``) needs the frame's truth
first. Cast frame by frame in the moved scene, the truth is ~60 small launches a frame; cast from
the meshes at rest with shifted rays (``bench.render.ray_cast``), a chunk of frames is one launch
per stage, and it needs no mesh of the rendered scene moved, so it runs on a thread of its own
while the frames before it render.
"""

from __future__ import annotations

import time

#: Frames whose truth is ray-cast together (``bench.render.ray_cast``): 25 frames of a 640-column
#: band of 66 rows are ~1M coarse rays, one launch per stage of the truth.
TRUTH_CHUNK_FRAMES = 25


def truth_ahead(loaded, rest_meshes: dict, riding: set, row_range, shifts: list[float]):
    """``(truth_of, pool)``: ``truth_of(k)`` is the truth of frame ``k`` (riding shapes shifted by
    ``shifts[k]``), cast :data:`TRUTH_CHUNK_FRAMES` frames at a time from the meshes at rest, on
    a thread of its own one chunk ahead of the frame asked for (no mesh of the rendered scene
    moves for it, so it overlaps the renders). None when the scene has a shape that is not a
    triangle mesh (its frames are then cast one by one in the moved scene)."""
    if len(loaded.scene.shapes()) != len(rest_meshes):
        return None
    from concurrent.futures import ThreadPoolExecutor

    from bench.render import truth
    from bench.render.ray_cast import Tracer, mesh_scene

    static = {name: m for name, m in rest_meshes.items() if name not in riding}
    static_scene = mesh_scene(static) if static else None
    riding_scene = mesh_scene({name: m for name, m in rest_meshes.items() if name in riding})
    pool = ThreadPoolExecutor(max_workers=1)
    chunks: dict[int, object] = {}
    n_chunks = -(-len(shifts) // TRUTH_CHUNK_FRAMES)

    def cast(j: int) -> list:
        t0 = time.perf_counter()
        ks = range(j * TRUTH_CHUNK_FRAMES, min((j + 1) * TRUTH_CHUNK_FRAMES, len(shifts)))
        tracer = Tracer(static_scene, riding_scene, [shifts[k] for k in ks])
        tables = truth.truth_of_frames(tracer, loaded.camera, loaded.lasers[0], row_range)
        truth_of.cast_s += time.perf_counter() - t0
        return tables

    def truth_of(k: int):
        j = k // TRUTH_CHUNK_FRAMES
        for ahead in (j, j + 1):
            if ahead < n_chunks and ahead not in chunks:
                chunks[ahead] = pool.submit(cast, ahead)
        for old in [c for c in chunks if c < j]:  # chunks are asked for in frame order
            del chunks[old]
        return chunks[j].result()[k - j * TRUTH_CHUNK_FRAMES]

    truth_of.cast_s = 0.0  # seconds spent casting, on the truth's thread
    return truth_of, pool
