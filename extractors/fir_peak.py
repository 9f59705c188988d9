"""``fir_peak``: Forest et al. FIR low-pass derivative filter and linear zero crossing."""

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


def derivative_filter(cutoff: float, taps: int) -> np.ndarray:
    """Taps of a smoothed first-derivative filter, index ``j`` for signal offset ``j - taps``.

    A Hamming-windowed sinc low-pass of cutoff ``cutoff`` (cycles/px, DC gain 1) convolved with
    the central difference ``(f(i + 1) - f(i - 1)) / 2``. Shape ``(2 * taps + 3,)``; applied as a
    correlation it returns ``d(i) ~ f'(i)`` of the low-passed signal.
    """
    k = np.arange(-taps, taps + 1)
    lowpass = 2.0 * cutoff * np.sinc(2.0 * cutoff * k) * np.hamming(2 * taps + 1)
    lowpass /= lowpass.sum()
    # Correlation taps of "low-pass then central difference": h[j] multiplies f(i + j).
    return np.convolve(lowpass, np.array([0.5, 0.0, -0.5]))[::-1]


class FirPeak(ColumnExtractor):
    """Zero crossing of the FIR-filtered first derivative.

    ``d(i) = sum_j h_j f(i + j)`` with ``h`` a windowed-sinc low-pass (cutoff ``cutoff``
    cycles/px, ``2 taps + 1`` taps) followed by a central difference. With ``d(i0) >= 0 > d(i0+1)``
    the crossing nearest the integer peak (within ``PEAK_SEARCH_PX`` rows: the brightest sample
    of a broad, noisy line can sit a few rows off the filtered peak)::

        r = i0 + d(i0) / (d(i0) - d(i0 + 1))

    The low-pass removes the noise the derivative would amplify. A symmetric line stays symmetric,
    so the remaining bias is only the linear interpolation of a curved derivative: < 0.01 px once the
    filtered line is >~ 2.5 px wide (sigma), up to ~0.05 px for very narrow lines.

    Parameters
    ----------
    threshold, half_width, policy, min_separation
        See :data:`extractors.columns.COMMON_PARAMETERS`; ``half_width`` places the background rows.
    cutoff : float
        Low-pass cutoff (cycles/px, 0 < cutoff <= 0.5).
    taps : int
        Half-length of the low-pass filter (px).

    Returns
    -------
    LineResult
        ``rows`` : (W,) float64 px; ``width`` is None.

    References
    ----------
    Forest, J., Salvi, J., Cabruja, E. and Pous, C. (2004), "Laser stripe peak detector for 3D
    scanners. A FIR filter approach", Proc. 17th ICPR, vol. 3, pp. 646-649 -- FIR low-pass
    derivative of the stripe profile and the linear zero-crossing interpolation above.
    """

    name = "fir_peak"
    description = "Forest et al. FIR low-pass derivative filter, linear zero crossing"
    reference = "Forest, Salvi, Cabruja, Pous 2004, Laser stripe peak detector for 3D scanners, ICPR"
    parameters = COMMON_PARAMETERS + (
        Parameter("cutoff", 0.15, "low-pass cutoff (cycles/px, 0 < cutoff <= 0.5)"),
        Parameter("taps", 8, "low-pass half-length (px)"),
    )

    def check_params(self, params: dict[str, Any]) -> None:
        super().check_params(params)
        if not 0.0 < float(params["cutoff"]) <= 0.5:
            raise ExtractorInputError(f"fir_peak: cutoff must be in (0, 0.5], got {params['cutoff']!r}")
        if not isinstance(params["taps"], (int, np.integer)) or params["taps"] < 1:
            raise ExtractorInputError(f"fir_peak: taps must be an integer >= 1, got {params['taps']!r}")

    def reach(self, params: dict[str, Any]) -> int:
        return params["taps"] + 2 + PEAK_SEARCH_PX

    def estimate(self, band: Band, params: dict[str, Any]) -> dict[str, np.ndarray]:
        taps = params["taps"]
        h = derivative_filter(float(params["cutoff"]), taps)
        half = taps + 1  # h covers offsets -half .. half
        y = band.values - band.background[None, :]
        # The filtered derivative's falling zero crossing (a maximum of the low-passed profile)
        # nearest the raw maximum.
        shifts = np.arange(-PEAK_SEARCH_PX - 1, PEAK_SEARCH_PX + 2)
        d = np.stack([h @ y[band.reach + s - half : band.reach + s + half + 1] for s in shifts])
        d = drop_incomplete(d, band, shifts, half)  # the filter must stay inside the search region
        return {"offset": nearest_falling_crossing(d, shifts, peak_search_px(band))}
