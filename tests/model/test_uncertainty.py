"""The predicted height uncertainty: closed-form noise and speckle limits, quadrature, NaN where the
line model does not hold."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.special import ndtr

from bench.model import crlb, sensor, uncertainty

#: A 16-bit sensor, 1 count per electron, no read noise: shot noise dominates the 1/12 count².
SHOT_ONLY = sensor.SensorSettings(
    read_noise_e=0.0, full_well_e=60000.0, gain_counts_per_e=1.0, bits=16, black_level_counts=0.0
)


def test_peak_to_amplitude_is_the_centred_pixel_integral():
    c = 1.3
    a = uncertainty.amplitude_from_peak(100.0, c)
    # The centred pixel of the line model holds exactly the peak.
    assert crlb.line_mean(np.array([0.0]), np.array([a, 0.0, c, 0.0]))[0] == pytest.approx(100.0, rel=1e-12)
    # A wide line's centre pixel is its amplitude (the Gaussian is flat across one pixel).
    assert uncertainty.amplitude_from_peak(100.0, 50.0) == pytest.approx(100.0, rel=1e-4)


def test_shot_noise_limit_matches_poisson_closed_form():
    # Pure Poisson, N electrons in the line: var(r0) >= c² / N (crlb's module docstring).
    c, peak, sens = 4.0, 20000.0, 2.5
    sigma = uncertainty.sigma_z_mm(peak, c, 0.0, SHOT_ONLY, sens)
    a = peak / (math.sqrt(2 * math.pi) * c * (2 * ndtr(0.5 / c) - 1))
    n_electrons = a * c * math.sqrt(2 * math.pi)
    assert sigma == pytest.approx(math.sqrt(c * c / n_electrons) / sens, rel=0.02)


def test_speckle_limit_equals_the_object_side_formula():
    # Dorsch et al.: C lambda / (2 pi sin u sin theta), sin u = M / (2 N (1 + M)); the line moves
    # M sin(theta) / pitch px per mm of height.
    contrast, wl, n, m, pitch, theta = 0.3, 660.0, 4.0, 0.05, 6.0, math.radians(30)
    sens = m * math.sin(theta) / (pitch * 1e-3)
    expected = crlb.speckle_depth_limit_mm(contrast, wl, m / (2 * n * (1 + m)), math.sin(theta))
    assert uncertainty.speckle_mm(contrast, wl, n, m, pitch, sens) == pytest.approx(expected, rel=1e-12)
    assert uncertainty.speckle_mm(0.0, wl, n, m, pitch, sens) == 0.0
    assert math.isnan(uncertainty.speckle_mm(contrast, wl, n, m, pitch, 0.0))


def test_noise_and_speckle_add_in_quadrature():
    settings = sensor.SensorSettings()
    noise = float(uncertainty.sigma_z_mm(150.0, 1.0, 3.0, settings, 2.0))
    both = float(uncertainty.sigma_z_mm(150.0, 1.0, 3.0, settings, 2.0, speckle_mm=0.05))
    assert noise > 0
    assert both == pytest.approx(math.hypot(noise, 0.05), rel=1e-12)
    # The row bound over the sensitivity, nothing else.
    row = float(uncertainty.row_sigma_px(150.0, 1.0, 3.0, settings))
    assert noise == pytest.approx(row / 2.0, rel=1e-12)


def test_brighter_lines_are_more_certain():
    settings = sensor.SensorSettings()
    sigma = uncertainty.sigma_z_mm(np.array([20.0, 60.0, 180.0]), 1.2, 2.0, settings, 3.0)
    assert np.all(np.diff(sigma) < 0)


def test_nan_where_the_model_does_not_hold():
    settings = sensor.SensorSettings()  # 8 bits: full scale 255
    peak = np.array([[100.0, 260.0, 0.0], [100.0, 100.0, np.nan]])
    width = np.array([[1.0, 1.0, 1.0], [-1.0, 1.0, 1.0]])
    sens = np.array([[2.0, 2.0, 2.0], [2.0, 0.0, 2.0]])
    sigma = uncertainty.sigma_z_mm(peak, width, 5.0, settings, sens)
    assert sigma.shape == (2, 3)
    assert np.isfinite(sigma[0, 0])
    # Clipped, empty, negative width, zero sensitivity, NaN input: no sigma is claimed.
    assert np.isnan(sigma[0, 1:]).all() and np.isnan(sigma[1]).all()


def test_arrays_are_chunked_without_changing_the_result(monkeypatch):
    settings = sensor.SensorSettings()
    rng = np.random.default_rng(0)
    peak = rng.uniform(20, 200, (7, 9))
    width = rng.uniform(0.6, 2.5, (7, 9))
    whole = uncertainty.sigma_z_mm(peak, width, 2.0, settings, 2.5, 0.01)
    monkeypatch.setattr(uncertainty, "CHUNK", 5)
    np.testing.assert_allclose(
        uncertainty.sigma_z_mm(peak, width, 2.0, settings, 2.5, 0.01), whole, rtol=1e-12
    )


def test_each_line_is_bounded_over_its_own_window():
    # Lines of mixed widths in one call: each gets the bound it gets alone (one wide line does
    # not widen the others' windows), to rounding.
    settings = sensor.SensorSettings(speckle_contrast=0.1)
    rng = np.random.default_rng(4)
    peak = rng.uniform(20, 200, 60)
    width = rng.uniform(0.6, 3.0, 60)
    width[7] = 9.0
    background = rng.uniform(0, 20, 60)
    together = uncertainty.row_sigma_px(peak, width, background, settings, pixel_speckle=True)
    alone = [
        uncertainty.row_sigma_px(peak[i], width[i], background[i], settings, pixel_speckle=True)
        for i in range(60)
    ]
    assert np.isfinite(together).all()
    np.testing.assert_allclose(together, alone, rtol=1e-12)
