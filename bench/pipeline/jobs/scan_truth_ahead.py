"""A scan's ground truth, cast in chunks of frames before the renders that need it.

The windowed render of a frame (``bench.render.radiance.render_windowed``) needs the frame's truth
first. Cast frame by frame in the moved scene, the truth is ~60 small launches a frame; cast from
the meshes at rest with shifted rays (``bench.render.ray_cast``), a chunk of frames is one launch
per stage and needs no mesh moved.

Measured (``laserbench perf``, ``results/perf/perf.md``): the batched truth of profile_target costs
0.5-0.8 of the frame-by-frame truth; most of what is left is numpy work per ray, which batching
does not remove. Casting the next chunk on a thread of its own while the frames render was tried
and gave nothing on 2 cores (the render then ran slower by what the truth saved), so it is cast in
line.
"""

from __future__ import annotations

import time

#: Frames whose truth is ray-cast together (``bench.render.ray_cast``): 25 frames of a 640-column
#: band of 66 rows are ~1M coarse rays, one launch per stage of the truth.
TRUTH_CHUNK_FRAMES = 25


def truth_ahead(loaded, rest_meshes: dict, riding: set, row_range, shifts: list[float]):
    """``truth_of(k)``: the truth of frame ``k`` (riding shapes shifted by ``shifts[k]`` mm along
    +y), cast :data:`TRUTH_CHUNK_FRAMES` frames at a time from the meshes at rest when frame ``k``
    is first asked for (frames are asked for in order); ``truth_of.cast_s`` adds up the casting
    time. None when the scene has a shape that is not a triangle mesh (its frames are then cast
    one by one in the moved scene)."""
    if len(loaded.scene.shapes()) != len(rest_meshes):
        return None
    from bench.render import truth
    from bench.render.ray_cast import Tracer, mesh_scene

    static = {name: m for name, m in rest_meshes.items() if name not in riding}
    static_scene = mesh_scene(static) if static else None
    riding_scene = mesh_scene({name: m for name, m in rest_meshes.items() if name in riding})
    chunk: dict[int, object] = {}

    def truth_of(k: int):
        if k not in chunk:
            t0 = time.perf_counter()
            chunk.clear()
            ks = range(k, min(k + TRUTH_CHUNK_FRAMES, len(shifts)))
            tracer = Tracer(static_scene, riding_scene, [shifts[j] for j in ks])
            tables = truth.truth_of_frames(tracer, loaded.camera, loaded.lasers[0], row_range)
            chunk.update(zip(ks, tables, strict=True))
            truth_of.cast_s += time.perf_counter() - t0
        return chunk[k]

    truth_of.cast_s = 0.0
    return truth_of
