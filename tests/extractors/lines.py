"""Analytic laser-line images for the extractor tests.

The line centre of column ``c`` is ``centre[c]`` (row coordinates: pixel centres at integers).
``pixel_integrated`` images hold the mean of the Gaussian over each pixel's row extent
``[r - 0.5, r + 0.5]`` (what a renderer and a real sensor deliver: a pixel integrates light over its
area); ``point_sampled`` images hold the Gaussian's value at the pixel centre (the model under which
log-parabola estimators are exact). Both are symmetric about ``centre``, so any symmetric estimator
must return ``centre``; deviations are estimator bias.
"""

from __future__ import annotations

import numpy as np
from scipy.special import erf


def gaussian_line(
    centre: np.ndarray,
    sigma: float | np.ndarray,
    *,
    height: int = 64,
    amplitude: float = 200.0,
    background: float = 0.0,
    pixel_integrated: bool = True,
) -> np.ndarray:
    """(height, W) float64 image of a Gaussian line, one column per entry of ``centre`` (px)."""
    centre = np.asarray(centre, dtype=np.float64)[None, :]
    sigma = np.broadcast_to(np.asarray(sigma, dtype=np.float64), centre.shape[1:])[None, :]
    r = np.arange(height, dtype=np.float64)[:, None]
    if pixel_integrated:
        s = sigma * np.sqrt(2.0)
        # Mean over the pixel of a unit-peak Gaussian: sqrt(pi/2) sigma [erf(b) - erf(a)].
        prof = np.sqrt(np.pi / 2.0) * sigma * (erf((r + 0.5 - centre) / s) - erf((r - 0.5 - centre) / s))
    else:
        prof = np.exp(-0.5 * ((r - centre) / sigma) ** 2)
    return background + amplitude * prof


def phases(n: int = 21, base: float = 30.0) -> np.ndarray:
    """Centres ``base + phase`` with subpixel phases evenly covering [-0.5, 0.5]."""
    return base + np.linspace(-0.5, 0.5, n)
