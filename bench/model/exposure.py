"""Auto-exposure: the highest real surface just barely not clipping.

A sensor user sets the exposure so that the line is bright but not clipped on the surfaces that
matter, and accepts that glints clip (they are flagged ``saturated`` by the truth). Here: the
exposure that puts the :data:`PERCENTILE`-th percentile of the per-column noise-free line peaks,
raised by the scene's speckle (mean + :data:`SPECKLE_SIGMAS` contrasts, the speckle highs a
real line shows), at :data:`TARGET_FRACTION` of full scale. Without speckle that is the noise-free
95th percentile at 90 %; with the bench's usual contrast 0.1 the noise-free peak sits at 75 %.
The top 5 % of columns (glints, a surface facing the laser head-on) may clip; the rest stays
below full scale. (Measured on a designed flat part, where every column's line is equally bright:
at 90 % noise-free, 14 % of the columns clipped from speckle alone; with the speckle highs at 90 %,
see ``tests/model/test_exposure.py``.)

Counts are linear in the exposure time below the well's capacity (``sensor`` model: electrons =
radiance · k · t, counts = black + gain · electrons), so one noise-free evaluation at a unit
exposure gives the answer in closed form. A scene asks for it with the ``scheimpflug`` property
``auto_exposure`` (boolean); the value used goes into ``meta.json`` (``exposure``).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from bench.model import sensor

#: Percentile of the per-column line peaks that is put at :data:`TARGET_FRACTION` of full scale.
PERCENTILE = 95.0
#: Fraction of the ADC's full scale the percentile lands on.
TARGET_FRACTION = 0.9
#: Speckle highs: the line peak times (1 + SPECKLE_SIGMAS * speckle contrast) is put at the target.
SPECKLE_SIGMAS = 2.0
#: A column holds the line when its laser peak exceeds the ambient light at that pixel by this
#: factor (columns in shadow or with no target are left out of the percentile).
LINE_OVER_AMBIENT = 1.0


def line_peaks(laser: np.ndarray, ambient: np.ndarray, settings: sensor.SensorSettings) -> np.ndarray:
    """(C,) noise-free peak electrons per unit exposure (1 µs) of the columns that hold the line.

    Parameters
    ----------
    laser, ambient : (H, W) float radiance, W/(mm² sr)
    settings : SensorSettings (its exposure time is ignored)
    """
    laser = np.asarray(laser, dtype=np.float64)
    ambient = np.broadcast_to(np.asarray(ambient, dtype=np.float64), laser.shape)
    k = sensor.electrons_per_radiance(dataclasses.replace(settings, exposure_time_us=1.0))
    rows = np.argmax(laser, axis=0)
    cols = np.arange(laser.shape[1])
    peak_laser = laser[rows, cols]
    holds_line = peak_laser > LINE_OVER_AMBIENT * ambient[rows, cols]
    return ((laser + ambient).max(axis=0) * k)[holds_line]


def auto_exposure_us(laser: np.ndarray, ambient: np.ndarray, settings: sensor.SensorSettings) -> float:
    """Exposure time (µs) that puts the 95th percentile of the line peaks' speckle highs at 90 % of
    full scale.

    Raises ValueError when no column holds the line (nothing to expose for).
    """
    peaks = line_peaks(laser, ambient, settings)
    if not peaks.size or not np.isfinite(peaks).all() or peaks.max() <= 0:
        raise ValueError("auto exposure: no column holds the laser line in the rendered frame")
    target_counts = TARGET_FRACTION * sensor.full_scale(settings) - float(settings.black_level_counts)
    target_e = min(target_counts / sensor.gain_counts_per_e(settings), float(settings.full_well_e))
    speckle_high = 1.0 + SPECKLE_SIGMAS * float(settings.speckle_contrast)
    return float(target_e / (np.percentile(peaks, PERCENTILE) * speckle_high))


def resolve(
    settings: sensor.SensorSettings, laser: np.ndarray, ambient: np.ndarray, *, auto: bool
) -> tuple[sensor.SensorSettings, dict]:
    """The settings to expose with, and what ``meta.json`` records about the exposure.

    ``auto=False`` returns the settings unchanged (``{"mode": "fixed", "exposure_time_us": t}``).
    """
    if not auto:
        return settings, {"mode": "fixed", "exposure_time_us": settings.exposure_time_us}
    t = auto_exposure_us(laser, ambient, settings)
    chosen = dataclasses.replace(settings, exposure_time_us=t)
    electrons = np.minimum(line_peaks(laser, ambient, chosen) * t, float(chosen.full_well_e))
    counts = float(chosen.black_level_counts) + sensor.gain_counts_per_e(chosen) * electrons
    return chosen, {
        "mode": "auto",
        "exposure_time_us": t,
        "percentile": PERCENTILE,
        "target_fraction": TARGET_FRACTION,
        "speckle_high": 1.0 + SPECKLE_SIGMAS * float(settings.speckle_contrast),
        "line_columns": int(electrons.size),
        "clipped_line_columns": int(np.sum(counts >= sensor.full_scale(chosen) - 0.5)),
    }
