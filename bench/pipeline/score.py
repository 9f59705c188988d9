"""Scoring an extracted line against the ground truth, per column segment.

One row of ``scores.csv`` per (scene, extractor, segment), columns exactly :data:`SCORE_COLUMNS`.

Definitions (``W`` columns, segments from :meth:`TruthTable.segment_masks`):

n
    Number of image columns in the segment (a property of the truth, filled for every status).
error (px)
    For a column the extractor reports (finite row) in the ``normal`` or ``saturated`` segment:
    extracted row - nearest valid true crossing of that column (signed; positive = lower in the
    image). ``mean_abs_px``, ``bias_px`` (mean signed), ``rms_px``, ``p95_px`` and ``max_px`` (of the
    absolute error) are over the reported columns; NaN when none is reported.
error (mm)
    Measured height ``calibration.height_mm(col, row)`` - true height of the same nearest crossing;
    ``mean_abs_mm`` and ``bias_mm``.
valid_rate
    Share of the segment's columns (all truth-valid) that the extractor reports.
false_detect_rate
    ``shadowed`` only: share of the shadowed columns the extractor reports a line in. NaN for the
    other segments; conversely the error fields and ``valid_rate`` are NaN for ``shadowed``.

edge
    Columns where the sheet's width straddles a depth discontinuity (the truth's ``edge`` state):
    ``valid_rate`` is the share the extractor reports, the errors are against the centre plane's
    crossing where it has one. The row is present only when the frame has edge columns (the
    extruded bench scenes have none, and their tables keep their three rows).

A status other than ``ok`` (``crashed``, ``timeout``, ...) still yields the rows, with ``n``
filled and every metric NaN (empty in the CSV). Empty segments give ``n = 0`` and NaN metrics.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from bench.imageio import write_csv_rows, write_json
from bench.model.calibration import Calibration
from bench.model.truthtable import SEGMENTS, TruthTable

__all__ = [
    "METRIC_COLUMNS",
    "SCORE_COLUMNS",
    "read_scores",
    "score_line",
    "scores_markdown",
    "write_scores",
    "write_scores_json",
]

SCORE_COLUMNS = (
    "scene",
    "extractor",
    "status",
    "segment",
    "n",
    "mean_abs_px",
    "bias_px",
    "rms_px",
    "p95_px",
    "max_px",
    "valid_rate",
    "false_detect_rate",
    "mean_abs_mm",
    "bias_mm",
    "ms_per_frame",
)
METRIC_COLUMNS = SCORE_COLUMNS[5:14]
_TEXT_COLUMNS = ("scene", "extractor", "status", "segment")


def _nearest_valid(
    truth: TruthTable, line_rows: np.ndarray, states: tuple[str, ...] = ("valid",)
) -> tuple[np.ndarray, np.ndarray]:
    """Per column, the valid true crossing nearest the extracted row: (rows, heights), (W,) NaN if none."""
    true_rows, true_height = truth.valid_crossings(states)
    dist = np.abs(line_rows[:, None] - true_rows)
    dist = np.where(np.isnan(dist), np.inf, dist)
    pick = np.argmin(dist, axis=1)
    idx = np.arange(truth.width)
    return true_rows[idx, pick], true_height[idx, pick]


def _error_stats(err_px: np.ndarray, err_mm: np.ndarray) -> dict[str, float]:
    if err_px.size == 0:
        return dict.fromkeys(
            ("mean_abs_px", "bias_px", "rms_px", "p95_px", "max_px", "mean_abs_mm", "bias_mm"), np.nan
        )
    abs_px = np.abs(err_px)
    return {
        "mean_abs_px": float(abs_px.mean(dtype=np.float64)),
        "bias_px": float(err_px.mean(dtype=np.float64)),
        "rms_px": float(np.sqrt(np.mean(err_px * err_px, dtype=np.float64))),
        "p95_px": float(np.percentile(abs_px, 95)),
        "max_px": float(abs_px.max()),
        "mean_abs_mm": float(np.abs(err_mm).mean(dtype=np.float64)),
        "bias_mm": float(err_mm.mean(dtype=np.float64)),
    }


def score_line(
    truth: TruthTable,
    line_rows: np.ndarray | None,
    calibration: Calibration,
    *,
    scene: str,
    extractor: str,
    status: str = "ok",
    ms_per_frame: float = math.nan,
) -> list[dict[str, Any]]:
    """Score one extracted line.

    Parameters
    ----------
    truth : TruthTable
        Ground truth of the frame (W columns).
    line_rows : (W,) float64 or None
        Extracted subpixel rows, NaN where no line; ignored (may be None) when ``status != "ok"``.
    calibration : Calibration
        Image -> laser plane mapping used to turn extracted rows into heights.
    scene, extractor, status : str
        Labels copied into every row.
    ms_per_frame : float
        Extraction time, ms (NaN if unknown).

    Returns
    -------
    list of dict
        Rows (segments ``normal``, ``saturated``, ``shadowed``, and ``edge`` when the frame has edge
        columns) keyed by :data:`SCORE_COLUMNS`.
    """
    if not isinstance(truth, TruthTable):
        raise ValueError(f"score_line: truth must be a TruthTable, got {type(truth).__name__}")
    if not isinstance(calibration, Calibration):
        raise ValueError(f"score_line: calibration must be a Calibration, got {type(calibration).__name__}")
    if not isinstance(status, str) or not status:
        raise ValueError(f"score_line: status must be a non-empty string, got {status!r}")
    masks = truth.segment_masks()
    base = {
        "scene": str(scene),
        "extractor": str(extractor),
        "status": status,
        "ms_per_frame": float(ms_per_frame),
    }

    def row(segment: str, metrics: Mapping[str, float]) -> dict[str, Any]:
        out = {**base, "segment": segment, "n": int(masks[segment].sum())}
        out.update({k: float(metrics.get(k, np.nan)) for k in METRIC_COLUMNS})
        return {k: out[k] for k in SCORE_COLUMNS}

    segments = [s for s in SEGMENTS if s != "edge" or masks["edge"].any()]
    if status != "ok":
        return [row(segment, {}) for segment in segments]

    rows = np.asarray(line_rows, dtype=np.float64)
    if rows.shape != (truth.width,):
        raise ValueError(f"score_line: line_rows has shape {rows.shape}, expected ({truth.width},)")
    reported = np.isfinite(rows)
    near_row, near_height = _nearest_valid(truth, np.where(reported, rows, np.nan))
    cols = np.arange(truth.width, dtype=np.float64)
    measured_height = np.asarray(calibration.height_mm(cols, rows), dtype=np.float64)

    out = []
    for segment in segments:
        mask = masks[segment]
        n = int(mask.sum())
        if segment == "shadowed":
            rate = float(reported[mask].mean()) if n else np.nan
            out.append(row(segment, {"false_detect_rate": rate}))
            continue
        hit = mask & reported
        if segment == "edge":
            edge_row, edge_height = _nearest_valid(truth, np.where(reported, rows, np.nan), ("edge",))
            known = hit & np.isfinite(edge_row)
            metrics = _error_stats(rows[known] - edge_row[known], measured_height[known] - edge_height[known])
            metrics["valid_rate"] = float(hit.sum() / n) if n else np.nan
            out.append(row(segment, metrics))
            continue
        metrics = _error_stats(rows[hit] - near_row[hit], measured_height[hit] - near_height[hit])
        metrics["valid_rate"] = float(hit.sum() / n) if n else np.nan
        out.append(row(segment, metrics))
    return out


# ------------------------------------------------------------------------------------------- files


def write_scores(path_csv: str | os.PathLike, rows: Sequence[Mapping[str, Any]]) -> Path:
    """Write ``scores.csv`` (header :data:`SCORE_COLUMNS`, NaN as empty cells), atomically."""
    return write_csv_rows(path_csv, SCORE_COLUMNS, [{k: r[k] for k in SCORE_COLUMNS} for r in rows])


def write_scores_json(path_json: str | os.PathLike, rows: Sequence[Mapping[str, Any]]) -> Path:
    """Write the score rows as a JSON list of objects (NaN as null), atomically."""
    return write_json(path_json, [{k: r[k] for k in SCORE_COLUMNS} for r in rows])


def read_scores(path_csv: str | os.PathLike) -> list[dict[str, Any]]:
    """Read ``scores.csv`` back: text columns as str, ``n`` as int, metrics as float (empty -> NaN)."""
    with open(path_csv, newline="") as f:
        reader = csv.DictReader(f)
        if tuple(reader.fieldnames or ()) != SCORE_COLUMNS:
            raise ValueError(f"{path_csv}: header must be exactly {','.join(SCORE_COLUMNS)}")
        out = []
        for rec in reader:
            parsed: dict[str, Any] = {}
            for k in SCORE_COLUMNS:
                v = rec[k]
                if k in _TEXT_COLUMNS:
                    parsed[k] = v
                elif k == "n":
                    parsed[k] = int(v)
                else:
                    parsed[k] = float(v) if v != "" else math.nan
            out.append(parsed)
    return out


def _fmt(key: str, value: Any) -> str:
    if key in _TEXT_COLUMNS:
        return str(value)
    if key == "n":
        return str(int(value))
    v = float(value)
    if math.isnan(v):
        return ""
    if key.endswith("_rate"):
        return f"{100 * v:.1f} %"
    if key == "ms_per_frame":
        return f"{v:.2f}"
    return f"{v:.3f}"


def scores_markdown(rows: Sequence[Mapping[str, Any]]) -> str:
    """A Markdown (GitHub) table of score rows: px/mm to 3 decimals, rates in %, NaN blank."""
    header = list(SCORE_COLUMNS)
    lines = [
        "| " + " | ".join(header) + " |",
        "| " + " | ".join("---" if k in _TEXT_COLUMNS else "---:" for k in header) + " |",
    ]
    for r in rows:
        lines.append("| " + " | ".join(_fmt(k, r[k]) for k in header) + " |")
    return "\n".join(lines) + "\n"
