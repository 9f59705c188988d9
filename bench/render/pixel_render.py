"""Rendering a chosen set of pixels: the laser light of a scan frame only where it can fall.

``mi.render`` traces every pixel of a film (or of a crop window: a band of rows). In a scan the
laser line of a frame occupies a few rows per column; the ray-cast truth, computed before the
render, says which. :func:`laser_window` turns the truth's crossings into a mask of pixels
(every crossing's row, widened by ``margin_px`` in rows and columns for the line's width, defocus
and speckle: the same margin ``radiance.laser_band`` gives the whole scan), and
:func:`render_pixels` traces only those pixels, with the scene's own camera, sampler kind and
sample count, in one Dr.Jit launch.

The estimate per pixel is the one ``mi.render`` makes with a box pixel filter (the film the bench
scenes use, and the only one :meth:`ScheimpflugSensor.band_sensor` accepts): the mean over ``spp``
samples of the integrator's AOVs, each sample at a uniformly drawn position inside the pixel.
Lanes are laid out as ``mi.render`` lays them out (a pixel's ``spp`` samples consecutive), so a
stratified sampler stratifies each pixel's samples as it does there. The random numbers differ
from a full-band render of the same seed; the statistics do not.
"""

from __future__ import annotations

import numpy as np


def laser_window(truth, band: tuple[int, int], width: int, margin_px: int) -> np.ndarray:
    """Pixels of the band where a frame's laser light can fall, (band rows, W) bool.

    Every truth crossing (any state: a shadowed or hidden crossing still bounds where a partly
    lit footprint can be), dilated by ``margin_px`` in rows and columns. A column with no crossing
    gets light only from its neighbours' (the dilation covers those).
    """
    row0, row1 = band
    mask = np.zeros((row1 - row0, width), dtype=bool)
    rows = np.asarray(truth.rows, dtype=np.float64)
    ok = np.isfinite(rows)
    r = np.rint(rows[ok]).astype(np.int64) - row0
    c = np.asarray(truth.cols, dtype=np.int64)[ok]
    inside = (r >= -margin_px) & (r < row1 - row0 + margin_px) & (c >= 0) & (c < width)
    r, c = r[inside], c[inside]
    if r.size == 0:
        return mask
    # Dilate by a (2m+1)^2 square: rows by spans, then columns by a running maximum.
    m = int(margin_px)
    # Row dilation: a crossing within m rows of a pixel lights it (clipped crossings just outside
    # the band still reach in).
    lo = np.clip(r - m, 0, mask.shape[0])
    hi = np.clip(r + m + 1, 0, mask.shape[0])
    cover = np.zeros((mask.shape[0] + 1, width), dtype=np.int32)
    np.add.at(cover, (lo, c), 1)
    np.add.at(cover, (hi, c), -1)
    rows_mask = np.cumsum(cover[:-1], axis=0) > 0
    # Column dilation: a running OR over 2m+1 columns.
    padded = np.pad(rows_mask, ((0, 0), (m, m)))
    run = np.cumsum(padded, axis=1, dtype=np.int32)
    run = np.pad(run, ((0, 0), (1, 0)))
    return (run[:, 2 * m + 1 :] - run[:, : -(2 * m + 1)]) > 0


def render_pixels(
    loaded, rows: np.ndarray, cols: np.ndarray, *, spp: int, seed: int, integrator
) -> list[np.ndarray]:
    """The integrator's AOVs at the pixels ``(rows[i], cols[i])`` of the scene's camera.

    Parameters
    ----------
    rows, cols : (N,) int, full-image pixel indices
    spp : samples per pixel
    seed : Monte Carlo seed (an opaque Dr.Jit value: a new seed compiles nothing)
    integrator : a ``laser_split``-like integrator (its ``sample`` returns the AOVs)

    Returns
    -------
    One (N,) float32 array per AOV (``laser``, ``ambient``), radiance W/(mm² sr).
    """
    import drjit as dr
    import mitsuba as mi

    n = int(len(rows))
    if n == 0:
        return [np.zeros(0, dtype=np.float32), np.zeros(0, dtype=np.float32)]
    sensor = loaded.scene.sensors()[0]
    size = sensor.film().size()
    sampler = sensor.sampler().clone()
    sampler.set_sample_count(spp)
    sampler.set_samples_per_wavefront(spp)
    sampler.seed(dr.opaque(mi.UInt32, seed), n * spp)
    lane = dr.arange(mi.UInt32, n * spp)
    pixel = lane // spp
    col = mi.Float(dr.gather(mi.UInt32, mi.UInt32(np.asarray(cols, dtype=np.uint32)), pixel))
    row = mi.Float(dr.gather(mi.UInt32, mi.UInt32(np.asarray(rows, dtype=np.uint32)), pixel))
    # The dimensions in mi.render's order: the position inside the pixel (uniform: the box
    # filter), then the aperture if the camera has one (no shutter time, no wavelength: mono).
    offset = sampler.next_2d()
    position = mi.Point2f((col + offset.x) / size[0], (row + offset.y) / size[1])
    aperture = sampler.next_2d() if sensor.needs_aperture_sample() else mi.Point2f(0.5)
    ray, weight = sensor.sample_ray(0.0, 0.0, position, aperture)
    _, _, aovs = integrator.sample(loaded.scene, sampler, ray, None, True)
    samples = [mi.Float(a) * weight[0] for a in aovs]
    dr.eval(*samples)  # one kernel for every AOV (each block sum would trace the path again)
    out = [dr.block_sum(a, spp) / spp for a in samples]
    dr.eval(*out)
    return [np.array(a, dtype=np.float32) for a in out]
