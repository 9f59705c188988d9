"""``cog``: background-subtracted centre of gravity over a window around the column maximum."""

from __future__ import annotations

from typing import Any

import numpy as np

from extractors import kernels
from extractors.columns import Band, ColumnExtractor


class CentreOfGravity(ColumnExtractor):
    """Centre of gravity (first moment) of the background-subtracted window.

    With weights ``w_k = max(I(p + k) - b, 0)`` over ``k = -h .. h`` (``p`` integer peak,
    ``b`` local background, ``h = half_width``)::

        r = p + sum_k k w_k / sum_k w_k,    width = sqrt(sum_k k^2 w_k / sum_k w_k - (r - p)^2)

    Unbiased for a symmetric line when the window holds the whole line (``h`` >= ~3.5 sigma + 0.5
    for 0.01 px) and the background is right; biased towards the window centre when the window
    truncates the line, and towards the clipped side when a saturated plateau is asymmetric.

    Parameters
    ----------
    threshold, half_width, policy, min_separation
        See :data:`extractors.columns.COMMON_PARAMETERS`.

    Returns
    -------
    LineResult
        ``rows`` : (W,) float64 px; ``width`` : (W,) float64, second-moment sigma (px, includes the
        1/12 px^2 of pixel integration); ``peak`` : raw maximum (counts).

    References
    ----------
    Fisher, R. B. and Naidu, D. K. (1996), "A comparison of algorithms for subpixel peak
    detection", in *Image Technology*, Springer, pp. 385-404 -- the centre-of-mass estimator
    ``x = sum_i i f(i) / sum_i f(i)`` (equation above, with background removal).
    """

    name = "cog"
    description = "centre of gravity of the background-subtracted window around the maximum"
    reference = "Fisher & Naidu 1996, A comparison of algorithms for subpixel peak detection"

    def estimate(self, band: Band, params: dict[str, Any]) -> dict[str, np.ndarray]:
        if kernels.HAVE_NUMBA:  # one fused pass; the numpy form below gives the same values (tested)
            vals, valid, offs = band.window(params["half_width"])
            mean, width = kernels.cog_moments(vals, valid, offs, band.background)
            return {"offset": mean, "width": width}
        return self.estimate_numpy(band, params)

    def estimate_numpy(self, band: Band, params: dict[str, Any]) -> dict[str, np.ndarray]:
        """The estimate with numpy (no numba): three moments by one small matrix product."""
        vals, valid, offs = band.window(params["half_width"])
        w = vals - band.background[None, :]
        np.maximum(w, 0.0, out=w)
        w *= valid
        # The three moments in one small matrix product: rows of `powers` are k^0, k^1, k^2.
        k = offs.astype(np.float64)
        s0, s1, s2 = np.stack([np.ones_like(k), k, k * k]) @ w
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = s1 / s0
            var = s2 / s0 - mean * mean
        mean[s0 <= 0] = np.nan
        return {"offset": mean, "width": np.sqrt(np.maximum(var, 0.0))}
