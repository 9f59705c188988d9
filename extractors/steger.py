"""``steger``: Steger's unbiased curvilinear-structure detector, per column, with width."""

from __future__ import annotations

from typing import Any

import numpy as np

from extractors import kernels
from extractors.base import ExtractorInputError, Parameter
from extractors.columns import COMMON_PARAMETERS, PEAK_SEARCH_PX, Band, ColumnExtractor

#: Newton steps on r'(x) = 0; three bring the Taylor step's ~delta^3 / sigma^2 bias below 1e-6 px.
NEWTON_STEPS = 3


def gaussian_derivatives(d: np.ndarray, sigma: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gaussian ``g``, ``g'`` and ``g''`` (unit area, std ``sigma``) at distances ``d`` (px)."""
    s2 = sigma * sigma
    g = np.exp(-0.5 * d * d / s2) / (np.sqrt(2.0 * np.pi) * sigma)
    g1 = -d / s2 * g
    g2 = (d * d / (s2 * s2) - 1.0 / s2) * g
    return g, g1, g2


class Steger(ColumnExtractor):
    """Line points where the smoothed profile's first derivative vanishes and the second is negative.

    The column is smoothed with a Gaussian of std ``sigma``: ``r(x) = sum_k y_k g_s(x - k)``
    (``y`` background-subtracted samples around the integer peak). A line point satisfies Steger's
    1-D condition ``r'(x) = 0``, ``r''(x) < 0``; his Taylor step ``t = -r'(x)/r''(x)`` is iterated
    (Newton) with the continuous kernel, removing the ``t^3 / sigma^2`` bias a single step leaves on a
    Gaussian profile; it starts at the integer peak and may move up to ``PEAK_SEARCH_PX`` rows (the
    brightest sample of a broad, noisy line can sit a few rows off the smoothed peak). For a
    Gaussian line profile of std ``w`` the smoothed profile has std
    ``sqrt(w^2 + sigma^2)``, so at the line point ``-r / r'' = w^2 + sigma^2`` gives the width.

    2-D (Hessian) test: at the integer peak the Hessian ``[[r_rr, r_rc], [r_rc, r_cc]]`` of the
    smoothed image is computed with separable Gaussian-derivative kernels; the column is a line point
    only if the eigenvalue of largest magnitude is negative and its eigenvector (the line normal) is
    within 60 deg of vertical, which rejects blob-like glints and near-vertical structures. For a
    straight line, the column-wise line point is exactly the 2-D line point moved along the tangent
    to this column, which is what the ground truth (row per column) measures.

    Parameters
    ----------
    threshold, half_width, policy, min_separation
        See :data:`extractors.columns.COMMON_PARAMETERS`; ``half_width`` places the background rows.
    sigma : float
        Smoothing std (px).
    hessian_check : bool
        Apply the 2-D Hessian line test.

    Returns
    -------
    LineResult
        ``rows`` : (W,) float64 px; ``width`` : (W,) float64, line std along the column (px;
        includes the 1/12 px^2 of pixel integration); NaN where no line point.

    References
    ----------
    Steger, C. (1998), "An unbiased detector of curvilinear structures", IEEE Trans. PAMI 20(2),
    113-125 -- the 1-D line-point conditions ``r'(x) = 0, r''(x) << 0`` and the position
    ``t = -r'/r''`` of the second-order Taylor polynomial; in 2-D, the line normal is the eigenvector
    of the Hessian with the eigenvalue of largest absolute value.
    """

    name = "steger"
    description = "Steger Hessian ridge detector (Newton-refined line point, Gaussian width)"
    reference = "Steger 1998, An unbiased detector of curvilinear structures, IEEE TPAMI 20(2)"
    parameters = COMMON_PARAMETERS + (
        Parameter("sigma", 1.5, "Gaussian smoothing std (px)"),
        Parameter("hessian_check", True, "reject columns that fail the 2-D Hessian line test"),
    )

    def check_params(self, params: dict[str, Any]) -> None:
        super().check_params(params)
        if not 0.3 <= float(params["sigma"]) <= 20.0:
            raise ExtractorInputError(f"steger: sigma must be in [0.3, 20] px, got {params['sigma']!r}")

    def reach(self, params: dict[str, Any]) -> int:
        # The Newton search may move PEAK_SEARCH_PX from the maximum; its kernels need 4 sigma more.
        return int(np.ceil(4.0 * float(params["sigma"]))) + 2 + PEAK_SEARCH_PX

    def estimate(self, band: Band, params: dict[str, Any]) -> dict[str, np.ndarray]:
        if kernels.HAVE_NUMBA:  # one fused pass per column; same values as estimate_numpy (tested)
            from extractors import steger_kernel

            offset, width = steger_kernel.steger_estimate(
                band, params["sigma"], PEAK_SEARCH_PX, NEWTON_STEPS, bool(params["hessian_check"])
            )
            return {"offset": offset, "width": width}
        return self.estimate_numpy(band, params)

    def estimate_numpy(self, band: Band, params: dict[str, Any]) -> dict[str, np.ndarray]:
        """The estimate with numpy (no numba): all columns at once, (K, W) kernels per Newton step."""
        sigma = float(params["sigma"])
        y = (band.values - band.background[None, :]) * band.valid
        k = band.offsets[:, None].astype(np.float64)
        x = np.zeros(y.shape[1])
        for _ in range(NEWTON_STEPS):
            _, g1, g2 = gaussian_derivatives(x[None, :] - k, sigma)
            r1 = (y * g1).sum(axis=0)
            r2 = (y * g2).sum(axis=0)
            with np.errstate(invalid="ignore", divide="ignore"):
                x = x - np.where(r2 < 0, r1 / r2, np.nan)
            x = np.clip(x, -PEAK_SEARCH_PX - 0.5, PEAK_SEARCH_PX + 0.5)
        g0, _, g2 = gaussian_derivatives(x[None, :] - k, sigma)
        r0 = (y * g0).sum(axis=0)
        r2 = (y * g2).sum(axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            width = np.sqrt(np.maximum(-r0 / r2 - sigma * sigma, 0.0))
        ok = (r2 < 0) & (np.abs(x) <= PEAK_SEARCH_PX)
        if params["hessian_check"]:
            ok &= self.hessian_line_test(band, params)
        return {"offset": np.where(ok, x, np.nan), "width": np.where(ok, width, np.nan)}

    @staticmethod
    def hessian_line_test(band: Band, params: dict[str, Any]) -> np.ndarray:
        """(W,) bool: Steger's 2-D condition at the integer peak (see class docstring).

        Uses the rows of the band in the neighbouring columns (same ROI rows), i.e. a patch of
        ``(2R+1) x (2R+1)`` samples per column with ``R = ceil(3 sigma)``.
        """
        sigma = float(params["sigma"])
        radius = int(np.ceil(3.0 * sigma))
        taps = np.arange(-radius, radius + 1, dtype=np.float64)
        g, g1, g2 = gaussian_derivatives(taps, sigma)
        w = band.values.shape[1]
        y = (band.values - band.background[None, :]) * band.valid  # (K, W), rows relative to own peak
        # Column c needs its neighbours c' = c + j - R at ITS rows centre[c] + k, which sit in the
        # neighbour's band at offset k + centre[c] - centre[c'] (the band is relative to each peak).
        nb = np.clip(np.arange(w)[None, :] + np.arange(-radius, radius + 1)[:, None], 0, w - 1)  # (J, W)
        shift = band.centre[None, :] - band.centre[nb]  # (J, W)
        kk = band.reach + taps.astype(np.intp)[None, :, None] + shift[:, None, :]  # (J, K', W)
        inside = (kk >= 0) & (kk < y.shape[0])
        kk = np.clip(kk, 0, y.shape[0] - 1)
        patch = y[kk, nb[:, None, :]] * inside  # (J cols, K' rows, W); outside the band ~ background
        r_rr = np.einsum("jkw,j,k->w", patch, g, g2)
        r_cc = np.einsum("jkw,j,k->w", patch, g2, g)
        r_rc = np.einsum("jkw,j,k->w", patch, g1, g1)
        # Eigen-decomposition of the 2x2 symmetric Hessian; `strongest` = eigenvalue of largest |.|.
        half_tr = 0.5 * (r_rr + r_cc)
        disc = np.hypot(0.5 * (r_rr - r_cc), r_rc)  # hypot: no overflow in the squares of huge responses
        lam_a, lam_b = half_tr - disc, half_tr + disc
        strongest = np.where(np.abs(lam_a) >= np.abs(lam_b), lam_a, lam_b)
        # Eigenvector (row, col) from either row of (H - lambda I) v = 0; keep the better conditioned.
        v1_row, v1_col = strongest - r_cc, r_rc
        v2_row, v2_col = r_rc, strongest - r_rr
        use1 = np.hypot(v1_row, v1_col) >= np.hypot(v2_row, v2_col)
        n_row = np.where(use1, v1_row, v2_row)
        norm = np.where(use1, np.hypot(v1_row, v1_col), np.hypot(v2_row, v2_col))
        with np.errstate(invalid="ignore", divide="ignore"):
            vertical = np.where(norm > 0, np.abs(n_row) / norm, 0.0)  # isotropic: no normal, no line
        return (strongest < 0) & (vertical >= np.cos(np.deg2rad(60.0)))
