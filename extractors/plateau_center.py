"""``plateau_center``: saturation-aware midpoint of the clipped plateau, else a 3-point Gaussian peak."""

from __future__ import annotations

from typing import Any

import numpy as np

from extractors.base import ExtractorInputError, Parameter
from extractors.columns import COMMON_PARAMETERS, Band, ColumnExtractor


def level_crossings(
    y: np.ndarray, centre_index: int, level: np.ndarray, clipped: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Subpixel band indices where ``y`` falls below ``level`` going up / down from ``centre_index``.

    ``y`` : (K, W) background-subtracted, -inf where invalid; ``level`` : (W,) > 0; ``clipped`` :
    (K, W) bool. On each flank, a parabola through the logs of three unclipped samples -- the first
    sample below the level and the two beside it, or the three outermost when the inner one is
    clipped -- is solved for ``ln level``: exact on a Gaussian flank, where ``ln y`` is quadratic.
    Linear interpolation is the fallback. NaN where the band ends first.
    """
    above = y >= level[None, :]
    k = y.shape[0]
    down = ~above[centre_index:]
    up = ~above[centre_index::-1]
    d_down = np.where(down.any(axis=0), down.argmax(axis=0), -1)
    d_up = np.where(up.any(axis=0), up.argmax(axis=0), -1)
    cols = np.arange(y.shape[1])
    log_level = np.log(np.where(level > 0, level, 1.0))  # unused where level <= 0 (no clip level)
    out = []
    for dist, sign in ((d_up, -1), (d_down, 1)):
        below_i = centre_index + sign * dist
        inner_i = below_i - sign
        inner_clipped = clipped[np.clip(inner_i, 0, k - 1), cols]
        # Three sample indices along the flank, t = 0, 1, 2 going outwards.
        start = np.where(inner_clipped, below_i, inner_i)
        idx = start[None, :] + sign * np.arange(3)[:, None]
        inside = (idx >= 0) & (idx < k)
        samples = y[np.clip(idx, 0, k - 1), cols[None, :]]
        with np.errstate(invalid="ignore", divide="ignore"):
            ln = np.where(inside & (samples > 0), np.log(np.where(samples > 0, samples, 1.0)), np.nan)
            # ln y(t) = c0 + c1 t + c2 t^2 through t = 0, 1, 2.
            c0 = ln[0]
            c2 = 0.5 * (ln[2] - 2.0 * ln[1] + ln[0])
            c1 = ln[1] - ln[0] - c2
            # Root of c2 t^2 + c1 t + (c0 - ln L) on the falling branch (derivative < 0).
            disc = c1 * c1 - 4.0 * c2 * (c0 - log_level)
            quad = (-c1 - np.sqrt(disc)) / (2.0 * c2)
            quad = np.where(np.abs(c2) > 1e-12, quad, (log_level - c0) / c1)
            # Linear fallback between the bracketing samples.
            yb, ya = y[np.clip(below_i, 0, k - 1), cols], y[np.clip(inner_i, 0, k - 1), cols]
            linear = inner_i + sign * (ya - level) / (ya - yb)
        t_lin_lo = np.where(inner_clipped, -1.0, 0.0)  # bracket [t_lo, t_lo + 1] in flank coordinates
        good = np.isfinite(quad) & (quad >= t_lin_lo - 0.25) & (quad <= t_lin_lo + 1.25)
        pos = np.where(good, start + sign * quad, linear)
        out.append(np.where((dist > 0) & np.isfinite(yb), pos, np.nan))
    return out[0], out[1]


class PlateauCenter(ColumnExtractor):
    """Midpoint of the saturated plateau, with subpixel plateau edges.

    Where the column's line reaches ``saturation_level`` the samples at the top are clipped and
    carry no position information, but the flanks do. The plateau's extent is measured where the
    flanks cross the level ``L = b + edge_level (s - b)`` (``b`` background, ``s`` saturation),
    each crossing ``x_L, x_R`` by linear interpolation between the bracketing unclipped samples::

        r = (x_L + x_R) / 2

    Exact for any symmetric profile up to the interpolation error, which is small because
    ``edge_level = 0.5`` puts the crossings on the steep, nearly linear part of the flanks. Columns
    without clipped samples fall back to the three-point Gaussian interpolation
    ``r = p + (ln a - ln c) / (2 (ln a - 2 ln b + ln c))`` on background-subtracted samples.

    Parameters
    ----------
    threshold, half_width, policy, min_separation
        See :data:`extractors.columns.COMMON_PARAMETERS`; ``half_width`` places the background rows.
    edge_level : float
        Level of the plateau edges as a fraction of the way from background to saturation.

    Returns
    -------
    LineResult
        ``rows`` : (W,) float64 px; ``width`` : plateau width at the edge level (px) where clipped,
        else NaN; ``saturated`` : True where the plateau path was used.

    References
    ----------
    Fisher, R. B. and Naidu, D. K. (1996), "A comparison of algorithms for subpixel peak detection",
    in *Image Technology*, Springer, pp. 385-404 -- three-point Gaussian interpolation (equation
    above, unclipped columns). The plateau midpoint itself is a symmetry argument of this package
    (no published source claimed): a symmetric profile clipped at any level stays symmetric.
    """

    name = "plateau_center"
    description = "saturation-aware plateau midpoint (subpixel edges), else 3-point Gaussian peak"
    reference = "plateau midpoint; Fisher & Naidu 1996 three-point Gaussian for unclipped columns"
    parameters = COMMON_PARAMETERS + (
        Parameter("edge_level", 0.5, "plateau edge level, fraction from background to saturation"),
    )

    def check_params(self, params: dict[str, Any]) -> None:
        super().check_params(params)
        if not 0.0 < float(params["edge_level"]) < 1.0:
            raise ExtractorInputError(
                f"plateau_center: edge_level must be in (0, 1), got {params['edge_level']!r}"
            )

    def reach(self, params: dict[str, Any]) -> int:
        return max(int(params["half_width"]), self.max_plateau // 2 + 8)

    def estimate(self, band: Band, params: dict[str, Any]) -> dict[str, np.ndarray]:
        y = np.where(band.valid, band.values - band.background[None, :], np.nan)
        c = band.reach
        # Unclipped: three-point Gaussian through the log of the background-subtracted samples.
        a, b, cc = y[c - 1], y[c], y[c + 1]
        with np.errstate(invalid="ignore", divide="ignore"):
            la, lb, lc = np.log(a), np.log(b), np.log(cc)
            denom = la - 2.0 * lb + lc
            gauss = (la - lc) / (2.0 * denom)
        gauss = np.where((denom < 0) & (np.abs(gauss) <= 1.0), gauss, np.nan)

        clipped = (band.values[c] >= band.saturation) & band.valid[c]
        sat = np.where(np.isfinite(band.saturation), band.saturation, 0.0)
        level = float(params["edge_level"]) * (sat - band.background)
        y0 = np.nan_to_num(y, nan=-np.inf)
        x_lo, x_hi = level_crossings(y0, c, level, (band.values >= band.saturation) & band.valid)
        mid = 0.5 * (x_lo + x_hi) - c
        off = np.where(clipped, mid, gauss)
        return {
            "offset": off,
            "width": np.where(clipped, x_hi - x_lo, np.nan),
            "saturated": clipped,
        }
