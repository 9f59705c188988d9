"""``max``: the integer row of the column maximum (the baseline every subpixel method improves on)."""

from __future__ import annotations

from typing import Any

import numpy as np

from extractors.columns import Band, ColumnExtractor


class Maximum(ColumnExtractor):
    """Integer argmax per column.

    A clipped plateau (run of equal maxima) reports its midpoint, which may be a half-integer.

    Parameters
    ----------
    threshold, half_width, policy, min_separation
        See :data:`extractors.columns.COMMON_PARAMETERS`; ``half_width`` only places the
        background rows.

    Returns
    -------
    LineResult
        ``rows`` : (W,) float64, integer (or half-integer on plateaus), NaN where no line;
        ``width`` is None.

    References
    ----------
    Fisher, R. B. and Naidu, D. K. (1996), "A comparison of algorithms for subpixel peak
    detection", in *Image Technology*, Springer, pp. 385-404 -- the integer maximum
    ``argmax_r I(r)`` is the reference point of every estimator compared there; its error is
    uniform on [-0.5, 0.5] px (standard deviation 1/sqrt(12) = 0.29 px).
    """

    name = "max"
    description = "integer row of the column maximum (plateau midpoint when clipped)"
    reference = "Fisher & Naidu 1996, A comparison of algorithms for subpixel peak detection"

    def reach(self, params: dict[str, Any]) -> int:
        return 0

    def estimate(self, band: Band, params: dict[str, Any]) -> dict[str, np.ndarray]:
        return {"offset": band.plateau_mid - band.centre}
