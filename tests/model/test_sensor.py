"""Tests of the sensor model (bench.model.sensor): noise statistics, ADC, speckle, seeds, validation."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from bench.model import sensor
from bench.model.sensor import SensorSettings

# Unit gain, no read noise, deep well: counts == electrons, so noise statistics read directly.
UNIT = SensorSettings(full_well_e=60_000, read_noise_e=0.0, gain_counts_per_e=1.0, bits=16)


def flat(value: float, shape=(256, 256)) -> np.ndarray:
    return np.full(shape, float(value))


def test_shot_noise_is_poisson():
    counts = sensor.apply_electrons(flat(400.0), 0.0, UNIT, seed=1).astype(np.float64)
    assert counts.mean() == pytest.approx(400.0, rel=0.01)
    assert counts.var() == pytest.approx(400.0, rel=0.03)


def test_ambient_and_laser_add_in_shot_noise():
    counts = sensor.apply_electrons(flat(150.0), flat(250.0), UNIT, seed=2).astype(np.float64)
    assert counts.mean() == pytest.approx(400.0, rel=0.01)
    assert counts.var() == pytest.approx(400.0, rel=0.03)


def test_read_noise_adds_variance():
    settings = dataclasses.replace(UNIT, read_noise_e=15.0, black_level_counts=100.0)
    counts = sensor.apply_electrons(flat(400.0), 0.0, settings, seed=3).astype(np.float64)
    assert counts.mean() == pytest.approx(500.0, rel=0.01)
    # Poisson 400 + read 225 + quantisation 1/12
    assert counts.var() == pytest.approx(400.0 + 225.0 + 1 / 12, rel=0.03)


def test_gain_scales_mean_and_variance():
    settings = dataclasses.replace(UNIT, gain_counts_per_e=0.5)
    counts = sensor.apply_electrons(flat(4000.0), 0.0, settings, seed=4).astype(np.float64)
    assert counts.mean() == pytest.approx(2000.0, rel=0.01)
    assert counts.var() == pytest.approx(0.25 * 4000.0, rel=0.04)


@pytest.mark.parametrize("bits, dtype", [(8, np.uint8), (10, np.uint16), (12, np.uint16), (16, np.uint16)])
def test_bits_full_scale_and_clipping(bits, dtype):
    settings = SensorSettings(bits=bits, full_well_e=1000.0, read_noise_e=3.0)
    top = 2**bits - 1
    assert sensor.full_scale(settings) == top
    # default gain: full scale exactly at full well
    assert sensor.gain_counts_per_e(settings) == pytest.approx(top / 1000.0)
    counts = sensor.apply_electrons(flat(5000.0, (32, 32)), 0.0, settings, seed=0)
    assert counts.dtype == dtype
    assert counts.max() == top
    # clipped at the well: only read noise (3 e- rms) pulls pixels below full scale; a pixel reads
    # full scale when the noise is above -0.5 count (rounding)
    sigma_counts = 3.0 * top / 1000.0
    assert (counts >= top - 6 * sigma_counts - 0.5).all()
    p_top = 0.5 * (1 + math.erf(0.5 / sigma_counts / math.sqrt(2)))
    assert (counts == top).mean() == pytest.approx(p_top, abs=0.06)
    dark = sensor.apply_electrons(flat(0.0, (32, 32)), 0.0, settings, seed=0)
    assert dark.min() == 0  # negative read noise clips at 0


def test_adc_clips_at_full_scale_with_high_gain():
    settings = dataclasses.replace(UNIT, bits=8, gain_counts_per_e=1.0)
    counts = sensor.apply_electrons(flat(1000.0, (16, 16)), 0.0, settings, seed=0)
    assert counts.dtype == np.uint8
    assert (counts == 255).all()


def test_expected_counts_gain_black_level_clipping():
    settings = SensorSettings(bits=10, full_well_e=2000.0, gain_counts_per_e=0.4, black_level_counts=64.0)
    k = sensor.electrons_per_radiance(settings)
    laser = np.array([[0.0, 500.0, 1500.0, 9000.0]]) / k
    out = sensor.expected_counts(laser, 500.0 / k, settings)
    assert out.dtype == np.float64
    np.testing.assert_allclose(out, [[64 + 200, 64 + 400, 64 + 800, 64 + 800]], rtol=1e-12)
    settings = dataclasses.replace(settings, gain_counts_per_e=1.0)
    out = sensor.expected_counts(laser, 500.0 / k, settings)
    np.testing.assert_allclose(out[0, :2], [564.0, 1023.0])  # ADC clip at 1023


def test_electrons_per_radiance_is_physical():
    s = SensorSettings(
        exposure_time_us=2000.0, quantum_efficiency=0.5, pixel_pitch_um=5.0, f_number=2.0, wavelength_nm=500.0
    )
    irradiance = math.pi / (4 * 2.0**2)  # W/mm^2 per W/(mm^2 sr)
    energy = irradiance * (5e-3) ** 2 * 2e-3  # J per pixel
    photons = energy / (6.62607015e-34 * 299792458.0 / 500e-9)
    assert sensor.electrons_per_radiance(s) == pytest.approx(0.5 * photons, rel=1e-12)
    # doubling the F-number quarters the signal
    s2 = dataclasses.replace(s, f_number=4.0)
    assert sensor.electrons_per_radiance(s2) == pytest.approx(sensor.electrons_per_radiance(s) / 4)


def test_expose_matches_apply_electrons():
    s = dataclasses.replace(UNIT, speckle_contrast=0.5, f_number=16.0, seed=7)
    k = sensor.electrons_per_radiance(s)
    laser = np.linspace(0, 800, 64 * 64).reshape(64, 64)
    np.testing.assert_array_equal(sensor.expose(laser / k, 50 / k, s), sensor.apply_electrons(laser, 50.0, s))


@pytest.mark.parametrize("contrast", [0.3, 1.0])
def test_speckle_contrast(contrast):
    s = dataclasses.replace(
        UNIT, speckle_contrast=contrast, f_number=8.0, pixel_pitch_um=3.0, magnification=0.0
    )
    # huge signal: shot noise (1/sqrt(1e6) = 0.1 %) is negligible next to the speckle
    counts = sensor.apply_electrons(
        flat(1e6, (384, 384)),
        0.0,
        dataclasses.replace(s, full_well_e=1e8, bits=16, gain_counts_per_e=0.01),
        seed=5,
    ).astype(np.float64)
    measured = counts.std() / counts.mean()
    assert measured == pytest.approx(contrast, rel=0.05)


def test_speckle_pattern_statistics():
    rng = np.random.default_rng(0)
    pattern = sensor.speckle_pattern((512, 512), 4.0, rng)
    assert pattern.dtype == np.float64
    assert pattern.mean() == pytest.approx(1.0, abs=1e-12)
    assert (pattern >= 0).all()
    assert pattern.std() == pytest.approx(1.0, rel=0.05)
    # exponential statistics: P(I > 2) = exp(-2)
    assert (pattern > 2).mean() == pytest.approx(math.exp(-2), rel=0.08)


def test_fine_grains_are_the_white_field_the_fft_would_give():
    """Grains up to 1.22 sqrt(2) px fill the pupil: the pattern (drawn without the FFT) has the
    distribution of the band-limited construction done in full here with numpy (two-sample KS),
    exponential intensities and no correlation between neighbours; a coarser grain keeps the
    FFT's correlated pattern."""
    from scipy import stats

    shape = (66, 640)  # a scan band
    rng = np.random.default_rng(11)
    spectrum = rng.standard_normal(shape) + 1j * rng.standard_normal(shape)  # every frequency
    field = np.fft.ifft2(spectrum)
    oracle = field.real**2 + field.imag**2
    oracle /= oracle.mean()
    pattern = sensor.speckle_pattern(shape, 1.1, np.random.default_rng(12))
    assert pattern.mean() == pytest.approx(1.0, abs=1e-12)
    assert stats.ks_2samp(pattern.ravel(), oracle.ravel()).pvalue > 0.01
    assert stats.kstest(pattern.ravel(), "expon").pvalue > 0.01
    for a, b in ((pattern[:, 1:], pattern[:, :-1]), (pattern[1:], pattern[:-1])):
        assert abs(np.corrcoef(a.ravel(), b.ravel())[0, 1]) < 0.02
    coarse = sensor.speckle_pattern((256, 256), 4.0, np.random.default_rng(4))
    assert np.corrcoef(coarse[:, 1:].ravel(), coarse[:, :-1].ravel())[0, 1] > 0.3


def autocorrelation_fwhm(image: np.ndarray) -> float:
    """FWHM (px) of the normalised autocovariance along rows and columns, averaged."""
    z = image - image.mean()
    ac = np.fft.ifft2(np.abs(np.fft.fft2(z)) ** 2).real
    ac /= ac[0, 0]
    widths = []
    for profile in (ac[:, 0], ac[0, :]):
        i = int(np.argmax(profile < 0.5))
        hwhm = (i - 1) + (profile[i - 1] - 0.5) / (profile[i - 1] - profile[i])
        widths.append(2 * hwhm)
    return float(np.mean(widths))


def test_speckle_grain_grows_with_f_number():
    base = SensorSettings(wavelength_nm=660.0, pixel_pitch_um=2.0, magnification=0.2)
    measured = []
    for f_number in (4.0, 8.0, 16.0):
        s = dataclasses.replace(base, f_number=f_number)
        grain = sensor.speckle_grain_px(s)
        assert grain == pytest.approx(2.44 * 0.66 * 1.2 * f_number / 2.0)
        fwhm = autocorrelation_fwhm(sensor.speckle_pattern((512, 512), grain, np.random.default_rng(1)))
        # Airy-shaped autocovariance: FWHM = 1.029 lambda N_eff = 0.4217 grain diameter
        assert fwhm == pytest.approx(0.4217 * grain, rel=0.3)
        measured.append(fwhm)
    assert measured[0] < measured[1] < measured[2]
    assert measured[2] / measured[0] == pytest.approx(4.0, rel=0.3)


def test_speckle_leaves_ambient_untouched():
    ambient = flat(300.0, (64, 64))
    plain = sensor.apply_electrons(np.zeros((64, 64)), ambient, UNIT, seed=9)
    speckled = sensor.apply_electrons(
        np.zeros((64, 64)), ambient, dataclasses.replace(UNIT, speckle_contrast=1.0), seed=9
    )
    np.testing.assert_array_equal(plain, speckled)
    # and with a laser component present, speckle does change the frame
    laser = flat(300.0, (64, 64))
    assert not np.array_equal(
        sensor.apply_electrons(laser, ambient, UNIT, seed=9),
        sensor.apply_electrons(laser, ambient, dataclasses.replace(UNIT, speckle_contrast=1.0), seed=9),
    )


def test_seeds_reproducible():
    s = dataclasses.replace(UNIT, speckle_contrast=0.7, read_noise_e=4.0)
    laser = flat(500.0, (48, 40))
    a = sensor.apply_electrons(laser, 20.0, s, seed=11)
    np.testing.assert_array_equal(a, sensor.apply_electrons(laser, 20.0, s, seed=11))
    assert not np.array_equal(a, sensor.apply_electrons(laser, 20.0, s, seed=12))
    # settings.seed is the default; the argument overrides it
    np.testing.assert_array_equal(a, sensor.apply_electrons(laser, 20.0, dataclasses.replace(s, seed=11)))
    p1 = sensor.speckle_pattern((32, 32), 5.0, np.random.default_rng(3))
    np.testing.assert_array_equal(p1, sensor.speckle_pattern((32, 32), 5.0, np.random.default_rng(3)))


@pytest.mark.parametrize(
    "field, value",
    [
        ("exposure_time_us", 0.0),
        ("quantum_efficiency", 1.5),
        ("pixel_pitch_um", -1.0),
        ("f_number", float("nan")),
        ("wavelength_nm", 0.0),
        ("full_well_e", 0.0),
        ("read_noise_e", -0.1),
        ("gain_counts_per_e", 0.0),
        ("black_level_counts", 255.0),
        ("bits", 14),
        ("speckle_contrast", 1.2),
        ("magnification", -0.5),
        ("seed", -1),
    ],
)
def test_bad_settings_name_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        SensorSettings(**{field: value})


def test_bad_inputs():
    with pytest.raises(ValueError, match="negative"):
        sensor.apply_electrons(-flat(1.0, (4, 4)), 0.0, UNIT)
    with pytest.raises(ValueError, match="NaN"):
        sensor.apply_electrons(flat(np.nan, (4, 4)), 0.0, UNIT)
    with pytest.raises(ValueError, match="shape"):
        sensor.apply_electrons(flat(1.0, (4, 4)), flat(1.0, (3, 4)), UNIT)
    with pytest.raises(ValueError, match="2-D"):
        sensor.expose(np.ones(5), 0.0, UNIT)
    with pytest.raises(ValueError, match="grain_px"):
        sensor.speckle_pattern((8, 8), 0.0, np.random.default_rng())
