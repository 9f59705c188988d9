"""The ray-cast truth of a scan's frames, cast a batch of frames at a time.

A scan used to cast each frame's truth (:func:`bench.render.truth.compute_truth`) on the scene
as the belt had moved it: ~20 small wavefronts a frame, most of their time numpy bookkeeping and
launches rather than rays. :class:`ScanTruths` casts :func:`batch_frames` frames in one call of
:func:`bench.render.truth.compute_truths` on a :class:`~bench.render.hits.MovingHits` (the riding
shapes at rest, each ray moved back by its frame's shift; the still shapes' hits of rays that are
the same in every frame cast once), when the first frame of the batch is asked for. The tables
are those of the per-frame truth (tested: the same states, rows within 1e-5 px).

A frame taken from the render cache never asks, so a resumed scan casts only what it renders.
Scenes with a shape that is not a triangle mesh, or a scan without a row band, keep the per-frame
truth on the moved scene.
"""

from __future__ import annotations

import numpy as np

#: Most frames cast together (past ~50 profile_target frames a batch gains nothing).
MAX_BATCH_FRAMES = 50
#: Coarse chief rays per batch (frames x band rows x columns): bounds the batch's memory (~100 MB
#: of float64 temporaries at this size).
RAYS_PER_BATCH = 1 << 21


def batch_frames(n_rows: float, width: int) -> int:
    """Frames per batch for a band of ``n_rows`` rows and ``width`` columns."""
    per_frame = max(1, int(n_rows) * int(width))
    return max(1, min(MAX_BATCH_FRAMES, RAYS_PER_BATCH // per_frame))


class ScanTruths:
    """Truth tables of a scan's frames, on demand.

    Parameters
    ----------
    loaded : bench.render.scene.LoadedScene
    rest_meshes : {shape id: (vertices, faces)} as loaded (``bench.metrics.scan_truth.scene_meshes``)
    riding : set of shape ids that ride the belt
    shifts : (F,) float, mm along +y of the riding shapes at each frame
    row_range : (first, last) rows holding every crossing of the scan, or None (no band)
    """

    def __init__(self, loaded, rest_meshes: dict, riding: set, shifts, row_range):
        self.loaded = loaded
        self.row_range = row_range
        self.shifts = np.asarray(shifts, dtype=np.float64)
        self.batched = row_range is not None and _all_meshes(loaded.scene, rest_meshes)
        self._tables: dict = {}
        self._hits = None
        if self.batched:
            self._still = {k: v for k, v in rest_meshes.items() if k not in riding}
            self._riding = {k: v for k, v in rest_meshes.items() if k in riding}
            self.batch = batch_frames(row_range[1] - row_range[0] + 1, loaded.camera.width)

    def table(self, k: int):
        """Frame ``k``'s :class:`~bench.model.truthtable.TruthTable`. Without batching the
        caller has moved the scene to frame ``k``; with it the scene's state does not matter."""
        from bench.render import truth

        if k in self._tables:  # cast with its batch, or peeked
            return self._tables.pop(k)
        if not self.batched:
            loaded = self.loaded
            camera, laser = loaded.camera, loaded.lasers[0]
            return truth.compute_truth(loaded.scene, camera, laser, row_range=self.row_range)
        self._cast(k)
        return self._tables.pop(k)

    def peek(self, k: int):
        """Frame ``k``'s table ahead of the scan, kept for its :meth:`table` call: the batch cast
        for it is the one a scan from frame 0 casts (frames from ``k - k % batch``), so peeking
        costs no extra rays. Without batching, the per-frame truth on the scene as the caller
        has moved it to frame ``k``, kept likewise."""
        if k not in self._tables:
            if self.batched:
                self._cast(k - k % self.batch)
            else:
                self._tables[k] = self.table(k)
        return self._tables[k]

    def _cast(self, first: int) -> None:
        """Cast the truth of the batch of frames from ``first``."""
        from bench.render import truth

        frames = np.arange(first, min(first + self.batch, len(self.shifts)))
        hits = self._moving_hits()
        hits.shifts = self.shifts[frames]
        camera, laser = self.loaded.camera, self.loaded.lasers[0]
        tables = truth.compute_truths(hits, camera, laser, len(frames), self.row_range)
        self._tables.update(zip(frames.tolist(), tables, strict=True))

    def _moving_hits(self):
        """The scan's :class:`~bench.render.hits.MovingHits`, built once: its Mitsuba scenes are
        part of every kernel it launches, so new ones per batch compiled those kernels again
        (measured on a 20k-triangle part: 2 kernels, 0.25 s a batch)."""
        if self._hits is None:
            from bench.render.hits import MovingHits

            self._hits = MovingHits(self._still, self._riding, self.shifts)
        return self._hits


def _all_meshes(scene, meshes: dict) -> bool:
    """True when every shape of ``scene`` is a triangle mesh listed in ``meshes``."""
    from bench.render.hits import all_triangle_meshes

    return all_triangle_meshes(scene) and len(scene.shapes()) == len(meshes)
