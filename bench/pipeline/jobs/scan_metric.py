"""What a scan's frames add up to in millimetres: object tops, the rectified truth, each point's
predicted sigma, and the note the per-column image carries (``bench.pipeline.jobs.scan`` calls
these once the frames are in)."""

from __future__ import annotations

import numpy as np

from bench.metrics import point_sigma
from bench.metrics.range_scores import top_height
from bench.metrics.rangeimage import SCAN_RESOLUTION_Z_MM, RangeImage
from bench.metrics.rectify import rectify
from bench.metrics.scan_geometry import scan_points

#: Truth heights above this (mm) belong to an object riding the belt, not to the belt.
OBJECT_MIN_HEIGHT_MM = 1.0


def object_tops(image: RangeImage, truth: np.ndarray, moving: dict, edge: np.ndarray) -> dict:
    """Per riding shape: its top read from the range image (``range_scores.top_height``) against
    the true top, over the pixels whose truth lies on it (above the belt, within its x and y
    extent at rest, 5 mm margin). Read on the native grid, where a pixel's truth is its own: on the
    rectified grid a gross outlier moves to where its wrong height puts it, over another surface.
    Step-edge pixels are left out of the reading (they are scored in the ``edge`` segment)."""
    x, y = image.x_mm[None, :], image.y_mm[:, None]  # native row k: y = -s_k, the rest frame
    measured_heights = np.where(edge, np.nan, image.heights_mm)
    out = {}
    for key, vertices in moving.items():
        (x0, y0, _), (x1, y1, _) = vertices.min(axis=0) - 5.0, vertices.max(axis=0) + 5.0
        region = (truth > OBJECT_MIN_HEIGHT_MM) & (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)
        if not region.any():
            continue
        measured = top_height(measured_heights, region)
        true_top = float(truth[region].max())
        out[key.split(".")[0]] = {
            "top_mm": measured,
            "truth_top_mm": true_top,
            "error_mm": measured - true_top,
        }
    return out


def rectified_truth(calibration, plane, motion, grid, rule, points, truth_rows, truth_heights, edge):
    """The truth on the rectified grid: (heights (H, W') mm NaN invalid, edge (H, W') bool).

    A pixel's true height goes into the cell its measured point fell in (so a cell boundary
    between the measured and the true position, a fraction of a pixel apart, does not count as a
    false hole next to a filled one); a pixel measured nowhere goes where its true crossing lies.
    """
    f, w = truth_heights.shape
    at = np.full((f, w, 2), np.nan)
    at[points["frame"], points["col"]] = np.column_stack([points["x_mm"], points["y_mm"]])
    true_pts = scan_points(calibration, plane, truth_rows, motion, keep=np.isfinite(truth_heights))
    unmeasured = np.isnan(at[true_pts["frame"], true_pts["col"], 0])
    fr, co = true_pts["frame"][unmeasured], true_pts["col"][unmeasured]
    at[fr, co] = np.column_stack([true_pts["x_mm"][unmeasured], true_pts["y_mm"][unmeasured]])
    frame, col = np.nonzero(np.isfinite(truth_heights) & np.isfinite(at[..., 0]))
    x, y = at[frame, col, 0], at[frame, col, 1]
    heights, source = rectify(x, y, truth_heights[frame, col], grid, rule=rule)
    flags = edge[frame, col]
    return heights, np.where(source >= 0, flags[np.maximum(source, 0)], False)


def point_sigmas(
    points, calibration, line_rows, line_model, line_flags, cut, heights, settings, extractor, render_noise
):
    """(sigma_mm (N,) NaN flagged, flags (N,) int) of the measured points
    (``bench.metrics.point_sigma``): the line model of each point's column (with its row bound
    ``line_model["row_sigma_px"]`` when the scan computed it frame by frame), the calibration's
    sensitivity at its row, the settings the frames were exposed with, the extractor's measured
    efficiency and the range image's height step."""
    from bench.metrics import efficiency

    f, c = points["frame"], points["col"]
    flags = line_flags[f, c].copy()
    flags |= np.where(cut[f, c], point_sigma.FLAGS["cut"], 0)
    flags |= np.where(point_sigma.edge_flags(heights)[f, c], point_sigma.FLAGS["edge"], 0)
    sensitivity = point_sigma.sensitivity_px_per_mm(calibration, c.astype(np.float64), line_rows[f, c])
    return point_sigma.point_sigma_mm(
        line_model["peak"][f, c],
        line_model["width"][f, c],
        line_model["background"][f, c],
        settings,
        sensitivity,
        efficiency=efficiency.efficiency(extractor),
        resolution_z_mm=SCAN_RESOLUTION_Z_MM,
        flags=flags,
        render_noise=render_noise,
        row_px=line_model["row_sigma_px"][f, c] if "row_sigma_px" in line_model else None,
    )


def native_note(row: float) -> dict:
    """What the per-column image's x and y mean (range_native.json)."""
    return {
        "x_note": f"x = col * resolution_x + offset_x holds at image row {row:g} only (one row's scale); "
        "metric x is in range.json (rectified) and cloud.ply",
        "y_note": "row k is frame k; y = -(start + k * step) is the world y of a vertical sheet at y = 0",
    }
