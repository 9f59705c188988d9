"""``blais_rioux``: Blais & Rioux 4th / 8th order derivative operator with linear zero crossing."""

from __future__ import annotations

from typing import Any

import numpy as np

from extractors.base import ExtractorInputError, Parameter
from extractors.columns import (
    COMMON_PARAMETERS,
    PEAK_SEARCH_PX,
    Band,
    ColumnExtractor,
    drop_incomplete,
    nearest_falling_crossing,
    peak_search_px,
)


def derivative_operator(vals: np.ndarray, centre_index: int, order: int, shifts: tuple[int, ...]) -> list:
    """``g(i) = sum_{k=1}^{order/2} (f(i - k) - f(i + k))`` at band rows ``centre_index + s``."""
    half = order // 2
    out = []
    for s in shifts:
        i = centre_index + s
        g = np.zeros(vals.shape[1])
        for k in range(1, half + 1):
            g += vals[i - k] - vals[i + k]
        out.append(g)
    return out


class BlaisRioux(ColumnExtractor):
    """Zero crossing of the Blais-Rioux finite-difference operator.

    The operator of order ``n`` (4 or 8) is ``g(i) = sum_{k=1}^{n/2} (f(i - k) - f(i + k))``:
    negative before the peak, positive after. With ``g(i0) <= 0 < g(i0 + 1)`` the crossing nearest
    the integer peak (within ``PEAK_SEARCH_PX`` rows), the centre is the linear zero crossing::

        r = i0 + g(i0) / (g(i0) - g(i0 + 1))

    A constant background cancels. Small bias for Gaussian lines with sigma >~ 1 px (the operator
    acts as a smoothed derivative); larger for narrow lines, and order 8 needs wider lines.

    Parameters
    ----------
    threshold, half_width, policy, min_separation
        See :data:`extractors.columns.COMMON_PARAMETERS`; ``half_width`` places the background rows.
    order : int
        Operator order, 4 or 8.

    Returns
    -------
    LineResult
        ``rows`` : (W,) float64 px, NaN where no line or no sign change near the peak;
        ``width`` is None.

    References
    ----------
    Blais, F. and Rioux, M. (1986), "Real-time numerical peak detector", Signal Processing
    11(2), 145-155 -- the 4th/8th order detectors ``g(i)`` and the linear interpolation of their
    zero crossing (equations above); also compared in Fisher & Naidu (1996).
    """

    name = "blais_rioux"
    description = "Blais & Rioux 4th/8th order derivative operator, linear zero crossing"
    reference = "Blais & Rioux 1986, Real-time numerical peak detector, Signal Processing 11(2)"
    parameters = COMMON_PARAMETERS + (Parameter("order", 4, "operator order: 4 or 8"),)

    def check_params(self, params: dict[str, Any]) -> None:
        super().check_params(params)
        if params["order"] not in (4, 8):
            raise ExtractorInputError(f"blais_rioux: order must be 4 or 8, got {params['order']!r}")

    def reach(self, params: dict[str, Any]) -> int:
        return params["order"] // 2 + 1 + PEAK_SEARCH_PX

    def estimate(self, band: Band, params: dict[str, Any]) -> dict[str, np.ndarray]:
        order = params["order"]
        shifts = np.arange(-PEAK_SEARCH_PX - 1, PEAK_SEARCH_PX + 2)
        g = np.stack(derivative_operator(band.values, band.reach, order, tuple(shifts)))
        g = drop_incomplete(g, band, shifts, order // 2)  # the operator must stay inside the region
        # g rises through zero at the peak: g(s) <= 0 < g(s + 1) is a falling crossing of -g.
        return {"offset": nearest_falling_crossing(-g, shifts, peak_search_px(band))}
