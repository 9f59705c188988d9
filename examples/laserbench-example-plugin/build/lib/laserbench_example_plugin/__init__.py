"""Example laserbench extractors: a plain function and a full ``Extractor`` class.

Both find, per column, the midpoint of the samples above a fraction of the column's peak
height; ``level_crossing`` interpolates the two crossings of that level to subpixel precision.
Row coordinates: pixel centres at integers.
"""

from __future__ import annotations

import numpy as np

from extractors.base import Extractor, ExtractorInputError, LineResult, Parameter, check_image, check_roi


def half_max_midpoint(image):
    """Midpoint of the first and last rows at or above half the column maximum (integer/half px)."""
    a = np.asarray(image, dtype=np.float64)
    low = a.min(axis=0)
    high = a.max(axis=0)
    above = a >= (low + 0.5 * (high - low))[None, :]
    first = above.argmax(axis=0)
    last = a.shape[0] - 1 - above[::-1].argmax(axis=0)
    rows = 0.5 * (first + last)
    # No line: a flat column has no contrast at all.
    rows[high <= low] = np.nan
    return rows


class LevelCrossing(Extractor):
    """Midpoint of the two subpixel crossings of ``level`` x the column's peak height.

    Parameters
    ----------
    level : float
        Fraction of the height above the column minimum (0 < level < 1).
    min_contrast : float
        Columns whose maximum - minimum is below this (counts) are NaN.

    Returns
    -------
    LineResult
        ``rows`` (W,) px, NaN where no line; ``width`` the distance between the crossings (px).
    """

    name = "level_crossing"
    description = "midpoint of the subpixel crossings of a fraction of the column's peak height"
    reference = "example plugin (no publication)"
    parameters = (
        Parameter("level", 0.5, "crossing level as a fraction of the column's height"),
        Parameter("min_contrast", 10.0, "minimum column max - min (counts); below it the column is NaN"),
    )

    def extract(self, image, *, roi=None, saturation_level=None, **params):
        img = check_image(image)
        p = self.resolve_params(params)
        if not 0.0 < float(p["level"]) < 1.0:
            raise ExtractorInputError(f"level_crossing: level must be in (0, 1), got {p['level']!r}")
        lo, hi = check_roi(roi, img.shape[0])
        a = img[lo:hi].astype(np.float64)
        h, w = a.shape
        cols = np.arange(w)
        low, high = a.min(axis=0), a.max(axis=0)
        lvl = low + float(p["level"]) * (high - low)
        above = a >= lvl[None, :]
        first = above.argmax(axis=0)
        last = h - 1 - above[::-1].argmax(axis=0)

        def crossing(inner, outer):
            # Linear interpolation between the sample above the level and its outer neighbour.
            ok = (outer >= 0) & (outer < h)
            o = np.clip(outer, 0, h - 1)
            ya, yb = a[inner, cols], a[o, cols]
            with np.errstate(invalid="ignore", divide="ignore"):
                frac = np.where(ok & (ya != yb), (ya - lvl) / (ya - yb), 0.0)
            return inner + (outer - inner) * frac

        top, bottom = crossing(first, first - 1), crossing(last, last + 1)
        rows = lo + 0.5 * (top + bottom)
        rows[(high - low) < float(p["min_contrast"])] = np.nan
        sat = np.inf if saturation_level is None else float(saturation_level)
        if saturation_level is None and np.issubdtype(img.dtype, np.integer):
            sat = float(np.iinfo(img.dtype).max)
        ok = np.isfinite(rows)
        return LineResult(
            rows=rows,
            peak=np.where(ok, high, np.nan),
            width=np.where(ok, bottom - top, np.nan),
            saturated=ok & (high >= sat),
        )
