"""The laser fan's first hits in every frame of a batch, and where they land in the image.

Two steps of the ray-cast truth cast the laser's fan from its origin: the search for lit points
the camera cannot see (``truth._camera_occluded``, 16 rays a column) and the step edges
(:mod:`bench.render.step_edges`, 8 rays a column). A fan of ``2m - 1`` rays evenly spread over
the fan angle holds the fan of ``m`` rays as its every other ray (``linspace(-h, h, 2m - 1)[::2]``
is ``linspace(-h, h, m)``), so one cast and one projection serve both: :func:`cast_fan` once,
:meth:`FanHits.every` for the coarser fan (~80 ms less a 49-frame batch of profile_target, the
second cast and projection it replaces, measured).
"""

from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass(frozen=True)
class FanHits:
    """The fan rays' first hits that land inside the image, frame-major in fan order.

    Attributes
    ----------
    directions : (count, 3) float64, the fan's unit directions (world)
    frames : (M,) int64, the frame of each hit
    ray : (M,) int64, the index of each hit's ray in ``directions``
    points : (M, 3) float64 world mm
    cols, rows : (M,) float64 px, the points' chief-ray image
    """

    directions: np.ndarray
    frames: np.ndarray
    ray: np.ndarray
    points: np.ndarray
    cols: np.ndarray
    rows: np.ndarray

    @property
    def count(self) -> int:
        """Rays in the fan."""
        return len(self.directions)

    def every(self, step: int) -> FanHits:
        """The hits of the fan made of every ``step``-th ray of this one (its rays renumbered)."""
        keep = self.ray % step == 0
        return FanHits(
            self.directions[::step],
            self.frames[keep],
            self.ray[keep] // step,
            self.points[keep],
            self.cols[keep],
            self.rows[keep],
        )


def cast_fan(hits, camera, plane, count: int, n_frames: int) -> FanHits:
    """Cast ``count`` fan rays from the laser's origin in each of ``n_frames`` frames.

    Parameters
    ----------
    hits : bench.render.hits.SceneHits or MovingHits holding ``n_frames`` frames
    camera : bench.model.camera_model.CameraModel
    plane : bench.render.truth.LaserPlane
    count : rays in the fan (spread evenly over its angle)
    n_frames : frames of ``hits``
    """
    W, H = camera.width, camera.height
    directions = plane.fan_directions(count)
    valid, points = hits.first_in_every_frame(plane.origin, directions, n_frames)
    index = np.flatnonzero(valid)
    points = points[valid]
    cols, rows = camera.project(points) if len(points) else (np.zeros(0), np.zeros(0))
    inside = np.isfinite(cols) & (cols > -0.5) & (cols < W - 0.5) & (rows > -0.5) & (rows < H - 0.5)
    index = index[inside]
    return FanHits(directions, index // count, index % count, points[inside], cols[inside], rows[inside])
