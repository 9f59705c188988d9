"""The calibration's share of a scan's height error: the same measured rows through two maps.

A scan measured with a fitted calibration (``laserbench calibrate``) carries two errors: the
extractor's (where on the image the line is) and the calibration's (where that image point is on
the laser plane). Both maps see the *same* measured rows of the same frames, so converting those
rows once with the fitted map and once with the scene's true map, and comparing each with the
ray-cast truth, separates them without another render:

``fitted``      |fitted_map(col, row) - truth| : what the user gets
``true``        |true_map(col, row) - truth|   : the extractor alone
``difference``  fitted minus true (mean and p95 of |error|): what the calibration adds

The comparison is per native pixel (frame k, image column c), over the pixels where both maps give
a finite height, the truth is valid and the pixel is not a step edge. numpy only.
"""

from __future__ import annotations

import numpy as np

__all__ = ["budget"]


def _stats(err: np.ndarray) -> dict:
    a = np.abs(err)
    if not a.size:
        return {"mean_abs_mm": None, "p95_abs_mm": None, "bias_mm": None}
    return {
        "mean_abs_mm": float(a.mean()),
        "p95_abs_mm": float(np.percentile(a, 95)),
        "bias_mm": float(err.mean()),
    }


def budget(
    fitted_mm: np.ndarray, true_map_mm: np.ndarray, truth_mm: np.ndarray, edge: np.ndarray | None = None
) -> dict:
    """The calibration error budget of one scan (``scan_scores.json`` ``"calibration_budget"``).

    Parameters
    ----------
    fitted_mm : (F, W) float, heights of the measured rows through the fitted map, mm (NaN none)
    true_map_mm : (F, W) float, the same rows through the scene's true map, mm (NaN none)
    truth_mm : (F, W) float, the ray-cast truth, mm (NaN where it has no valid crossing)
    edge : (F, W) bool or None, step-edge pixels, left out

    Returns
    -------
    dict
        ``pixels`` compared; ``fitted`` and ``true``: ``mean_abs_mm``, ``p95_abs_mm``, ``bias_mm``;
        ``difference``: fitted minus true of ``mean_abs_mm`` and ``p95_abs_mm``;
        ``map_rms_mm``: rms of fitted minus true height over those pixels (the maps' disagreement).
        Values are None when no pixel compares.
    """
    f, t, truth = (np.asarray(a, dtype=np.float64) for a in (fitted_mm, true_map_mm, truth_mm))
    m = np.isfinite(f) & np.isfinite(t) & np.isfinite(truth)
    if edge is not None:
        m &= ~np.asarray(edge, dtype=bool)
    fitted, true = _stats(f[m] - truth[m]), _stats(t[m] - truth[m])
    diff = {k: (None if fitted[k] is None else fitted[k] - true[k]) for k in ("mean_abs_mm", "p95_abs_mm")}
    return {
        "pixels": int(m.sum()),
        "grid": "native (frame x image column)",
        "fitted": fitted,
        "true": true,
        "difference": diff,
        "map_rms_mm": float(np.sqrt(np.mean((f[m] - t[m]) ** 2))) if m.any() else None,
    }
