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


def laser_window(
    truth, band: tuple[int, int], width: int, margin_px: int, col_margin_px: int | None = None
) -> np.ndarray:
    """Pixels of the band where a frame's laser light can fall, (band rows, W) bool.

    Every truth crossing (any state: a shadowed or hidden crossing still bounds where a partly
    lit footprint can be), dilated by ``margin_px`` in rows and ``col_margin_px`` (default: the
    same) in columns. A column with no crossing gets light only from its neighbours' (the
    dilation covers those).
    """
    row0, row1 = band
    n = row1 - row0
    rows = np.asarray(truth.rows, dtype=np.float64)
    ok = np.isfinite(rows)
    m = int(margin_px)
    mc = m if col_margin_px is None else int(col_margin_px)
    r = np.rint(rows[ok]).astype(np.int64) - row0
    c = np.asarray(truth.cols, dtype=np.int64)[ok]
    # Crossings up to m rows outside the band still light its edge rows.
    inside = (r >= -m) & (r < n + m) & (c >= 0) & (c < width)
    # Seeds on a grid padded by m rows each side, then a box dilation: any seed in a window of
    # 2m+1 rows, then of 2mc+1 columns (linear in the pixels; a scatter-add or an int cumsum
    # along the rows cost ~1 ms a scan frame).
    seeds = np.zeros((n + 2 * m, width), dtype=bool)
    seeds[r[inside] + m, c[inside]] = True
    by_rows = _window_any(seeds, 2 * m + 1, axis=0)
    padded = np.pad(by_rows, ((0, 0), (mc, mc)))
    return _window_any(padded, 2 * mc + 1, axis=1)


def _window_any(a: np.ndarray, window: int, axis: int) -> np.ndarray:
    """``out[i] = any(a[i : i + window])`` along ``axis`` (length shrinks by ``window - 1``), by
    OR-ing the array with itself shifted 1, 2, 4, ... places (log2(window) passes over bools)."""
    a = np.moveaxis(a, axis, 0).copy()
    span = 1  # a[i] now covers [i, i + span)
    while span < window:
        k = min(span, window - span)
        a[:-k] |= a[k:]
        span += k
    return np.moveaxis(a[: a.shape[0] - window + 1], 0, axis)


def lineless_columns(truth, width: int) -> np.ndarray:
    """(W,) bool: columns where no crossing is lit and seen (no ``valid`` or ``edge`` state).

    There the extractor sees only the ambient light and its noise, with no line to rise above
    it: a noise peak there is a false line (a filled hole).
    """
    lit = np.zeros(width, dtype=bool)
    state = np.asarray(truth.state)
    cols = np.asarray(truth.cols, dtype=np.int64)
    seen = ((state == "valid") | (state == "edge")) & (cols >= 0) & (cols < width)
    lit[cols[seen]] = True
    return ~lit


def render_pixels(
    loaded, rows: np.ndarray, cols: np.ndarray, *, spp: int, seed: int, integrator, lazy: bool = False
) -> list[np.ndarray]:
    """The integrator's AOVs at the pixels ``(rows[i], cols[i])`` of the scene's camera.

    Parameters
    ----------
    rows, cols : (N,) int, full-image pixel indices
    spp : samples per pixel
    seed : Monte Carlo seed (an opaque Dr.Jit value: a new seed compiles nothing)
    integrator : a ``laser_split``-like integrator (its ``sample`` returns the AOVs)
    lazy : return the means as Dr.Jit arrays whose kernels are launched but not waited for, so
        the caller can trace its next launch while these run (``np.array`` of each then waits)

    Returns
    -------
    One (N,) float32 array per AOV (``laser``, ``ambient``), radiance W/(mm² sr).
    """
    import drjit as dr
    import mitsuba as mi

    if len(rows) == 0:
        return [np.zeros(0, dtype=np.float32), np.zeros(0, dtype=np.float32)]
    sampler, ray, weight = _camera_samples(loaded, rows, cols, spp, seed)
    _, _, aovs = integrator.sample(loaded.scene, sampler, ray, None, True)
    samples = [mi.Float(a) * weight[0] for a in aovs]
    dr.eval(*samples)  # one kernel for every AOV (each block sum would trace the path again)
    return _pixel_means(samples, spp, lazy)


def render_pixels_split(
    loaded,
    rows: np.ndarray,
    cols: np.ndarray,
    *,
    spp: int,
    ambient_per_sample: int,
    seed: int,
    integrator,
    laser: bool = True,
    lazy: bool = False,
) -> list[np.ndarray]:
    """Like :func:`render_pixels` with a direct-lighting ``laser_split`` (``max_depth`` 1), but each
    camera sample's hit is lit by ``ambient_per_sample`` ambient directions.

    The camera ray, its hit and the laser's next-event estimate are traced ``spp`` times per pixel
    (the laser light, its footprint in the pixel and the hit's antialiasing at ``spp``); the
    ambient term, whose noise is the visibility of the environment from the hit (measured on
    profile_target: all of its Monte Carlo variance), gets ``spp * ambient_per_sample`` BSDF
    directions, stratified together over the pixel by a second sampler of the scene's kind (sample
    j of a pixel bounces off the hit of camera sample ``j % spp``). Each direction costs a BSDF
    sample and a visibility ray, a third of a camera sample on profile_target. The estimate is the
    one ``render_pixels`` makes (the same expectation per pixel), with lower ambient variance per
    second. ``laser=False`` skips the laser's next-event estimate (its AOV is zero): for pixels
    the laser's light cannot reach (``radiance.render_windowed``'s far tier). ``lazy``: as for
    :func:`render_pixels`.

    Returns
    -------
    ``[laser, ambient]``: (N,) float32 each, radiance W/(mm² sr).
    """
    import drjit as dr
    import mitsuba as mi

    if integrator.max_depth != 1:
        raise ValueError(
            f"render_pixels_split traces direct light only, not max_depth {integrator.max_depth}"
        )
    if len(rows) == 0:
        return [np.zeros(0, dtype=np.float32), np.zeros(0, dtype=np.float32)]
    from bench.render.plugins.laser_split import laser_lights, laser_next_event

    scene = loaded.scene
    sampler, ray, weight = _camera_samples(loaded, rows, cols, spp, seed)
    si = scene.ray_intersect(ray, True)
    has_ambient = integrator.has_ambient(scene)
    direct = integrator.seen_directly(scene, si, True) if has_ambient else mi.Spectrum(0.0)
    active = si.is_valid()
    lasers = laser_lights(scene) if integrator.gather_laser and laser else []
    laser_light = laser_next_event(scene, sampler, si, si.bsdf(ray), lasers, mi.Spectrum(1.0), active)
    camera = [mi.Float(laser_light[0]) * weight[0], mi.Float(direct[0]) * weight[0]]
    if not has_ambient:
        dr.eval(*camera)
        return _pixel_means(camera, spp, lazy)
    # Only the hit's fields the ambient directions read are stored for them to gather.
    dr.eval(*camera, *(getattr(si, name) for name in _HIT_FIELDS), active, weight)
    # The ambient directions: a pixel's `per_pixel` lanes are consecutive, as for the camera.
    bounce = sampler.clone()
    bounce.set_sample_count(spp * int(ambient_per_sample))
    per_pixel = bounce.sample_count()  # a stratified sampler may round the count
    bounce.set_samples_per_wavefront(per_pixel)
    bounce.seed(dr.opaque(mi.UInt32, seed) + 0x9E3779B9, len(rows) * per_pixel)
    lane = dr.arange(mi.UInt32, len(rows) * per_pixel)
    hit = (lane // per_pixel) * spp + (lane % per_pixel) % spp
    si_b = _gather_hit(si, hit)
    active_b = dr.gather(mi.Bool, active, hit)
    ambient = integrator.ambient_bounce(scene, bounce, si_b, si_b.bsdf(), mi.Spectrum(1.0), active_b)
    ambient = mi.Float(ambient[0]) * dr.gather(mi.Float, weight[0], hit)
    dr.eval(ambient)
    laser_mean, direct_mean = _pixel_means(camera, spp, lazy=True)
    (ambient_mean,) = _pixel_means([ambient], per_pixel, lazy=True)
    total = direct_mean + ambient_mean
    dr.eval(laser_mean, total)
    return [laser_mean, total] if lazy else [np.array(a, dtype=np.float32) for a in (laser_mean, total)]


#: The fields of a surface interaction that a BSDF sample and a ray spawned from it read.
_HIT_FIELDS = ("p", "n", "sh_frame", "wi", "uv", "shape", "t", "time", "wavelengths")


def _gather_hit(si, index):
    """The :data:`_HIT_FIELDS` of the surface interactions ``si`` at ``index``, the others zero
    (storing and gathering the whole interaction moved twice the memory)."""
    import drjit as dr
    import mitsuba as mi

    out = dr.zeros(mi.SurfaceInteraction3f, dr.width(index))
    for name in _HIT_FIELDS:
        value = getattr(si, name)
        setattr(out, name, dr.gather(type(value), value, index))
    return out


def _camera_samples(loaded, rows, cols, spp: int, seed: int):
    """``(sampler, ray, weight)``: ``spp`` camera samples per pixel ``(rows[i], cols[i])``, laid out
    as ``mi.render`` lays them out (a pixel's samples consecutive), the sampler seeded for them."""
    import drjit as dr
    import mitsuba as mi

    n = int(len(rows))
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
    return sampler, ray, weight


def _pixel_means(samples, per_pixel: int, lazy: bool = False) -> list:
    """Each (N * per_pixel,) evaluated Dr.Jit array averaged over its pixels' samples: (N,) float32
    numpy arrays, or (``lazy``) Dr.Jit arrays whose kernels are launched but not waited for."""
    import drjit as dr

    out = [dr.block_sum(a, per_pixel) / per_pixel for a in samples]
    dr.eval(*out)
    return out if lazy else [np.array(a, dtype=np.float32) for a in out]
