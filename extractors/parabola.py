"""``parabola``: three-point parabola through the maximum and its two neighbours."""

from __future__ import annotations

from typing import Any

import numpy as np

from extractors.columns import Band, ColumnExtractor


class Parabola(ColumnExtractor):
    """Vertex of the parabola through ``(p-1, a)``, ``(p, b)``, ``(p+1, c)``::

        r = p + (a - c) / (2 (a - 2 b + c))

    Background-free (a constant offset cancels). Biased for a Gaussian line: the error is
    periodic in the subpixel phase, largest near phase +-0.25 px and at small sigma.

    Parameters
    ----------
    threshold, half_width, policy, min_separation
        See :data:`extractors.columns.COMMON_PARAMETERS`; ``half_width`` only places the
        background rows.

    Returns
    -------
    LineResult
        ``rows`` : (W,) float64 px, NaN where no line; ``width`` is None.

    References
    ----------
    Fisher, R. B. and Naidu, D. K. (1996), "A comparison of algorithms for subpixel peak
    detection", in *Image Technology*, Springer, pp. 385-404 -- parabolic (quadratic)
    interpolation of the peak, the equation above.
    """

    name = "parabola"
    description = "vertex of the parabola through the maximum and its two neighbours"
    reference = "Fisher & Naidu 1996, A comparison of algorithms for subpixel peak detection"

    def reach(self, params: dict[str, Any]) -> int:
        return 1

    def estimate(self, band: Band, params: dict[str, Any]) -> dict[str, np.ndarray]:
        vals, valid, _ = band.window(1)
        a, b, c = vals
        denom = a - 2.0 * b + c
        with np.errstate(invalid="ignore", divide="ignore"):
            off = np.where(denom < 0, (a - c) / (2.0 * denom), 0.0)
        # A flat top (clipped plateau, denom == 0) keeps the plateau midpoint; a missing neighbour
        # (ROI edge) leaves the integer peak.
        off = np.where(denom == 0, band.plateau_mid - band.centre, off)
        off = np.where(valid.all(axis=0), off, 0.0)
        off[denom > 0] = np.nan
        return {"offset": off}
