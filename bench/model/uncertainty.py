"""Predicted height uncertainty (1 sigma, mm) of one measured point of a laser line.

Two independent limits, combined in quadrature:

noise
    The Cramér–Rao bound on the line's row (:func:`bench.model.crlb.row_crlb`, ``estimated``:
    amplitude, width and background estimated with the centre) for the pixel-integrated Gaussian
    line the point was read from, under the sensor's shot, read and quantisation noise
    (:class:`bench.model.crlb.NoiseModel` from the :class:`~bench.model.sensor.SensorSettings`),
    divided by the height sensitivity (px/mm).
speckle
    The speckle limit ``C lambda / (2 pi sin u sin theta)`` at the scene's speckle contrast ``C``
    (:func:`speckle_mm`, the same number as ``crlb.speckle_row_limit_px`` over the sensitivity):
    a frame's speckle is frozen by the surface, no extractor averages it away.

``sigma_z = sqrt((sigma_row / sensitivity)^2 + speckle^2)``.

The line model's inputs are what an extractor sees in one column: ``peak_counts`` the noise-free
height of the brightest pixel above the background (a line centred on a pixel), ``width_px`` the
Gaussian sigma of the line across the rows, ``background_counts`` the level under the line (black
level included). The continuous amplitude of :mod:`~bench.model.crlb` is
``a = peak / G0(c)``, ``G0(c) = sqrt(2 pi) c (2 Phi(1 / (2 c)) - 1)`` (the centred pixel's integral
of the unit Gaussian). Where the model does not hold the result is NaN, never a number: a peak
that reaches the ADC's full scale (clipped: the Gaussian model is wrong there), a non-positive
peak, width or sensitivity, or a non-finite input.

numpy and scipy only (no Mitsuba): the same function serves the sensor designer (one expected line
at mid-range) and a scan (every measured point, arrays of any shape).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy.special import ndtr

from bench.model import crlb
from bench.model import sensor as sensor_model

__all__ = ["SpeckledNoise", "amplitude_from_peak", "row_sigma_px", "sigma_z_mm", "speckle_mm"]

#: Points handled per call of the bound (its sums hold ~35 rows of floats a point).
CHUNK = 65536


def amplitude_from_peak(peak_counts, width_px) -> np.ndarray:
    """Continuous amplitude ``a`` (counts) of a line whose centred pixel peaks ``peak_counts`` above
    the background: ``peak / G0(c)`` (see the module docstring). Any broadcastable shapes."""
    c = np.asarray(width_px, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        g0 = math.sqrt(2.0 * math.pi) * c * (2.0 * ndtr(0.5 / c) - 1.0)
        return np.asarray(peak_counts, dtype=np.float64) / g0


def _usable(peak, width, background, settings) -> np.ndarray:
    """Where the Gaussian line model holds: finite, positive, and not clipped by the ADC."""
    top = float(sensor_model.full_scale(settings))
    ok = np.isfinite(peak) & np.isfinite(width) & np.isfinite(background)
    return ok & (peak > 0) & (width > 0) & (background + peak < top - 0.5)


@dataclasses.dataclass(frozen=True)
class SpeckledNoise(crlb.NoiseModel):
    """:class:`~bench.model.crlb.NoiseModel` plus the sensor model's speckle as pixel noise: the
    laser part of a pixel's mean (``mean - background``) is multiplied by a mean-1 pattern of
    std ``contrast`` (:func:`bench.model.sensor.apply_electrons`), variance
    ``(contrast * (mean - background))^2`` counts². Exact for grains below ~2.4 px (uncorrelated
    from pixel to pixel, :func:`bench.model.sensor.speckle_pattern`); for coarser grains the
    pixels' speckle is correlated and the frozen-speckle limit (:func:`speckle_mm`) takes over.

    ``background``: counts, broadcastable against the leading axes of the means (one per line).
    """

    contrast: float = 0.0
    background: np.ndarray | float = 0.0

    def variance(self, mean_counts: np.ndarray) -> np.ndarray:
        mu = np.asarray(mean_counts, dtype=np.float64)
        laser = np.clip(mu - np.asarray(self.background, dtype=np.float64), 0.0, None)
        return super().variance(mu) + (self.contrast * laser) ** 2


def row_sigma_px(
    peak_counts,
    width_px,
    background_counts,
    settings: sensor_model.SensorSettings,
    *,
    pixel_speckle: bool = False,
) -> np.ndarray:
    """Cramér–Rao 1-sigma bound on the line's row, px, NaN where the model does not hold.

    Parameters
    ----------
    peak_counts, width_px, background_counts : array_like, broadcastable
        Noise-free peak above background (counts), Gaussian sigma across rows (px), background
        under the line including the black level (counts).
    settings : SensorSettings
        Gain, read noise, black level and ADC depth (exposure is not used here).
    pixel_speckle : bool
        Add ``settings.speckle_contrast``'s pixel noise (:class:`SpeckledNoise`), as the bench's
        sensor model applies it to the laser light; False: shot, read and quantisation only.

    Returns
    -------
    float64 array of the broadcast shape.
    """
    peak, width, background = np.broadcast_arrays(
        *(np.asarray(v, dtype=np.float64) for v in (peak_counts, width_px, background_counts))
    )
    out = np.full(peak.shape, np.nan)
    ok = _usable(peak, width, background, settings)
    idx = np.flatnonzero(ok)
    if not idx.size:
        return out
    noise = crlb.NoiseModel.from_settings(settings)
    flat = out.reshape(-1)
    a = amplitude_from_peak(peak.reshape(-1)[idx], width.reshape(-1)[idx])
    params = np.stack(
        [a, np.zeros_like(a), width.reshape(-1)[idx], background.reshape(-1)[idx]], axis=-1
    )  # (N, 4): the bound does not depend on where the centre is, only on its pixel phase
    # Each line is bounded over its own window (crlb.window_reach of its width): lines of one
    # reach go to the bound together, so a wide line does not widen every other line's window.
    # The rows a narrower window leaves out carry no information on a centred line's row (its
    # derivative there is below exp(-32) of the peak's, and the centre is orthogonal to the
    # other parameters by symmetry): the result is the same to ~1e-15.
    reach = crlb.window_reach(params[:, 2])
    order = np.argsort(reach, kind="stable")
    bounds = np.flatnonzero(np.diff(reach[order])) + 1
    for group in np.split(order, bounds):
        for start in range(0, group.size, CHUNK):
            take = group[start : start + CHUNK]
            part = params[take]
            if pixel_speckle and settings.speckle_contrast > 0:
                noise = SpeckledNoise(
                    gain=noise.gain,
                    read_noise_e=noise.read_noise_e,
                    black_level=noise.black_level,
                    contrast=float(settings.speckle_contrast),
                    background=part[:, 3:4],
                )
            var = crlb.row_crlb(part, noise)["estimated"]
            flat[idx[take]] = np.sqrt(var)
    return out


def speckle_mm(
    contrast: float,
    wavelength_nm: float,
    f_number: float,
    magnification: float,
    pixel_pitch_um: float,
    sensitivity_px_per_mm: float,
) -> float:
    """Speckle-limited height uncertainty, mm: ``crlb.speckle_row_limit_px`` over the sensitivity.

    ``C lambda / (2 pi sin u')`` on the sensor (image-side aperture ``sin u' = 1 / (2 N (1 + M))``),
    which equals the object-side ``C lambda / (2 pi sin u sin theta)`` (Dorsch et al. 1994). 0 for
    ``contrast`` 0; NaN for a non-positive sensitivity.
    """
    if not (math.isfinite(sensitivity_px_per_mm) and sensitivity_px_per_mm > 0):
        return math.nan
    row = crlb.speckle_row_limit_px(contrast, wavelength_nm, f_number, magnification, pixel_pitch_um)
    return row / sensitivity_px_per_mm


def sigma_z_mm(
    peak_counts,
    width_px,
    background_counts,
    settings: sensor_model.SensorSettings,
    sensitivity_px_per_mm,
    speckle_mm: float | np.ndarray = 0.0,
) -> np.ndarray:
    """Predicted 1-sigma height uncertainty of measured points, mm.

    Parameters
    ----------
    peak_counts, width_px, background_counts : array_like, broadcastable
        The line in each point's column (see the module docstring): noise-free peak above the
        background (counts), Gaussian sigma across rows (px), background incl. black level (counts).
    settings : SensorSettings
        The sensor's noise (gain, read noise, black level, ADC bits).
    sensitivity_px_per_mm : array_like
        |d row / d height| at each point, px/mm (> 0).
    speckle_mm : float or array_like
        The speckle limit at the scene's contrast, mm (:func:`speckle_mm`); 0 leaves it out.

    Returns
    -------
    float64 array of the broadcast shape; NaN where the model does not hold (clipped or empty
    peak, non-positive width or sensitivity, non-finite input): flag those points, claim no sigma.
    """
    row = row_sigma_px(peak_counts, width_px, background_counts, settings)
    sens = np.asarray(sensitivity_px_per_mm, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        noise = np.where(sens > 0, row / np.abs(sens), np.nan)
    speckle = np.asarray(speckle_mm, dtype=np.float64)
    return np.sqrt(noise * noise + speckle * speckle)
