"""How far each built-in extractor is from the Cramér–Rao bound: its efficiency ``eta``.

``eta = scale(row error / predicted bound)`` on synthetic frames where the truth is exact
(:mod:`bench.model.line_frames`: pixel-integrated Gaussian lines at evenly spread subpixel phases,
exposed through the sensor model's shot, read and quantisation noise). ``eta = 1`` is an efficient
estimator; the rms includes the estimator's phase-dependent bias (pixel locking), which a scan's
points see at random phases too. A per-point sigma is the bound times ``eta``
(:mod:`bench.metrics.point_sigma`), the bound computed from the frame as a scan computes it.

:data:`EFFICIENCY` holds the values measured by :func:`measure` over :data:`CONDITIONS` (the
largest ratio over the conditions: a scan's lines span them) with the extractors' default
parameters; ``tests/metrics/test_efficiency.py`` measures them again and fails when a table entry
no longer matches. An extractor not in the table has no efficiency (NaN): its points get no sigma.

numpy and scipy only; the extractor is passed in as a callable, so this module imports none.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np

from bench.model import line_frames, uncertainty
from bench.model import sensor as sensor_model

#: The fraction of a Gaussian within 2 sigma.
COVERAGE = 0.9545

__all__ = ["CONDITIONS", "EFFICIENCY", "SETTINGS", "efficiency", "measure", "ratio"]

#: The sensor the table is measured with: 8-bit, shot noise dominated (the scenes' default).
SETTINGS = sensor_model.SensorSettings(read_noise_e=5.0, full_well_e=10_000.0, bits=8, black_level_counts=2.0)

#: (width px, peak counts above background, background counts, speckle contrast): narrow
#: rendered lines to wide defocused ones, dim to bright, on a dark belt; shot and read noise only.
#: (Measured with the sensor model's pixel speckle, C = 0.1, the Gaussian fit's ratio reaches
#: 2.1-2.4 on these frames, while the speckle share of a rendered scan's error behaves like ~1.3:
#: the table keeps the speckle-free ratios, which the rendered-scan tests check end to end.)
CONDITIONS = (
    (0.8, 60.0, 4.0, 0.0),
    (1.0, 120.0, 4.0, 0.0),
    (1.5, 60.0, 4.0, 0.0),
    (1.5, 180.0, 10.0, 0.0),
    (1.75, 160.0, 24.0, 0.0),
    (2.5, 120.0, 4.0, 0.0),
)

#: Measured ``eta`` per built-in extractor (max over :data:`CONDITIONS`, rounded up to 0.01).
EFFICIENCY = {
    "blais_rioux": 2.29,
    "cog": 1.60,
    "cog_window": 1.60,
    "fir_peak": 1.63,
    "gaussian": 1.29,
    "max": 21.6,  # its error is the row's rounding, uniform over +-0.5 px: far from Gaussian
    "parabola": 6.66,
    "plateau_center": 6.53,
    "robust": 1.56,
    "steger": 1.64,
}


def efficiency(extractor: str) -> float:
    """The table's ``eta`` for ``extractor`` (its name without parameters), NaN if not measured."""
    return float(EFFICIENCY.get(str(extractor).split(":")[0].split("[")[0], math.nan))


def ratio(
    extract: Callable[[np.ndarray], object],
    width_px: float,
    peak_counts: float,
    background_counts: float,
    contrast: float = 0.0,
    *,
    settings: sensor_model.SensorSettings = SETTINGS,
    columns: int = 2000,
    height: int = 48,
    seed: int = 0,
) -> float:
    """The scale of ``extract``'s row error over the predicted bound, on one condition.

    ``extract(frame)`` returns an object with ``rows`` (W,) (NaN: no line), ``width`` ((W,) or
    None) and ``saturated`` (W,) as :class:`extractors.base.LineResult` does. The frame is
    ``columns`` columns of pixel-integrated lines at random subpixel phases, the centred pixel
    ``peak_counts`` above ``background_counts`` (black level included), exposed by
    :func:`bench.model.sensor.apply_electrons` (speckle of ``contrast``, shot, read noise, gain,
    rounding). The bound of each column is computed exactly as a scan computes it
    (:func:`bench.metrics.point_sigma.frame_line_model` on the frame, then
    :func:`bench.model.uncertainty.row_sigma_px` with the pixel speckle), so the ratio calibrates
    what a scan claims, its inputs' own noise included. The scale is half the 95.45 % quantile of
    ``|error| / bound``: a Gaussian error's rms, what a 2-sigma claim needs (rare outliers would
    inflate an rms without moving that claim).
    """
    from bench.metrics import point_sigma

    settings = dataclasses.replace(settings, speckle_contrast=float(contrast))
    rng = np.random.default_rng(seed)
    centre = height / 2 + rng.uniform(-0.5, 0.5, columns)
    g0 = math.sqrt(2 * math.pi) * width_px * (2 * _ndtr(0.5 / width_px) - 1)  # centred pixel / a
    a = peak_counts / g0
    gain = sensor_model.gain_counts_per_e(settings)
    clean = line_frames.gaussian_line(centre, width_px, height=height, amplitude=a, background=0.0)
    ambient_e = max(background_counts - settings.black_level_counts, 0.0) / gain
    frame = sensor_model.apply_electrons(clean / gain, ambient_e, settings, seed=seed)
    result = extract(frame)
    rows = np.asarray(result.rows, dtype=np.float64)
    ok = np.isfinite(rows)
    if ok.mean() < 0.99:
        raise ValueError(f"efficiency.ratio: the extractor found the line in only {ok.mean():.1%} of columns")
    model = point_sigma.frame_line_model(frame, rows, result.width, result.saturated)
    bound = uncertainty.row_sigma_px(
        model["peak"], model["width"], model["background"], settings, pixel_speckle=True
    )
    ok &= np.isfinite(bound) & (model["flags"] == 0)
    z = np.abs(rows[ok] - centre[ok]) / bound[ok]
    return float(np.quantile(z, COVERAGE)) / 2.0


def measure(extract: Callable[[np.ndarray], np.ndarray], **kwargs) -> dict:
    """``{condition: ratio}`` over :data:`CONDITIONS` and their max (``"max"``)."""
    out = {cond: ratio(extract, *cond, **kwargs) for cond in CONDITIONS}
    out["max"] = max(out.values())
    return out


def _ndtr(x: float) -> float:
    return 0.5 * (1.0 + math.erf(x / math.sqrt(2.0)))
