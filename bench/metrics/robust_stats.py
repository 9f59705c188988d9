"""Error statistics that one gross column cannot hijack, and paired comparisons of extractors.

A single column where an extractor picks the wrong line (the belt 35 px beside a shadow edge)
turns every rms into ~1.4 px and hides the sub-pixel differences the bench is for. So beside the
plain mean / rms (:mod:`bench.metrics.score`) each segment gets

``median_abs_px``    median of |error| over the reported columns, px;
``gross_errors``     count of reported columns with |error| > ``gross_px`` (default
                     :data:`GROSS_ERROR_PX`), i.e. a wrong line rather than a poor centre;
``inlier_rms_px``    rms error of the other columns, px (never above ``rms_px``);
``inlier_bias_px``   their mean signed error, px.

Whether one extractor's mean |error| really beats another's is judged by a paired bootstrap over
the columns both report (:func:`compare_extractors`): the columns are resampled with replacement,
the same columns for both extractors, so the scene's shared difficulty cancels and only the
difference between the extractors varies.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from bench.metrics.pareto import pareto_front

__all__ = [
    "BOOTSTRAP_RESAMPLES",
    "COMPARED_SEGMENTS",
    "GROSS_ERROR_PX",
    "ROBUST_COLUMNS",
    "best_not_significant",
    "gross_rate",
    "pareto_ranking",
    "compare_extractors",
    "finite_median",
    "robust_error_stats",
]

#: |error| above this is a gross error (a wrong line, not a poor centre), px.
GROSS_ERROR_PX = 1.0
#: Per-segment robust fields, in the order they appear in ``scores.csv``.
ROBUST_COLUMNS = ("median_abs_px", "gross_errors", "inlier_rms_px", "inlier_bias_px")
#: Bootstrap resamples per comparison (the 95 % bounds move by ~0.01 of their width between seeds).
BOOTSTRAP_RESAMPLES = 2000
#: Seed of the bootstrap, fixed so that a rerun writes the same intervals.
BOOTSTRAP_SEED = 20260
#: Segments whose errors are compared (the shadowed segment has no errors).
COMPARED_SEGMENTS = ("normal", "saturated")


def finite_median(values: np.ndarray, axis: int = 0) -> np.ndarray:
    """The median of the finite values of ``values`` along ``axis``, NaN where none is finite.

    ``np.nanmedian`` bit for bit (the mean of the two middle values, as ``(lo + hi) / 2``), from
    one sort and without its All-NaN warning: for short axes (a handful of offsets, a 5 x 5
    window) many times faster than ``np.nanmedian``, which falls back to a per-row loop there.
    """
    values = np.moveaxis(np.asarray(values, dtype=np.float64), axis, 0)
    ordered = np.sort(values, axis=0)  # NaN sorts last
    count = np.isfinite(values).sum(axis=0)
    safe = np.maximum(count, 1)
    lo = np.take_along_axis(ordered, ((safe - 1) // 2)[None], axis=0)[0]
    hi = np.take_along_axis(ordered, (safe // 2)[None], axis=0)[0]
    with np.errstate(invalid="ignore"):
        return np.where(count > 0, (lo + hi) / 2, np.nan)


def robust_error_stats(err_px: np.ndarray, gross_px: float = GROSS_ERROR_PX) -> dict[str, float]:
    """Robust statistics of one segment's errors.

    Parameters
    ----------
    err_px : (N,) float
        Signed errors of the reported columns, px (finite).
    gross_px : float
        Gross-error threshold, px (> 0).

    Returns
    -------
    dict
        :data:`ROBUST_COLUMNS`; NaN when ``N = 0`` (``gross_errors`` then NaN too) and the inlier
        fields NaN when every column is a gross error.
    """
    err = np.asarray(err_px, dtype=np.float64)
    if err.size == 0:
        return dict.fromkeys(ROBUST_COLUMNS, math.nan)
    abs_err = np.abs(err)
    gross = abs_err > gross_px
    inliers = err[~gross]
    return {
        "median_abs_px": float(np.median(abs_err)),
        "gross_errors": float(gross.sum()),
        "inlier_rms_px": float(np.sqrt(np.mean(inliers * inliers))) if inliers.size else math.nan,
        "inlier_bias_px": float(inliers.mean()) if inliers.size else math.nan,
    }


def compare_extractors(
    errors: Mapping[str, Mapping[str, np.ndarray]],
    *,
    gross_px: float | None = None,
    resamples: int = BOOTSTRAP_RESAMPLES,
) -> list[dict[str, Any]]:
    """Paired bootstrap of mean |error| for every pair of extractors, per segment.

    One set of column resamples serves every pair of a segment: a resample is a row of counts
    ``C`` (R, N) of how often each of the segment's N columns was drawn, and the resampled mean
    difference of a pair is ``C @ (d m) / C @ m``, with ``d`` the per-column difference of |error|
    and ``m`` the columns both report: all pairs in one matrix product instead of a gather per
    pair (10 extractors on 640 columns: 90 comparisons in ~0.1-0.4 s instead of ~3 s).

    Parameters
    ----------
    errors : dict name -> dict segment -> (W,) float
        Per-column signed error (px) of each extractor, NaN where it reports no line or the column
        is outside the segment (as :func:`bench.metrics.derived.signed_errors` gives, masked).
    gross_px : float or None
        None: every column both report is compared. A threshold: columns where either extractor
        has a gross error are left out too (then the comparison is of the inlier centres).

    Returns
    -------
    list of dict
        ``{"a", "b", "segment", "n", "diff_mean_abs_px", "ci95": [lo, hi], "significant"}`` for
        each pair (``a`` before ``b`` in the input order) and segment of :data:`COMPARED_SEGMENTS`
        with at least one shared column; ``diff = mean|err_a| - mean|err_b|`` over the shared
        columns; ``significant``: the interval excludes 0.
    """
    rng = np.random.default_rng(BOOTSTRAP_SEED)
    out = []
    for segment in COMPARED_SEGMENTS:
        present = {n: np.asarray(e[segment], dtype=np.float64) for n, e in errors.items() if segment in e}
        pairs, diffs, masks = [], [], []
        for a, b in itertools.combinations(list(present), 2):
            ea, eb = present[a], present[b]
            both = np.isfinite(ea) & np.isfinite(eb)
            if gross_px is not None:
                both &= (np.abs(np.nan_to_num(ea)) <= gross_px) & (np.abs(np.nan_to_num(eb)) <= gross_px)
            if both.any():
                pairs.append((a, b))
                diffs.append(np.where(both, np.abs(ea) - np.abs(eb), 0.0))
                masks.append(both)
        if not pairs:
            continue
        # Columns of the segment: those any pair compares.
        cols = np.flatnonzero(np.any(masks, axis=0))
        d = np.stack(diffs, axis=1)[cols]  # (N, P)
        m = np.stack(masks, axis=1)[cols].astype(np.float64)
        n_cols = cols.size
        draws = rng.integers(0, n_cols, size=(resamples, n_cols)) + n_cols * np.arange(resamples)[:, None]
        counts = np.bincount(draws.ravel(), minlength=resamples * n_cols).reshape(resamples, n_cols)
        counts = counts.astype(np.float64)
        with np.errstate(invalid="ignore", divide="ignore"):
            means = (counts @ d) / (counts @ m)  # (R, P); NaN where a resample misses a pair's columns
        # (2, P); nanpercentile loops in Python, so only when some resample missed a pair's columns.
        pct = np.nanpercentile if np.isnan(means).any() else np.percentile
        bounds = pct(means, [2.5, 97.5], axis=0)
        for k, (a, b) in enumerate(pairs):
            n = int(m[:, k].sum())
            diff = float(d[:, k].sum() / n)
            lo, hi = bounds[:, k]
            out.append(
                {
                    "a": a,
                    "b": b,
                    "segment": segment,
                    "n": n,
                    "diff_mean_abs_px": diff,
                    "ci95": [float(lo), float(hi)],
                    "significant": bool(lo > 0 or hi < 0),
                }
            )
    return out


def best_not_significant(
    rows: Sequence[Mapping[str, Any]], comparisons: Sequence[Mapping[str, Any]], key: str = "mean_abs_px"
) -> dict[str, dict[str, Any]]:
    """Per segment, the best extractor by ``key`` whose lead over the runner-up is not significant.

    Parameters
    ----------
    rows : score rows (``extractor``, ``segment``, ``status`` and ``key``).
    comparisons : entries of :func:`compare_extractors`.

    Returns
    -------
    dict segment -> ``{"best", "runner_up", "diff_mean_abs_px", "ci95"}`` only for segments where
    the 95 % interval of best minus runner-up includes 0 (a tie within the noise).
    """
    by_pair = {(c["segment"], c["a"], c["b"]): c for c in comparisons}
    out = {}
    for segment in dict.fromkeys(r["segment"] for r in rows):
        ranked = sorted(
            (
                (float(r[key]), r["extractor"])
                for r in rows
                if r["segment"] == segment
                and r.get("status") == "ok"
                and isinstance(r.get(key), int | float)
                and math.isfinite(r[key])
            ),
        )
        if len(ranked) < 2:
            continue
        (_, best), (_, second) = ranked[0], ranked[1]
        comp = by_pair.get((segment, best, second))
        sign = 1.0
        if comp is None:
            comp, sign = by_pair.get((segment, second, best)), -1.0
        if comp is None or comp["significant"]:
            continue
        lo, hi = comp["ci95"]
        out[segment] = {
            "best": best,
            "runner_up": second,
            "diff_mean_abs_px": sign * comp["diff_mean_abs_px"],
            "ci95": sorted([sign * lo, sign * hi]),
        }
    return out


def gross_rate(row: Mapping[str, Any]) -> float:
    """Share of a segment's reported columns that are gross errors (NaN when none is reported)."""
    n, rate, gross = row.get("n"), row.get("valid_rate"), row.get("gross_errors")
    try:
        reported = float(n) * float(rate)
        return float(gross) / reported if reported > 0 else math.nan
    except (TypeError, ValueError):
        return math.nan


def pareto_ranking(rows: Sequence[Mapping[str, Any]], segment: str = "normal") -> list[dict[str, Any]]:
    """Extractors of one segment ranked by inlier rms, with the gross-error rate beside it.

    Parameters
    ----------
    rows : score rows (:data:`bench.metrics.score.SCORE_COLUMNS`), status ``ok`` ones used.

    Returns
    -------
    list of dict, best first
        ``{"extractor", "inlier_rms_px", "gross_rate", "ms_per_frame", "on_front"}``; ``on_front``:
        no other extractor is both faster and lower in inlier rms (the time/error Pareto front).
        Rows without a finite inlier rms are left out.
    """
    pts = [
        {
            "extractor": r["extractor"],
            "inlier_rms_px": float(r["inlier_rms_px"]),
            "gross_rate": gross_rate(r),
            "ms_per_frame": float(r.get("ms_per_frame", math.nan)),
        }
        for r in rows
        if r.get("segment") == segment
        and r.get("status") == "ok"
        and isinstance(r.get("inlier_rms_px"), int | float)
        and math.isfinite(r["inlier_rms_px"])
    ]
    pts.sort(key=lambda p: p["inlier_rms_px"])
    front = set(pareto_front([p["ms_per_frame"] for p in pts], [p["inlier_rms_px"] for p in pts]))
    for i, p in enumerate(pts):
        p["on_front"] = i in front
    return pts
