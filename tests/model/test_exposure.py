"""Auto-exposure: the 95th percentile of the line peaks' speckle highs at 90 % of full scale."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from bench.model import exposure, sensor


def _settings(**kw):
    return sensor.SensorSettings(exposure_time_us=1000.0, wavelength_nm=660.0, f_number=4.0, **kw)


def _line(width=200, height=40, peaks=None):
    """A Gaussian line at row 20 with the given per-column peak radiance (W/(mm² sr))."""
    rows = np.arange(height)[:, None]
    return np.exp(-0.5 * ((rows - 20) / 1.2) ** 2) * np.asarray(peaks)[None, :]


def test_auto_exposure_puts_the_95th_percentile_at_the_target():
    rng = np.random.default_rng(0)
    peaks = rng.uniform(1e-6, 2e-6, 200)
    laser = _line(peaks=peaks)
    s = _settings()
    t = exposure.auto_exposure_us(laser, 0.0, s)
    chosen = dataclasses.replace(s, exposure_time_us=t)
    counts = sensor.expected_counts(laser, 0.0, chosen).max(axis=0)
    assert np.percentile(counts, 95) == pytest.approx(0.9 * sensor.full_scale(s), rel=1e-6)
    # 5 % of the columns lie above the percentile: at most those clip.
    assert np.mean(counts >= sensor.full_scale(s)) <= 0.05


def test_speckle_lowers_the_noise_free_target():
    laser = _line(peaks=np.full(100, 1e-6))
    t0 = exposure.auto_exposure_us(laser, 0.0, _settings())
    t1 = exposure.auto_exposure_us(laser, 0.0, _settings(speckle_contrast=0.1))
    assert t1 == pytest.approx(t0 / (1 + exposure.SPECKLE_SIGMAS * 0.1))


def test_columns_without_the_line_do_not_count():
    peaks = np.concatenate([np.full(50, 1e-6), np.zeros(150)])  # 3/4 of the columns: ambient only
    laser = _line(peaks=peaks)
    ambient = np.full(laser.shape, 1e-8)
    t = exposure.auto_exposure_us(laser, ambient, _settings())
    only_line = exposure.auto_exposure_us(laser[:, :50], ambient[:, :50], _settings())
    assert t == pytest.approx(only_line)


def test_no_line_is_an_error_and_fixed_mode_changes_nothing():
    with pytest.raises(ValueError, match="no column holds the laser line"):
        exposure.auto_exposure_us(np.zeros((10, 10)), 1e-7, _settings())
    s = _settings()
    same, info = exposure.resolve(s, np.zeros((4, 4)), 0.0, auto=False)
    assert same is s and info == {"mode": "fixed", "exposure_time_us": 1000.0}
    chosen, info = exposure.resolve(s, _line(peaks=np.full(30, 1e-6)), 0.0, auto=True)
    assert info["mode"] == "auto" and info["exposure_time_us"] == chosen.exposure_time_us
    assert info["line_columns"] == 30 and info["clipped_line_columns"] == 0
