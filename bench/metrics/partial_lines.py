"""Lines cut by a shadow or an occlusion boundary: weak columns at the border of a gap.

Where a laser shadow or a camera occlusion boundary crosses a pixel, only part of the pixel's
footprint sees the line, and the boundary runs across the line in the image (it follows the scan
direction on the part, which the camera images along its rows). The lit part of that column's
line is then cut on a slant, and its centre is biased: on a designed plate the column beside the
laser shadow read 0.6-1.3 mm below the belt. The column's peak gives it away: it is weaker than
the columns beyond it, on the side away from the gap.

Rule (:func:`cut_at_gap`): a column next to a gap (a column with no line) in the same profile is
a cut line when its peak is below :data:`CUT_PEAK_FRACTION` of the median peak of the
:data:`CUT_REACH` valid columns beyond it. A scan judges it twice (:func:`cut_lines`): by the
extractor's peak and by the brightest recorded pixel at the line. A Gaussian fitted to the lit
half of a line can put a full-height peak past its last lit row (a designed plate's border column
then read 1.28 mm below the belt with its fitted peak level with its neighbours'), while the
recorded pixel alone missed other cut lines (scan_target's rms 0.227 -> 0.250 mm). Such a point
is not a measurement: invalid, counted apart. Full columns vary by the speckle contrast (0.1 in
the bench's scenes), so a few whole lines at gap borders are dropped too; that is the price of
never reporting a cut one.

numpy only.
"""

from __future__ import annotations

import numpy as np

from bench.metrics.robust_stats import finite_median

#: A border column whose peak is below this fraction of its neighbours' is a cut line.
CUT_PEAK_FRACTION = 0.9
#: How many valid columns beyond the border column make its reference.
CUT_REACH = 4


def cut_lines(rows: np.ndarray, *peak_sets: np.ndarray) -> np.ndarray:
    """(F, W) bool: :func:`cut_at_gap` by each of ``peak_sets`` ((F, W) counts each, e.g. the
    extractor's peaks and the recorded ones), cut where any of them says so."""
    cut = np.zeros(np.shape(rows), dtype=bool)
    for peaks in peak_sets:
        cut |= cut_at_gap(rows, peaks)
    return cut


def cut_at_gap(
    rows: np.ndarray, peaks: np.ndarray, *, fraction: float = CUT_PEAK_FRACTION, reach: int = CUT_REACH
) -> np.ndarray:
    """(F, W) bool: the columns whose line a gap boundary cuts (see the module docstring).

    Parameters
    ----------
    rows : (F, W) float, px, NaN where no line
    peaks : (F, W) float, counts above background (the extractor's peak), NaN unknown
    fraction, reach : the rule's two numbers
    """
    rows = np.asarray(rows, dtype=np.float64)
    peaks = np.asarray(peaks, dtype=np.float64)
    if rows.shape != peaks.shape or rows.ndim != 2:
        raise ValueError(
            f"cut_at_gap: rows and peaks must be one (F, W) shape, got {rows.shape}, {peaks.shape}"
        )
    valid = np.isfinite(rows) & np.isfinite(peaks)
    f, w = rows.shape
    cut = np.zeros((f, w), dtype=bool)
    if w < reach + 2:
        return cut
    vals = np.where(valid, peaks, np.nan)
    for side in (-1, 1):  # the gap on the left (side -1) or on the right (side +1)
        gap = np.zeros((f, w), dtype=bool)
        if side < 0:
            gap[:, 1:] = ~valid[:, :-1]
        else:
            gap[:, :-1] = ~valid[:, 1:]
        # Only the border columns are judged (a few per profile). The reference: the median of
        # the `reach` columns on the far side of each.
        fi, ci = np.nonzero(valid & gap)
        src = ci[:, None] - side * np.arange(1, reach + 1)  # (m, reach) columns beyond
        inside = (src >= 0) & (src < w)
        beyond = np.where(inside, vals[fi[:, None], np.clip(src, 0, w - 1)], np.nan)
        enough = np.isfinite(beyond).sum(axis=1) >= max(1, reach // 2)
        fi, ci = fi[enough], ci[enough]
        cut[fi, ci] |= peaks[fi, ci] < fraction * finite_median(beyond[enough], axis=1)
    return cut
