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
robust error (px)
    ``median_abs_px``, ``gross_errors`` (count of |error| > ``gross_px``, 1 px by default),
    ``inlier_rms_px`` and ``inlier_bias_px`` (gross errors left out): see
    :mod:`bench.metrics.robust_stats`.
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

from bench import markdown
from bench.fileio import csv_text, write_csv_rows
from bench.metrics import derived
from bench.metrics.robust_stats import GROSS_ERROR_PX, ROBUST_COLUMNS, robust_error_stats
from bench.model.calibration import Calibration
from bench.model.truthtable import SEGMENTS, TruthTable

__all__ = [
    "GROSS_ERROR_PX",
    "METRIC_COLUMNS",
    "SCORE_COLUMNS",
    "column_header",
    "read_scores",
    "score_line",
    "scores_markdown",
    "write_scores",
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
    *ROBUST_COLUMNS,
    "valid_rate",
    "false_detect_rate",
    "mean_abs_mm",
    "bias_mm",
    "ms_per_frame",
)
METRIC_COLUMNS = SCORE_COLUMNS[5:-1]
_TEXT_COLUMNS = ("scene", "extractor", "status", "segment")


def _error_stats(err_px: np.ndarray, err_mm: np.ndarray, gross_px: float) -> dict[str, float]:
    robust = robust_error_stats(err_px, gross_px)
    if err_px.size == 0:
        return (
            dict.fromkeys(
                ("mean_abs_px", "bias_px", "rms_px", "p95_px", "max_px", "mean_abs_mm", "bias_mm"), np.nan
            )
            | robust
        )
    abs_px = np.abs(err_px)
    return robust | {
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
    gross_px: float = GROSS_ERROR_PX,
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
    gross_px : float
        |error| above which a column counts in ``gross_errors`` and leaves the inlier fields, px.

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
    if not (isinstance(gross_px, int | float) and math.isfinite(gross_px) and gross_px > 0):
        raise ValueError(f"score_line: gross_px must be a number > 0 (px), got {gross_px!r}")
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
    err_px, err_mm = derived.signed_errors(truth, rows, calibration)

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
            # Where the sheet straddles a depth jump, the truth's crossings are the edge ones.
            edge_px, edge_mm = derived.signed_errors(truth, rows, calibration, states=("edge",))
            known = hit & np.isfinite(edge_px)
            metrics = _error_stats(edge_px[known], edge_mm[known], float(gross_px))
            metrics["valid_rate"] = float(hit.sum() / n) if n else np.nan
            out.append(row(segment, metrics))
            continue
        metrics = _error_stats(err_px[hit], err_mm[hit], float(gross_px))
        metrics["valid_rate"] = float(hit.sum() / n) if n else np.nan
        out.append(row(segment, metrics))
    return out


# ------------------------------------------------------------------------------------------- files


def write_scores(path_csv: str | os.PathLike, rows: Sequence[Mapping[str, Any]]) -> Path:
    """Write ``scores.csv`` (header :data:`SCORE_COLUMNS`, NaN as empty cells), atomically."""
    return write_csv_rows(path_csv, SCORE_COLUMNS, [{k: r[k] for k in SCORE_COLUMNS} for r in rows])


def scores_text(rows: Sequence[Mapping[str, Any]]) -> str:
    """The text :func:`write_scores` writes for ``rows``."""
    return csv_text(SCORE_COLUMNS, [{k: r[k] for k in SCORE_COLUMNS} for r in rows])


def read_scores(path_csv: str | os.PathLike) -> list[dict[str, Any]]:
    """Read ``scores.csv`` back: text columns as str, ``n`` as int, metrics as float (empty -> NaN).

    A table written before the robust columns existed (header :data:`SCORE_COLUMNS` without
    :data:`bench.metrics.robust_stats.ROBUST_COLUMNS`) reads with those fields NaN.
    """
    older = tuple(k for k in SCORE_COLUMNS if k not in ROBUST_COLUMNS)
    with open(path_csv, newline="") as f:
        reader = csv.DictReader(f)
        if tuple(reader.fieldnames or ()) not in (SCORE_COLUMNS, older):
            raise ValueError(f"{path_csv}: header must be exactly {','.join(SCORE_COLUMNS)}")
        out = []
        for rec in reader:
            parsed: dict[str, Any] = {}
            for k in SCORE_COLUMNS:
                v = rec.get(k, "")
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
    if key == "gross_errors":
        return str(int(v))
    if key.endswith("_rate"):
        return f"{100 * v:.1f} %"
    if key == "ms_per_frame":
        return f"{v:.2f}"
    return f"{v:.3f}"


def column_header(key: str, gross_px: float = GROSS_ERROR_PX) -> str:
    """Table header of a score column: ``gross_errors`` names its threshold."""
    return f"gross_errors (>{gross_px:g} px)" if key == "gross_errors" else key


def scores_markdown(
    rows: Sequence[Mapping[str, Any]],
    *,
    gross_px: float = GROSS_ERROR_PX,
    ties: Mapping[str, Mapping[str, Any]] | None = None,
) -> str:
    """A Markdown (GitHub) table of score rows: px/mm to 3 decimals, rates in %, NaN blank.

    ``ties`` (from :func:`bench.metrics.robust_stats.best_not_significant`): per segment a best
    extractor whose lead in mean |error| over the runner-up is within the bootstrap noise; its
    ``mean_abs_px`` cell gets a ``≈`` mark and a note under the table says so.
    """
    ties = ties or {}
    header = list(SCORE_COLUMNS)
    numeric = [j for j, k in enumerate(header) if k not in _TEXT_COLUMNS]
    cells = []
    for r in rows:
        row = []
        for k in header:
            text = _fmt(k, r[k])
            tie = ties.get(r["segment"])
            if k == "mean_abs_px" and tie and tie["best"] == r["extractor"]:
                text += " ≈"
            row.append(text)
        cells.append(row)
    notes = [
        f"≈ {segment}: best mean |error| {t['best']} is not significantly better than {t['runner_up']} "
        f"(paired bootstrap over columns: difference {t['diff_mean_abs_px']:+.4f} px, "
        f"95 % interval [{t['ci95'][0]:+.4f}, {t['ci95'][1]:+.4f}] px holds 0)."
        for segment, t in ties.items()
    ]
    table = markdown.table([column_header(k, gross_px) for k in header], cells, numeric=numeric)
    return table + ("\n" + "\n\n".join(notes) + "\n" if notes else "")
