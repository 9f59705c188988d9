"""Quantities derived from the truth table, defined once: scoring, scans and the report read them
from here instead of each re-deriving them.

- the *nearest valid crossing* of an extracted row (the scorer's matching rule: a column may hold
  several true crossings, e.g. a line and its reflection; the error is measured to the nearest
  valid one);
- the *true top height* per column (the highest valid crossing: the truth of a range image);
- objects' tops read from a range image live in ``bench.metrics.range_scores.top_height``.
"""

from __future__ import annotations

import numpy as np

from bench.model.truthtable import TruthTable


def nearest_valid(
    truth: TruthTable, line_rows: np.ndarray, states: tuple[str, ...] = ("valid",)
) -> tuple[np.ndarray, np.ndarray]:
    """Per column, the valid true crossing (or one of ``states``) nearest the extracted row.

    Parameters
    ----------
    truth : TruthTable
    line_rows : (W,) float64
        Extracted rows, px; NaN where the extractor reports nothing.

    Returns
    -------
    rows, heights : (W,) float64
        Row (px) and height (mm) of that crossing; NaN where the column has none. (Where no row
        was given the column's first valid crossing is returned: callers mask by what was reported.)
    """
    true_rows, true_height = truth.valid_crossings(states)
    dist = np.abs(np.asarray(line_rows, dtype=np.float64)[:, None] - true_rows)
    dist = np.where(np.isnan(dist), np.inf, dist)
    pick = np.argmin(dist, axis=1)
    idx = np.arange(truth.width)
    return true_rows[idx, pick], true_height[idx, pick]


def column_errors(truth: TruthTable, rows: np.ndarray) -> np.ndarray:
    """(W,) float64 px: extracted row minus its nearest valid true crossing; NaN where the extractor
    reports nothing or the column has no valid crossing."""
    line = np.asarray(rows, dtype=np.float64)
    if line.shape != (truth.width,):
        raise ValueError(f"column_errors: rows has shape {line.shape}, expected ({truth.width},)")
    near_rows, _ = nearest_valid(truth, line)
    return line - near_rows


def signed_errors(
    truth: TruthTable, line_rows: np.ndarray, calibration, states: tuple[str, ...] = ("valid",)
) -> tuple[np.ndarray, np.ndarray]:
    """Per-column signed errors of an extracted line against its nearest valid true crossing.

    Parameters
    ----------
    calibration : bench.model.calibration.Calibration
        Image -> laser plane; measured height = ``calibration.height_mm(col, row)``.
    states : tuple of str
        Truth states the crossings may have (``("edge",)`` for the edge segment).

    Returns
    -------
    err_px, err_mm : (W,) float64
        Extracted row minus true row (px) and measured minus true height (mm); NaN where the
        extractor reports no line or the column has no valid crossing.
    """
    rows = np.asarray(line_rows, dtype=np.float64)
    near_row, near_height = nearest_valid(truth, rows, states)
    cols = np.arange(truth.width, dtype=np.float64)
    measured_height = np.asarray(calibration.height_mm(cols, rows), dtype=np.float64)
    return rows - near_row, measured_height - near_height


def true_top_heights(truth: TruthTable) -> np.ndarray:
    """(W,) float64 mm: per column the highest valid true height; NaN where none (a gap)."""
    out = np.full(truth.width, np.nan)
    valid = truth.state == "valid"
    np.fmax.at(out, truth.cols[valid], truth.height_mm[valid])
    return out
