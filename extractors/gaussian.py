"""``gaussian``: clip-aware Gaussian fit (weighted least squares on the log of the window)."""

from __future__ import annotations

from typing import Any

import numpy as np

from extractors import kernels
from extractors.base import ExtractorInputError, Parameter
from extractors.columns import COMMON_PARAMETERS, Band, ColumnExtractor


class GaussianFit(ColumnExtractor):
    """Gaussian fitted to the window by a weighted least-squares parabola in log space.

    With ``y_k = I(p + k) - b`` (background removed), fit ``ln y_k = a0 + a1 k + a2 k^2``
    minimising ``sum_k y_k^2 (ln y_k - a0 - a1 k - a2 k^2)^2`` (weight ``y^2`` because
    ``var(ln y) ~ var(y) / y^2``), then::

        r = p - a1 / (2 a2),    sigma = sqrt(-1 / (2 a2)),    peak = b + exp(a0 - a1^2 / (4 a2))

    **Clip-aware:** samples at or above the saturation level are dropped, as are samples below
    ``floor`` x the peak height (logs of noise and of far tails). A fully clipped plateau still leaves its two
    flanks, and a parabola through the flanks' logs recovers the centre (and the unclipped peak).

    Exact (to rounding) for a point-sampled Gaussian on a known background; for pixel-integrated
    Gaussians the log is not exactly quadratic and the bias grows below sigma ~ 1 px.

    Parameters
    ----------
    threshold, half_width, policy, min_separation
        See :data:`extractors.columns.COMMON_PARAMETERS` (``half_width``: fit window, px).
    floor : float
        Samples with ``y < floor * (peak - b)`` are ignored (fraction, default 0.002).

    Returns
    -------
    LineResult
        ``rows`` : (W,) float64 px; ``width`` : fitted sigma (px); ``peak`` : fitted (unclipped)
        peak (counts); NaN where fewer than 3 usable samples or the fit is not a maximum.

    References
    ----------
    Fisher, R. B. and Naidu, D. K. (1996), "A comparison of algorithms for subpixel peak
    detection", in *Image Technology*, Springer, pp. 385-404 -- Gaussian approximation:
    the parabola through ``ln f``, ``x = (ln a - ln c) / (2 (ln a - 2 ln b + ln c))`` for three
    points; here generalised to a weighted least-squares fit over the window.
    Guo, H. (2011), "A simple algorithm for fitting a Gaussian function", IEEE Signal
    Processing Magazine 28(5), 134-137 -- the log-parabola (Caruana) fit weighted by ``y^2``,
    the normal equations solved above.
    """

    name = "gaussian"
    description = "clip-aware Gaussian fit: weighted log-parabola least squares, clipped samples dropped"
    reference = "Guo 2011, A simple algorithm for fitting a Gaussian function, IEEE SPM 28(5)"
    parameters = COMMON_PARAMETERS + (
        Parameter("floor", 0.002, "ignore samples below this fraction of the peak height above background"),
    )

    def check_params(self, params: dict[str, Any]) -> None:
        super().check_params(params)
        if not 0.0 <= float(params["floor"]) < 1.0:
            raise ExtractorInputError(f"gaussian: floor must be in [0, 1), got {params['floor']!r}")

    def estimate(self, band: Band, params: dict[str, Any]) -> dict[str, np.ndarray]:
        if kernels.HAVE_NUMBA:  # one fused pass; the numpy form below gives the same values (tested)
            vals, valid, offs = band.window(params["half_width"])
            off, sigma, peak, saturated = kernels.gaussian_fit(
                vals,
                valid,
                offs,
                band.background,
                band.peak_value,
                band.saturation,
                params["floor"],
                params["half_width"],
            )
            return {"offset": off, "width": sigma, "peak": peak, "saturated": saturated}
        return self.estimate_numpy(band, params)

    def estimate_numpy(self, band: Band, params: dict[str, Any]) -> dict[str, np.ndarray]:
        """The fit with numpy (no numba): normal equations solved for all columns at once."""
        vals, valid, offs = band.window(params["half_width"])
        bg = band.background[None, :]
        y = vals - bg
        clipped = (vals >= band.saturation) & valid
        # Peak height: the raw maximum, or the clip level when the line is saturated.
        height = np.maximum(band.peak_value - band.background, 0.0)
        use = valid & ~clipped & (y > float(params["floor"]) * height[None, :]) & (y > 0)
        ly = np.log(np.where(use, y, 1.0))
        w = np.where(use, y * y, 0.0)
        # Normal equations of the 3-parameter weighted fit (moments by two small matrix products),
        # solved by Cramer's rule per column.
        k = offs.astype(np.float64)
        powers = np.stack([np.ones_like(k), k, k * k, k**3, k**4])
        s0, s1, s2, s3, s4 = powers @ w
        t0, t1, t2 = powers[:3] @ (w * ly)
        det = s0 * (s2 * s4 - s3 * s3) - s1 * (s1 * s4 - s2 * s3) + s2 * (s1 * s3 - s2 * s2)
        # Degenerate columns (flat or a ~0 curvature) give inf/NaN here; ``ok`` below rejects them.
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            a0 = (t0 * (s2 * s4 - s3 * s3) - s1 * (t1 * s4 - s3 * t2) + s2 * (t1 * s3 - s2 * t2)) / det
            a1 = (s0 * (t1 * s4 - s3 * t2) - t0 * (s1 * s4 - s2 * s3) + s2 * (s1 * t2 - t1 * s2)) / det
            a2 = (s0 * (s2 * t2 - t1 * s3) - s1 * (s1 * t2 - t1 * s2) + t0 * (s1 * s3 - s2 * s2)) / det
            off = -a1 / (2.0 * a2)
            sigma = np.sqrt(-1.0 / (2.0 * a2))
            peak = band.background + np.exp(a0 - a1 * a1 / (4.0 * a2))
        ok = (use.sum(0) >= 3) & (a2 < 0) & (np.abs(off) <= params["half_width"]) & (det != 0)
        off = np.where(ok, off, np.nan)
        return {
            "offset": off,
            "width": np.where(ok, sigma, np.nan),
            "peak": np.where(ok, peak, np.nan),
            "saturated": clipped.any(axis=0),
        }
