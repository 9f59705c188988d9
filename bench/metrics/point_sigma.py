"""The predicted 1-sigma height uncertainty of every measured point of a scan, and where none holds.

For a point measured in column ``c`` of a frame at subpixel row ``r``:

``sigma_z^2 = (eta * sigma_crlb / s)^2 + speckle^2 + q^2``

- ``sigma_crlb`` (px): the Cramér–Rao bound of :func:`bench.model.uncertainty.row_sigma_px` from the
  column's own line: its peak above the background and its width (the extractor's width where it
  reports one, else a moment estimate from the column, :func:`line_width_px`), on the column's
  background (:func:`column_background`, black level included), under the sensor settings the scan
  exposed with: shot, read and ADC noise plus the sensor model's speckle as pixel noise
  (:class:`bench.model.uncertainty.SpeckledNoise`) and the renderer's Monte Carlo noise at the
  scan's spp, measured as a relative pixel noise on the scene (two seeds of one frame);
- ``eta``: the extractor's efficiency, its rms row error over the bound, measured on synthetic
  frames where the truth is exact (:mod:`bench.metrics.efficiency`); an extractor without a measured
  efficiency gets no sigma;
- ``s`` (px/mm): the height sensitivity ``|d row / d height|`` at the point, a finite difference of
  the calibration (:func:`sensitivity_px_per_mm`);
- ``speckle`` (mm): the speckle limit at the sensor's contrast and aperture
  (:func:`bench.model.uncertainty.speckle_mm`);
- ``q`` (mm): the range image's quantisation, ``resolution_z / sqrt(12)``.

Where the model does not hold the point gets sigma NaN and a flag (:data:`FLAGS`, bit values)
instead of a number: a clipped line, a line cut by a shadow or occlusion boundary, a step edge, a
column whose interreflections the scene renders, no usable peak or width, or an extractor without
a measured efficiency.

numpy only.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from bench.model import sensor as sensor_model
from bench.model import uncertainty

__all__ = [
    "FLAGS",
    "column_background",
    "flag_names",
    "line_width_px",
    "point_sigma_mm",
    "quantisation_mm",
    "sensitivity_px_per_mm",
]

#: Why a point has no sigma (bit values; a point may carry several).
FLAGS = {
    "saturated": 1,  # the line reaches the ADC's full scale: the Gaussian model is clipped
    "cut": 2,  # a line cut by a shadow or occlusion boundary (bench.metrics.partial_lines)
    "edge": 4,  # a step edge: the sheet straddles two heights
    "interreflection": 8,  # the scene renders interreflections there: a second line may bias it
    "no_model": 16,  # no usable peak, width, background or sensitivity
    "no_efficiency": 32,  # the extractor's efficiency is not measured
}

#: Rows either side of the line left out of the background estimate, in line widths (and >= 3 px).
BACKGROUND_GUARD_WIDTHS = 4.0


def flag_names(flags: int) -> list[str]:
    """The names of the bits set in one point's ``flags``."""
    return [name for name, bit in FLAGS.items() if int(flags) & bit]


def quantisation_mm(resolution_z_mm: float) -> float:
    """The rms error of rounding a height to ``resolution_z_mm``: ``resolution_z / sqrt(12)``."""
    return float(resolution_z_mm) / math.sqrt(12.0)


def column_background(counts: np.ndarray, rows: np.ndarray, width_px: np.ndarray | float = 1.0) -> np.ndarray:
    """Background level under the line of each column, counts (black level included).

    Parameters
    ----------
    counts : (H, W) array, the frame's band (counts)
    rows : (W,) float, the measured line row per column in the band's coordinates, NaN none
    width_px : (W,) or float, the line's Gaussian sigma, px (sets the rows left out)

    Returns
    -------
    (W,) float64: the median of the column's rows farther than ``BACKGROUND_GUARD_WIDTHS`` widths
    (at least 3 px) from the line; the whole column's median where there is no line.
    """
    img = np.asarray(counts, dtype=np.float64)
    h, w = img.shape
    rows = np.asarray(rows, dtype=np.float64)
    guard = np.maximum(3.0, BACKGROUND_GUARD_WIDTHS * np.nan_to_num(np.broadcast_to(width_px, (w,)), nan=1.0))
    r = np.arange(h, dtype=np.float64)[:, None]
    near = np.abs(r - rows[None, :]) <= guard[None, :]  # NaN rows: False everywhere
    out = np.full(w, np.nan)
    some = (~near).any(axis=0)
    if some.all():  # the usual frame: no fancy-indexed copies
        out[:] = _masked_median(img, near)
    elif some.any():
        out[some] = _masked_median(img[:, some], near[:, some])
    out[~some] = np.median(img[:, ~some], axis=0) if (~some).any() else out[~some]
    return out


def _masked_median(img: np.ndarray, masked: np.ndarray) -> np.ndarray:
    """Per column of ``img`` (H, W) the median of its entries neither ``masked`` nor NaN, (W,);
    NaN for a column with none.

    ``np.nanmedian`` of the masked image, value for value (the mean of the two middle values, as
    ``(lo + hi) / 2``), from one sort with the masked entries as +inf behind the valid ones: a
    quarter of the time ``np.nanmedian`` spends in ``numpy.ma``.
    """
    drop = masked | np.isnan(img)
    valid = img.shape[0] - drop.sum(axis=0)
    ordered = np.sort(np.where(drop, np.inf, img).T, axis=1)  # (W, H), valid values first
    hi = valid // 2
    lo = np.where(valid % 2 == 1, hi, hi - 1)
    take = np.arange(ordered.shape[0])
    with np.errstate(invalid="ignore"):
        median = (ordered[take, np.maximum(lo, 0)] + ordered[take, np.minimum(hi, img.shape[0] - 1)]) / 2.0
    return np.where(valid > 0, median, np.nan)


def line_width_px(
    counts: np.ndarray, rows: np.ndarray, background: np.ndarray, half_window: int = 4
) -> np.ndarray:
    """Moment estimate of each column's line sigma, px (for extractors that report no width).

    The second moment of the counts above ``background`` within ``half_window`` px of the row,
    less the pixel's own 1/12 px²; NaN where there is no line or no positive signal.
    """
    img = np.asarray(counts, dtype=np.float64)
    h, w = img.shape
    rows = np.asarray(rows, dtype=np.float64)
    out = np.full(w, np.nan)
    ok = np.isfinite(rows)
    if not ok.any():
        return out
    cols = np.flatnonzero(ok)
    centre = np.rint(rows[cols]).astype(np.int64)
    offs = np.arange(-half_window, half_window + 1)
    rr = centre[None, :] + offs[:, None]
    inside = (rr >= 0) & (rr < h)
    vals = np.where(inside, img[np.clip(rr, 0, h - 1), cols[None, :]], 0.0)
    sig = np.clip(vals - np.asarray(background, dtype=np.float64)[cols][None, :], 0.0, None) * inside
    total = sig.sum(axis=0)
    d = rr - rows[cols][None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        var = (sig * d * d).sum(axis=0) / total - 1.0 / 12.0
    out[cols] = np.where((total > 0) & (var > 0), np.sqrt(np.clip(var, 0.0, None)), np.nan)
    return out


def sensitivity_px_per_mm(
    calibration, cols: np.ndarray, rows: np.ndarray, step_px: float = 0.5
) -> np.ndarray:
    """``|d row / d height|`` at each (col, row), px/mm: a central difference of the calibration's
    ``height_mm`` over ``2 * step_px`` rows; NaN where the calibration gives no finite height."""
    cols = np.asarray(cols, dtype=np.float64)
    rows = np.asarray(rows, dtype=np.float64)
    up = calibration.height_mm(cols, rows + step_px)
    down = calibration.height_mm(cols, rows - step_px)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = 2.0 * step_px / np.abs(np.asarray(up, float) - np.asarray(down, float))
    return np.where(np.isfinite(s) & (s > 0), s, np.nan)


def point_sigma_mm(
    peak_counts,
    width_px,
    background_counts,
    settings: sensor_model.SensorSettings,
    sensitivity,
    *,
    efficiency: float,
    resolution_z_mm: float,
    flags=None,
    render_noise: float = 0.0,
    row_px=None,
) -> tuple[np.ndarray, np.ndarray]:
    """The predicted 1-sigma height uncertainty of measured points (module docstring).

    Parameters
    ----------
    peak_counts : (N,) float, the line's peak above the background, counts
    width_px : (N,) float, its Gaussian sigma, px
    background_counts : (N,) float, the background under it incl. black level, counts
    settings : the sensor settings the frames were exposed with
    sensitivity : (N,) float, px/mm
    efficiency : float, the extractor's rms error over the bound (NaN: not measured)
    resolution_z_mm : float, the range image's height step (0: leave quantisation out)
    flags : (N,) int or None, flags already known (cut, edge, interreflection)
    render_noise : float, the renderer's Monte Carlo noise as a relative std of a line pixel's
        laser light (measured by the scan); added to the pixel speckle in the bound
    row_px : (N,) float or None, :func:`row_sigma_px` of these points when already computed (a
        scan bounds each frame's columns while the next frame renders); None computes it

    Returns
    -------
    sigma : (N,) float64 mm, NaN wherever a flag is set
    flags : (N,) int64, :data:`FLAGS` bits
    """
    peak = np.asarray(peak_counts, dtype=np.float64)
    n = peak.shape
    flags = np.zeros(n, dtype=np.int64) if flags is None else np.asarray(flags, dtype=np.int64).copy()
    background = np.asarray(background_counts, dtype=np.float64)
    width = np.asarray(width_px, dtype=np.float64)
    top = float(sensor_model.full_scale(settings))
    flags |= np.where(np.isfinite(peak) & (background + peak >= top - 0.5), FLAGS["saturated"], 0)
    speckle = uncertainty.speckle_mm(
        settings.speckle_contrast,
        settings.wavelength_nm,
        settings.f_number,
        settings.magnification,
        settings.pixel_pitch_um,
        1.0,
    )  # mm at 1 px/mm: divide by each point's sensitivity
    sens = np.asarray(sensitivity, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        speckle_pts = speckle / sens
    if row_px is None:
        row = row_sigma_px(peak, width, background, settings, render_noise)
    else:
        row = np.asarray(row_px, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        noise = np.where(sens > 0, row / sens, np.nan)
    flags |= np.where(~np.isfinite(noise) & ((flags & FLAGS["saturated"]) == 0), FLAGS["no_model"], 0)
    if not math.isfinite(efficiency):
        flags |= FLAGS["no_efficiency"]
    q = quantisation_mm(resolution_z_mm)
    sigma = np.sqrt((efficiency * noise) ** 2 + speckle_pts**2 + q * q)
    return np.where(flags == 0, sigma, np.nan), flags


def row_sigma_px(peak_counts, width_px, background_counts, settings, render_noise: float = 0.0) -> np.ndarray:
    """The Cramér–Rao 1-sigma bound on each line's row, px (NaN where the model does not hold),
    with the pixel speckle and the renderer's Monte Carlo noise (:func:`point_sigma_mm`'s ``row``):
    elementwise, so a frame's columns bounded alone give the numbers the whole scan would."""
    pixel = dataclasses.replace(
        settings, speckle_contrast=min(1.0, math.hypot(settings.speckle_contrast, float(render_noise)))
    )
    return uncertainty.row_sigma_px(peak_counts, width_px, background_counts, pixel, pixel_speckle=True)


#: A second bright feature in a column (a reflection, another line) above this fraction of the
#: line's peak, farther than the background guard from it: the line model does not hold there.
SECOND_LINE_FRACTION = 0.25
#: A measured height differing from a neighbour (column or frame) by more than this is a step
#: edge, mm: the sheet straddles two heights there.
EDGE_JUMP_MM = 0.5


def frame_line_model(counts: np.ndarray, rows: np.ndarray, width=None, saturated=None) -> dict:
    """The line model's inputs in every column of one frame, from the frame itself.

    Parameters
    ----------
    counts : (H, W) the band's counts
    rows : (W,) float, the measured rows in the band's coordinates, NaN none
    width : (W,) float or None, the extractor's width estimate (px); None or NaN: the column's
        moment estimate (:func:`line_width_px`), else the frame's median of those
    saturated : (W,) bool or None, the extractor's clipped-line flag

    Returns
    -------
    dict of (W,) arrays: ``peak`` (counts above background: the brightest pixel within 1 px of the
    row), ``width`` (px), ``background`` (counts), ``flags`` (:data:`FLAGS`: saturated,
    interreflection for a second line in the column)
    """
    img = np.asarray(counts, dtype=np.float64)
    h, w = img.shape
    rows = np.asarray(rows, dtype=np.float64)
    moment = None
    if width is None:
        width = np.full(w, np.nan)
    width = np.asarray(width, dtype=np.float64).copy()
    bg = column_background(img, rows, np.where(np.isfinite(width), width, 1.5))
    missing = ~np.isfinite(width) & np.isfinite(rows)
    if missing.any():
        moment = line_width_px(img, rows, bg)
        fallback = np.nanmedian(moment) if np.isfinite(moment).any() else np.nan
        width[missing] = np.where(np.isfinite(moment[missing]), moment[missing], fallback)
    peak = np.full(w, np.nan)
    flags = np.zeros(w, dtype=np.int64)
    cols = np.flatnonzero(np.isfinite(rows))
    if cols.size:
        centre = np.clip(np.rint(rows[cols]).astype(np.int64), 0, h - 1)
        near = np.stack([img[np.clip(centre + d, 0, h - 1), cols] for d in (-1, 0, 1)])
        peak[cols] = near.max(axis=0) - bg[cols]
        guard = np.maximum(3.0, BACKGROUND_GUARD_WIDTHS * np.nan_to_num(width[cols], nan=1.5))
        far = np.abs(np.arange(h)[:, None] - rows[cols][None, :]) > guard[None, :]
        second = np.where(far, img[:, cols], -np.inf).max(axis=0) - bg[cols]
        flags[cols] |= np.where(second > SECOND_LINE_FRACTION * peak[cols], FLAGS["interreflection"], 0)
    if saturated is not None:
        flags |= np.where(np.asarray(saturated, dtype=bool), FLAGS["saturated"], 0)
    return {"peak": peak, "width": width, "background": bg, "flags": flags}


def edge_flags(heights: np.ndarray, jump_mm: float = EDGE_JUMP_MM) -> np.ndarray:
    """(F, W) bool: measured heights (frames x columns, NaN none) at a step edge or a hole.

    A step of ``jump_mm`` between two neighbours (column or frame) leaves each ``jump_mm / 2`` away
    from the mean of its two neighbours; a slope leaves none, so sloped faces stay unflagged. A
    point with a missing neighbour inside the image (a cut line, a hole, a shadow's border) is
    flagged too.
    """
    z = np.asarray(heights, dtype=np.float64)
    out = np.zeros(z.shape, dtype=bool)
    for axis in (0, 1):
        zz = np.moveaxis(z, axis, 0)
        o = np.moveaxis(out, axis, 0)
        if zz.shape[0] < 3:
            continue
        mid = zz[1:-1]
        d2 = np.abs(mid - 0.5 * (zz[:-2] + zz[2:]))
        o[1:-1] |= ~(d2 <= jump_mm / 2)  # NaN neighbours count as an edge
    return out & np.isfinite(z)


#: The truth's spread over a 5 x 5 window below which a pixel is flat, mm (the acceptance's rule).
FLAT_SPREAD_MM = 0.2
FLAT_WINDOW = 5


def flat_pixels(
    truth: np.ndarray, window: int = FLAT_WINDOW, spread_mm: float = FLAT_SPREAD_MM
) -> np.ndarray:
    """(H, W) bool: pixels whose truth varies by less than ``spread_mm`` over the ``window`` x
    ``window`` neighbourhood (an invalid truth pixel counts as far away: its neighbours are not
    flat)."""
    t = np.nan_to_num(np.asarray(truth, dtype=np.float64), nan=-100.0)
    pad = window // 2
    p = np.pad(t, pad, mode="edge")
    win = np.lib.stride_tricks.sliding_window_view(p, (window, window))
    return (win.max(axis=(-2, -1)) - win.min(axis=(-2, -1))) < spread_mm


def calibration_table(error_mm: np.ndarray, sigma_mm: np.ndarray, bins: int = 8) -> list[dict]:
    """Predicted sigma against measured |error|, binned by sigma (quantiles): per bin its
    ``sigma_mm`` (median), ``rms_error_mm``, ``median_abs_error_mm``, ``within_2sigma`` and ``n``."""
    e = np.abs(np.asarray(error_mm, dtype=np.float64))
    s = np.asarray(sigma_mm, dtype=np.float64)
    if e.size == 0:
        return []
    edges = np.unique(np.quantile(s, np.linspace(0, 1, bins + 1)))
    idx = np.clip(np.searchsorted(edges, s, side="right") - 1, 0, max(edges.size - 2, 0))
    out = []
    for b in range(max(edges.size - 1, 1)):
        m = idx == b
        if not m.any():
            continue
        out.append(
            {
                "sigma_mm": float(np.median(s[m])),
                "rms_error_mm": float(np.sqrt(np.mean(e[m] ** 2))),
                "median_abs_error_mm": float(np.median(e[m])),
                "within_2sigma": float(np.mean(e[m] <= 2 * s[m])),
                "n": int(m.sum()),
            }
        )
    return out


def summary(heights, truth, sigma, point_flags, *, extractor: str) -> dict:
    """``scan_scores.json`` ``"uncertainty"``: the model's inputs, what it flags, and how the
    predicted sigma compares with the measured error on flat pixels of the rectified image."""
    from bench.metrics import efficiency

    z, t, s = (np.asarray(a, dtype=np.float64) for a in (heights, truth, sigma))
    m = np.isfinite(z) & np.isfinite(t) & np.isfinite(s) & (s > 0) & flat_pixels(t)
    err = (z - t)[m]
    flags = np.asarray(point_flags, dtype=np.int64)
    return {
        "model": "sigma^2 = (eta * CRLB_row / sensitivity)^2 + speckle^2 + (resolution_z^2 / 12)",
        "efficiency": efficiency.efficiency(extractor),
        "points": int(flags.size),
        "flagged": {name: int(((flags & bit) != 0).sum()) for name, bit in FLAGS.items()},
        "median_sigma_mm": float(np.median(s[m])) if m.any() else None,
        "flat_pixels": int(m.sum()),
        "within_2sigma": float(np.mean(np.abs(err) <= 2 * s[m])) if m.any() else None,
        "binned": calibration_table(err, s[m]),
    }


def render_noise(laser_a: np.ndarray, laser_b: np.ndarray, bright: float = 0.2) -> float:
    """The renderer's Monte Carlo noise as a relative std of a line pixel's laser light.

    ``laser_a``, ``laser_b``: (H, W) the same frame's laser radiance from two seeds. Over the
    pixels brighter than ``bright`` times the frame's maximum (the line's core),
    ``sqrt(mean((a - b)^2 / 2) / mean(((a + b) / 2)^2))``; 0 for an empty frame.
    """
    a, b = (np.asarray(v, dtype=np.float64) for v in (laser_a, laser_b))
    m = 0.5 * (a + b)
    top = float(m.max()) if m.size else 0.0
    sel = m > bright * top
    if top <= 0 or not sel.any():
        return 0.0
    return float(math.sqrt(np.mean((a - b)[sel] ** 2 / 2.0) / np.mean(m[sel] ** 2)))
