"""Step edges: columns where the laser sheet's 1/e² width straddles a depth discontinuity.

The ray-cast truth follows the sheet's centre plane (:mod:`bench.render.truth`). A real sheet has a
thickness: across it the irradiance is Gaussian with 1/e² half-width ``w(ρ)`` (see
``laser_sheet``). Where the surface under the sheet jumps in depth within its width (a face across
the scan direction: the block's top on one side, the belt on the other), or where an occluding
contour of the scene cuts the lit band as the camera sees it, part of the beam lights one surface
and part another, the pixel records light from both, and an extractor reports a line that
belongs to neither the chief plane's point nor a hole. Real sensors show spikes there; the truth
marks those columns ``edge`` instead of pretending to know what the pixel should read.

Method, per frame (every frame of a batch in one wavefront): the laser fan is cast as rays from
:data:`OFFSETS` parallel copies of the sheet spread across ``±REACH·w`` along the sheet normal
(``w`` evaluated at each ray's distance on the centre plane). :data:`REACH` = 1.5 spans ±3σ of
the Gaussian (99.7 % of the sheet's power): the 1/e² half-width alone (±w) leaves 4.6 % of the
power outside, and that tail is enough for an extractor to report a line (measured on a 25 mm
block, vertical sheet, w = 1.2 mm, 0.5 mm steps: at ±w 170 pixels just outside the marked band
still read the hidden belt; at ±1.5 w none do).
For each fan ray the offsets' first hits are compared:

* a **depth jump**: the distance along the ray between two neighbouring offsets' hits departs
  from the ray's median offset-to-offset change by more than :data:`JUMP_MM` (a plane at any
  incidence changes it linearly, a smooth curve slowly; a face across the scan by its height), or
* a **visibility change**: the camera (lens centre) sees the lit point at some offsets and not at
  others.

A column is ``edge`` when at least :data:`MIN_EDGE_SHARE` of the fan rays a column usually
receives (the median column's count) have their centre-plane hit in it and straddle. Counting
against the usual number keeps the rays grazing a ridge inside the sheet plane (a shadow edge
running along the scan, which the sheet's width does not straddle: the slanted sheet's offsets
move it by ~0.1 mm) from marking the few-ray column that edge cuts.
"""

from __future__ import annotations

import math

import numpy as np

from bench.metrics.robust_stats import finite_median
from bench.render.fan_hits import cast_fan

#: Parallel copies of the sheet across its width (odd: the centre plane is one of them).
OFFSETS = 5  # 0.9 mm apart at w = 1.2 mm; the band's extent is set by the outer two
#: Half-width of the band of parallel sheets, in units of the 1/e² half-width w (±3σ).
REACH = 1.5
#: A depth change (mm, along the ray) between neighbouring offsets larger than this is a jump.
JUMP_MM = 1.0
#: Share of a column's fan rays that must straddle for the column to be ``edge``.
MIN_EDGE_SHARE = 0.5
#: Fan rays per image column (half the truth's camera-occlusion search: 8 already resolve a
#: column's share to 1/8).
FAN_RAYS_PER_COLUMN = 8


def sheet_half_width(laser_geometry: dict, distance_mm: np.ndarray) -> np.ndarray:
    """1/e² half-thickness w(ρ) of the sheet at distance ρ from its origin (mm), Gaussian beam."""
    w0 = float(laser_geometry["waist_mm"])
    wavelength_mm = float(laser_geometry["wavelength_nm"]) * 1e-6
    rayleigh = math.pi * w0 * w0 / wavelength_mm
    z = (np.asarray(distance_mm, dtype=np.float64) - float(laser_geometry["waist_distance_mm"])) / rayleigh
    return w0 * np.sqrt(1.0 + z * z)


def edge_columns(hits, camera, plane, laser_geometry: dict, n_frames: int = 1, fan=None) -> np.ndarray:
    """(F * W,) bool by key ``frame * W + column``: columns where the sheet's width straddles a
    depth or visibility discontinuity, in each of ``n_frames`` frames ((W,) for one frame).

    Parameters
    ----------
    hits : bench.render.hits.SceneHits of the scene as it stands, or
        bench.render.hits.MovingHits over a scan's frames
    camera : bench.model.camera_model.CameraModel
    plane : bench.render.truth.LaserPlane
    laser_geometry : dict from ``LaserSheet.geometry()`` (waist, waist distance, wavelength).
    n_frames : int, the frames ``hits`` holds
    fan : bench.render.fan_hits.FanHits of :data:`FAN_RAYS_PER_COLUMN` rays a column, already
        cast in these frames (the truth's own fan serves: ``fan_hits``), or None to cast it here
    """
    W = camera.width
    if fan is None:
        fan = cast_fan(hits, camera, plane, FAN_RAYS_PER_COLUMN * W, n_frames)
    if fan.count != FAN_RAYS_PER_COLUMN * W:
        raise ValueError(f"edge_columns: a fan of {fan.count} rays, expected {FAN_RAYS_PER_COLUMN * W}")
    dirs, p0, cols, frames = fan.directions[fan.ray], fan.points, fan.cols, fan.frames
    if not len(p0):
        return np.zeros(n_frames * W, dtype=bool)
    t0 = np.linalg.norm(p0 - plane.origin, axis=1)
    w = sheet_half_width(laser_geometry, t0)
    dist, hit, seen = _offset_hits(hits, plane, p0, dirs, frames, w, camera.to_world[:3, 3])
    # A plane, at any incidence, moves the hit along the ray linearly with the offset: only a
    # step away from the ray's own trend is a discontinuity (a grazing belt is not an edge).
    step = np.diff(dist, axis=0)
    trend = finite_median(step)
    with np.errstate(invalid="ignore"):
        jump = np.abs(step - trend) > JUMP_MM
    # Offsets that escape the scene (past the belt's far end) are left out, not called edges.
    hidden = hit & ~seen
    straddles = jump.any(axis=0) | (seen.any(axis=0) & hidden.any(axis=0))
    key = frames * W + np.rint(cols).astype(np.int64)
    total = np.bincount(key, minlength=n_frames * W).reshape(n_frames, W)
    edge = np.bincount(key, weights=straddles.astype(np.float64), minlength=n_frames * W)
    # The share is of the rays a column normally receives (the frame's median column's), not of
    # those it got: a column cut by an in-plane shadow edge receives only a few rays, all near
    # that edge.
    usual = np.array([max(float(np.median(t[t > 0])) if (t > 0).any() else 1.0, 1.0) for t in total])
    share = edge.reshape(n_frames, W) / np.maximum(total, usual[:, None])
    return (share >= MIN_EDGE_SHARE).ravel()


def _offset_hits(hits, plane, p0, dirs, frames, w, eye) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each fan ray cast again from :data:`OFFSETS` parallel sheets, in one Dr.Jit kernel.

    ``p0`` (n, 3) the fan rays' centre-plane hits (world mm), ``dirs`` (n, 3) their directions,
    ``frames`` (n,) their frames, ``w`` (n,) the sheet's 1/e² half-width there (mm), ``eye`` (3,)
    the lens centre. Returns (OFFSETS, n) arrays: the distance (mm) along the ray from the
    offset sheet's origin to its first hit (NaN where it escapes), whether it hits, and whether
    the lens centre sees that hit. The centre sheet is the fan itself, whose hits are ``p0``:
    only the others are cast. Only these come back to numpy (the points stay in Dr.Jit).
    """
    import drjit as dr
    import mitsuba as mi

    from bench.render.hits import _columns, _points, jit_array

    d = _columns(mi.Vector3d, dirs)
    centre = _columns(mi.Point3d, p0)
    width = jit_array(mi.Float64, w, np.float64)
    frames = jit_array(mi.UInt32, frames, np.uint32)
    origin, normal, lens = _points(plane.origin), mi.Vector3d(_points(plane.normal)), _points(eye)
    dist, hit, seen = [], [], []
    for k, fraction in enumerate(np.linspace(-REACH, REACH, OFFSETS)):
        o = origin + (float(fraction) * width) * normal
        if k == OFFSETS // 2:
            h, p = dr.full(mi.Bool, True, dr.width(width)), centre
        else:
            h, p = hits.plane_hit(o, d, frames)[:2]
        dist.append(dr.select(h, dr.dot(p - o, d), dr.nan))
        hit.append(h)
        # An escaping ray's segment starts at its sheet's origin instead (its answer is unused).
        seen.append(h & ~hits.blocked(dr.select(h, p, o), lens, frames))
    dr.eval(*dist, *hit, *seen)
    dist, hit, seen = (np.stack([np.asarray(a.numpy()) for a in arrays]) for arrays in (dist, hit, seen))
    return dist.astype(np.float64), hit.astype(bool), seen.astype(bool)
