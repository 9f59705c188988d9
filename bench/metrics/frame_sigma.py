"""A predicted 1-sigma height uncertainty for a camera image the bench did not render (``extract``).

``extract`` knows no sensor: no gain, read noise or speckle contrast, so the scan's model
(:mod:`bench.metrics.point_sigma`) cannot be applied. What the image itself shows is each column's
background noise. The model used here is the Cramér–Rao bound of a Gaussian line's centre under
*additive* white noise of that measured std, in closed form:

``sigma_row = sigma_bg * sqrt(2 * w / sqrt(pi)) / A``

(``A``: the line's amplitude above the background, counts; ``w``: its Gaussian sigma, px;
``sigma_bg``: the column's background std, counts: ``1.4826 * MAD`` of the rows farther than the
background guard from the line), then

``sigma_z = eta * sigma_row / s``

with ``eta`` the extractor's measured efficiency (:mod:`bench.metrics.efficiency`) and ``s`` the
calibration's sensitivity, px/mm (:func:`bench.metrics.point_sigma.sensitivity_px_per_mm`).

What it leaves out, stated: the shot noise of the line's own light (it grows with the signal, so
bright lines are predicted too precise), speckle (no contrast or aperture is known) and the
calibration's own error. It is a lower bound from the background, not the scan's calibrated
model. Where no model holds the point has no sigma (NaN): a clipped line, a second line in the
column, no usable peak, width or noise, or an extractor without a measured efficiency.

numpy only.
"""

from __future__ import annotations

import math

import numpy as np

from bench.metrics import point_sigma
from bench.model import uncertainty

__all__ = ["MODEL", "additive_row_sigma_px", "background_noise", "line_sigma_mm"]

#: The model, as ``profiles`` metadata states it.
MODEL = (
    "sigma_z = eta * sigma_bg * sqrt(2 w / sqrt(pi)) / (A * s): the additive-noise Cramer-Rao bound "
    "from each column's background std (no shot noise, no speckle: a lower bound)"
)
#: MAD to standard deviation for Gaussian noise.
_MAD_TO_STD = 1.4826


def background_noise(counts: np.ndarray, rows: np.ndarray, width_px: np.ndarray | float = 1.5) -> np.ndarray:
    """(W,) float64: each column's background std, counts (``1.4826 * MAD`` of the rows farther
    than the background guard from the line; all rows where there is no line); NaN with fewer
    than 8 such rows."""
    img = np.asarray(counts, dtype=np.float64)
    h, w = img.shape
    rows = np.asarray(rows, dtype=np.float64)
    width = np.nan_to_num(np.broadcast_to(np.asarray(width_px, dtype=np.float64), (w,)), nan=1.5)
    guard = np.maximum(3.0, point_sigma.BACKGROUND_GUARD_WIDTHS * width)
    near = np.abs(np.arange(h, dtype=np.float64)[:, None] - rows[None, :]) <= guard[None, :]
    far = np.where(near, np.nan, img)
    enough = (~near).sum(axis=0) >= 8
    out = np.full(w, np.nan)
    if enough.any():
        sub = far[:, enough]
        med = np.nanmedian(sub, axis=0)
        out[enough] = _MAD_TO_STD * np.nanmedian(np.abs(sub - med), axis=0)
    return out


def additive_row_sigma_px(amplitude, width_px, noise) -> np.ndarray:
    """The Cramér–Rao bound on a Gaussian line's centre under additive white noise, px:
    ``noise * sqrt(2 w / sqrt(pi)) / amplitude``; NaN where an input is not positive."""
    a, w, n = (np.asarray(v, dtype=np.float64) for v in (amplitude, width_px, noise))
    ok = (a > 0) & (w > 0) & (n > 0) & np.isfinite(a + w + n)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = n * np.sqrt(2.0 * w / math.sqrt(math.pi)) / a
    return np.where(ok, s, np.nan)


def line_sigma_mm(
    counts: np.ndarray, line, calibration, extractor: str, full_scale: float | None
) -> np.ndarray:
    """(W,) float64 mm: the predicted 1-sigma height uncertainty of one extracted line (module
    docstring), NaN where the model does not hold.

    Parameters
    ----------
    counts : (H, W) the image, counts
    line : extractor ``LineResult`` (``rows``, optional ``width`` and ``saturated``)
    calibration : image -> laser-plane map (``height_mm``)
    extractor : the extractor's name (its efficiency)
    full_scale : the ADC's full scale, counts; None for float images (no clipping known)
    """
    from bench.metrics import efficiency

    img = np.asarray(counts, dtype=np.float64)
    rows = np.asarray(line.rows, dtype=np.float64)
    saturated = getattr(line, "saturated", None)
    model = point_sigma.frame_line_model(img, rows, getattr(line, "width", None), saturated)
    noise = background_noise(img, rows, model["width"])
    amplitude = uncertainty.amplitude_from_peak(model["peak"], model["width"])
    row = additive_row_sigma_px(amplitude, model["width"], noise)
    cols = np.arange(rows.size, dtype=np.float64)
    sens = point_sigma.sensitivity_px_per_mm(calibration, cols, rows)
    eta = efficiency.efficiency(extractor)
    with np.errstate(divide="ignore", invalid="ignore"):
        sigma = eta * row / sens
    bad = model["flags"] != 0
    if full_scale is not None and math.isfinite(full_scale):
        bad |= model["background"] + model["peak"] >= float(full_scale) - 0.5
    return np.where(bad | ~np.isfinite(rows), np.nan, sigma)
