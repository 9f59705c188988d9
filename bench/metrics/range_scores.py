"""Scores of a measured range image against the true heights: per-pixel errors and holes
(:func:`compare`) and an object's top as a user reads it (:func:`top_height`).

Numpy only; the range image itself is :mod:`bench.metrics.rangeimage`.
"""

from __future__ import annotations

import math

import numpy as np

from bench.metrics.rangeimage import RangeImage, check_heights
from bench.metrics.robust_stats import finite_median

__all__ = ["TOP_MIN_VALID", "TOP_WINDOW", "compare", "top_height"]


def _ratio(num: int, den: int) -> float:
    return num / den if den else math.nan


def compare(
    measured: RangeImage | np.ndarray, truth_heights: np.ndarray, edge: np.ndarray | None = None
) -> dict[str, float | int]:
    """Score a measured range image against the true heights, pixel by pixel.

    Parameters
    ----------
    measured : RangeImage or (F, W) float, mm
        NaN (or raw 0) where the extractor reported nothing. A RangeImage contributes its
        quantised heights, so its error includes the quantisation (<= resolution_z / 2).
    truth_heights : (F, W) float, mm
        NaN where there is no true surface point (shadow, occlusion, no target).
    edge : (F, W) bool, optional
        Step-edge pixels (the truth's ``edge`` state: the sheet's width straddles a depth
        discontinuity). They are scored apart, in the ``edge`` segment, and left out of every
        other count and error: a height there is neither a filled nor a missed hole.

    Returns
    -------
    dict
        ``mean_abs_mm``, ``bias_mm`` (mean of measured - truth), ``rms_mm``, ``max_abs_mm`` over
        pixels valid in both (NaN when there are none); counts ``pixels``, ``truth_valid``,
        ``valid_both``, ``true_holes`` (truth invalid), ``false_holes`` (truth valid, measured
        invalid), ``filled_holes`` (truth invalid, measured valid); rates ``coverage``
        (valid_both / truth_valid), ``false_hole_rate`` (false_holes / truth_valid),
        ``filled_hole_rate`` (filled_holes / true_holes), NaN when the denominator is 0.
    """
    if isinstance(measured, RangeImage):
        m = measured.heights_mm
    else:
        m = check_heights(measured, "compare", "measured")
    t = check_heights(truth_heights, "compare", "truth_heights")
    if m.shape != t.shape:
        raise ValueError(f"compare: measured shape {m.shape} differs from truth_heights shape {t.shape}")
    if edge is None:
        edge = np.zeros(t.shape, dtype=bool)
    edge = np.asarray(edge, dtype=bool)
    if edge.shape != t.shape:
        raise ValueError(f"compare: edge shape {edge.shape} differs from truth_heights shape {t.shape}")
    edge_scores = _edge_segment(m, t, edge)
    m_valid = ~np.isnan(m) & ~edge
    t_valid = ~np.isnan(t) & ~edge
    both = m_valid & t_valid
    diff = (m[both] - t[both]).astype(np.float64)
    n_both = int(both.sum())
    n_truth = int(t_valid.sum())
    true_holes = int(t.size - n_truth - edge.sum())
    false_holes = int((t_valid & ~m_valid).sum())
    filled_holes = int((~t_valid & m_valid).sum())
    if n_both:
        abs_diff = np.abs(diff)
        mean_abs = float(abs_diff.mean(dtype=np.float64))
        bias = float(diff.mean(dtype=np.float64))
        rms = float(np.sqrt(np.mean(diff * diff, dtype=np.float64)))
        max_abs = float(abs_diff.max())
    else:
        mean_abs = bias = rms = max_abs = math.nan
    return {
        "mean_abs_mm": mean_abs,
        "bias_mm": bias,
        "rms_mm": rms,
        "max_abs_mm": max_abs,
        "pixels": int(t.size),
        "truth_valid": n_truth,
        "valid_both": n_both,
        "true_holes": true_holes,
        "false_holes": false_holes,
        "filled_holes": filled_holes,
        "coverage": _ratio(n_both, n_truth),
        "false_hole_rate": _ratio(false_holes, n_truth),
        "filled_hole_rate": _ratio(filled_holes, true_holes),
        "edge_pixels": int(edge.sum()),
        "edge": edge_scores,
    }


def _edge_segment(m: np.ndarray, t: np.ndarray, edge: np.ndarray) -> dict:
    """Scores of the step-edge pixels: how many read a height, and its error against the centre
    plane's truth (where the centre plane sees the surface)."""
    measured = edge & ~np.isnan(m)
    both = measured & ~np.isnan(t)
    err = np.abs(m[both] - t[both])
    return {
        "pixels": int(edge.sum()),
        "measured": int(measured.sum()),
        "with_truth": int(both.sum()),
        "mean_abs_mm": float(err.mean()) if err.size else math.nan,
        "p95_abs_mm": float(np.percentile(err, 95)) if err.size else math.nan,
        "max_abs_mm": float(err.max()) if err.size else math.nan,
    }


#: Window of the robust top estimate: frames x columns.
TOP_WINDOW = (5, 5)
#: A window needs this many valid pixels for its median to count (a lone reading is no top).
TOP_MIN_VALID = 13


def top_height(measured: np.ndarray, region: np.ndarray) -> float:
    """An object's height as a user reads it from a range image: the highest 5 x 5 median.

    A single pixel's maximum rides on the noise (the 99.9th percentile of a flat top at 0.13 mm
    rms noise reads ~0.3 mm high); the median of a frames x columns window does not, and invalid
    pixels are left out of it (never filled in).

    Parameters
    ----------
    measured : (F, W) float, mm, NaN invalid
    region : (F, W) bool
        Pixels of the object; a window counts when its centre lies in the region and it holds at
        least :data:`TOP_MIN_VALID` valid pixels.

    Returns
    -------
    float, mm; NaN when no window qualifies.
    """
    m = check_heights(measured, "top_height", "measured")
    region = np.asarray(region, dtype=bool)
    if region.shape != m.shape:
        raise ValueError(f"top_height: region shape {region.shape} differs from measured shape {m.shape}")
    hf, hw = TOP_WINDOW[0] // 2, TOP_WINDOW[1] // 2
    padded = np.pad(m, ((hf, hf), (hw, hw)), constant_values=np.nan)
    rows, cols = np.nonzero(region)
    if rows.size == 0:
        return math.nan
    windows = np.lib.stride_tricks.sliding_window_view(padded, TOP_WINDOW)[rows, cols].reshape(rows.size, -1)
    enough = np.isfinite(windows).sum(axis=1) >= TOP_MIN_VALID
    if not enough.any():
        return math.nan
    return float(finite_median(windows[enough], axis=1).max())
