"""The per-segment score table (``scores.csv`` as a table) and which of its cells are best.

Used by each scene's section of the comparison report and by the extract report.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from bench.metrics import score
from bench.reporting.document import Table

__all__ = ["TABLE_COLUMNS", "best_cells", "score_table"]

#: Columns of the score table (``scene`` is the section heading instead).
TABLE_COLUMNS = score.SCORE_COLUMNS[1:]
#: Best = lowest value.
LOWER_IS_BETTER = frozenset(
    {"mean_abs_px", "rms_px", "p95_px", "max_px", "mean_abs_mm", "ms_per_frame", "false_detect_rate"}
    | {"median_abs_px", "gross_errors", "inlier_rms_px"}
)
#: Best = lowest magnitude (a bias is good when near zero, whatever its sign).
NEAR_ZERO_IS_BETTER = frozenset({"bias_px", "bias_mm", "inlier_bias_px"})
HIGHER_IS_BETTER = frozenset({"valid_rate"})


def _best_key(column: str, value: float) -> float:
    if column in NEAR_ZERO_IS_BETTER:
        return abs(value)
    if column in HIGHER_IS_BETTER:
        return -value
    return value


def best_cells(
    rows: Sequence[Mapping[str, Any]], columns: Sequence[str] = TABLE_COLUMNS
) -> set[tuple[int, str]]:
    """Cells holding the best value of their column within their segment.

    Best is the lowest value for errors, times and ``false_detect_rate``, the smallest magnitude
    for biases and the highest ``valid_rate``. Only rows with status ``ok`` and a finite value
    compete; ties are all best. Columns that are not metrics (text, ``n``) never are.

    Parameters
    ----------
    rows : sequence of dict
        Score rows (keys of :data:`bench.metrics.score.SCORE_COLUMNS`).
    columns : sequence of str
        Columns to judge.

    Returns
    -------
    set of (row index, column)
    """
    judged = [c for c in columns if c in LOWER_IS_BETTER | NEAR_ZERO_IS_BETTER | HIGHER_IS_BETTER]
    best: set[tuple[int, str]] = set()
    segments = dict.fromkeys(r.get("segment", "") for r in rows)
    for segment in segments:
        members = [
            i for i, r in enumerate(rows) if r.get("segment", "") == segment and r.get("status") == "ok"
        ]
        for column in judged:
            scored = []
            for i in members:
                v = rows[i].get(column)
                if isinstance(v, int | float) and math.isfinite(v):
                    scored.append((_best_key(column, float(v)), i))
            if not scored:
                continue
            top = min(k for k, _ in scored)
            tol = 1e-12 * max(abs(top), 1.0)
            best.update((i, column) for k, i in scored if k - top <= tol)
    return best


def score_table(rows: Sequence[Mapping[str, Any]], provenance: Mapping[str, Any] | None = None) -> Table:
    """Score rows as a table, ordered by segment then extractor, best cells marked.

    With ``scores.json``'s provenance the ``gross_errors`` header names its threshold and a best
    mean |error| within the bootstrap noise of the runner-up gets ``≈``.
    """
    from bench.metrics.robust_stats import GROSS_ERROR_PX, best_not_significant

    provenance = provenance or {}
    order = {s: i for i, s in enumerate(("normal", "saturated", "shadowed"))}
    ordered = sorted(rows, key=lambda r: (order.get(r["segment"], 9), r["extractor"]))
    best = best_cells(ordered)
    cols = list(TABLE_COLUMNS)
    comps = provenance.get("comparisons")
    ties = best_not_significant(ordered, comps) if isinstance(comps, list) else {}
    cells = []
    for r in ordered:
        row = [score._fmt(c, r[c]) for c in cols]
        tie = ties.get(r["segment"])
        if tie and tie["best"] == r["extractor"]:
            row[cols.index("mean_abs_px")] += " ≈"
        cells.append(row)
    gross_px = provenance.get("gross_error_px", GROSS_ERROR_PX)
    return Table(
        header=[score.column_header(c, gross_px) for c in cols],
        cells=cells,
        best={(i, cols.index(c)) for i, c in best},
        numeric={j for j, c in enumerate(cols) if c not in ("extractor", "status", "segment")},
    )
