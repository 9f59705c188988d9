"""Camera electronics: radiance -> electrons -> speckle -> shot/read noise -> gain/ADC -> counts.

The pipeline, in order:

1. exposure: scene radiance L (W/(mm^2 sr)) at the entrance pupil becomes sensor irradiance
   ``E = L * pi / (4 N^2)`` (W/mm^2, on-axis, no cos^4 fall-off or (1+M)^2 finite-conjugate factor),
   energy per pixel ``E * A_px * t``, photons ``/ (h c / lambda)``, electrons ``* QE``;
2. speckle: the laser electrons (only them, ambient light is incoherent) are multiplied by a
   spatially correlated, mean-1 speckle pattern of contrast C (see :func:`speckle_pattern`);
3. shot noise: Poisson in electrons; the well clips at ``full_well_e``;
4. read noise: additive Gaussian, ``read_noise_e`` electrons rms;
5. gain and ADC: ``counts = black_level + gain * electrons``, rounded, clipped to
   ``0 .. 2**bits - 1``.

Randomness comes from one numpy ``SeedSequence`` split into independent streams for speckle, shot
and read noise, so a given seed is reproducible and switching speckle on or off does not change the
shot and read noise draws. This module is numpy only (no Mitsuba).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

__all__ = [
    "PLANCK_J_S",
    "SPEED_OF_LIGHT_M_S",
    "SensorSettings",
    "apply_electrons",
    "electrons_per_radiance",
    "expected_counts",
    "expected_counts_from_electrons",
    "expose",
    "full_scale",
    "gain_counts_per_e",
    "mean_electrons",
    "speckle_grain_px",
    "speckle_pattern",
]

PLANCK_J_S = 6.62607015e-34
SPEED_OF_LIGHT_M_S = 299_792_458.0
SUPPORTED_BITS = (8, 10, 12, 16)


def _finite(value) -> bool:
    return isinstance(value, int | float | np.integer | np.floating) and math.isfinite(float(value))


@dataclasses.dataclass(frozen=True)
class SensorSettings:
    """Exposure, optics and electronics of the camera.

    Attributes
    ----------
    exposure_time_us : float
        Integration time in microseconds (> 0).
    quantum_efficiency : float
        Electrons per incident photon at ``wavelength_nm`` (0 < QE <= 1).
    pixel_pitch_um : float
        Pixel pitch in micrometres (square pixels, 100 % fill factor).
    f_number : float
        Radiometric F-number N of the lens (> 0); for a pinhole camera the scene supplies an
        equivalent. Also sets the speckle grain with ``magnification``.
    wavelength_nm : float
        Laser wavelength in nm (photon energy and speckle grain).
    full_well_e : float
        Well capacity in electrons; collected charge clips there.
    read_noise_e : float
        Read noise, electrons rms (>= 0).
    gain_counts_per_e : float or None
        ADC gain in counts per electron; None: ``(2**bits - 1 - black_level_counts) / full_well_e``,
        i.e. full scale is reached at full well.
    black_level_counts : float
        Offset added before quantisation, counts (>= 0, below full scale).
    bits : int
        ADC depth, one of 8, 10, 12, 16.
    speckle_contrast : float
        Speckle contrast C = std/mean of the laser intensity, 0..1; 0 disables the speckle pass.
    magnification : float
        Lateral magnification M (>= 0) of the imaging; speckle grain ~ 2.44 lambda (1+M) N.
    seed : int or None
        Default seed of the noise generator (None: fresh entropy each call).
    """

    exposure_time_us: float = 1000.0
    quantum_efficiency: float = 0.6
    pixel_pitch_um: float = 5.5
    f_number: float = 4.0
    wavelength_nm: float = 660.0
    full_well_e: float = 10_000.0
    read_noise_e: float = 5.0
    gain_counts_per_e: float | None = None
    black_level_counts: float = 0.0
    bits: int = 8
    speckle_contrast: float = 0.0
    magnification: float = 0.0
    seed: int | None = None

    def __post_init__(self):
        positive = ("exposure_time_us", "pixel_pitch_um", "f_number", "wavelength_nm", "full_well_e")
        for name in positive:
            value = getattr(self, name)
            if not _finite(value) or value <= 0:
                raise ValueError(f"SensorSettings.{name} must be a finite number > 0, got {value!r}")
        qe = self.quantum_efficiency
        if not _finite(qe) or not 0 < qe <= 1:
            raise ValueError(f"SensorSettings.quantum_efficiency must be in (0, 1], got {qe!r}")
        for name in ("read_noise_e", "magnification"):
            value = getattr(self, name)
            if not _finite(value) or value < 0:
                raise ValueError(f"SensorSettings.{name} must be a finite number >= 0, got {value!r}")
        if isinstance(self.bits, bool) or self.bits not in SUPPORTED_BITS:
            raise ValueError(f"SensorSettings.bits must be one of {SUPPORTED_BITS}, got {self.bits!r}")
        top = 2**self.bits - 1
        black = self.black_level_counts
        if not _finite(black) or not 0 <= black < top:
            raise ValueError(f"SensorSettings.black_level_counts must be in [0, {top}), got {black!r}")
        gain = self.gain_counts_per_e
        if gain is not None and (not _finite(gain) or gain <= 0):
            raise ValueError(f"SensorSettings.gain_counts_per_e must be None or a number > 0, got {gain!r}")
        c = self.speckle_contrast
        if not _finite(c) or not 0 <= c <= 1:
            raise ValueError(f"SensorSettings.speckle_contrast must be in [0, 1], got {c!r}")
        if self.seed is not None and (
            isinstance(self.seed, bool) or not isinstance(self.seed, int | np.integer) or self.seed < 0
        ):
            raise ValueError(f"SensorSettings.seed must be None or an int >= 0, got {self.seed!r}")


def full_scale(settings: SensorSettings) -> int:
    """Largest ADC output, ``2**bits - 1`` counts."""
    return 2**settings.bits - 1


def gain_counts_per_e(settings: SensorSettings) -> float:
    """Effective gain in counts/electron (resolves ``gain_counts_per_e=None``)."""
    if settings.gain_counts_per_e is not None:
        return float(settings.gain_counts_per_e)
    return (full_scale(settings) - float(settings.black_level_counts)) / float(settings.full_well_e)


def electrons_per_radiance(settings: SensorSettings) -> float:
    """Mean photo-electrons per pixel per unit radiance, e- / (W/(mm^2 sr)).

    ``E = L pi / (4 N^2)`` (W/mm^2) times pixel area (mm^2) and exposure (s) gives joules; divided
    by the photon energy ``h c / lambda`` and multiplied by QE gives electrons.
    """
    irradiance_per_radiance = math.pi / (4.0 * settings.f_number**2)  # (W/mm^2) per (W/(mm^2 sr))
    pixel_area_mm2 = (settings.pixel_pitch_um * 1e-3) ** 2
    exposure_s = settings.exposure_time_us * 1e-6
    photon_energy_j = PLANCK_J_S * SPEED_OF_LIGHT_M_S / (settings.wavelength_nm * 1e-9)
    return (
        irradiance_per_radiance * pixel_area_mm2 * exposure_s / photon_energy_j * settings.quantum_efficiency
    )


def mean_electrons(
    laser_radiance: np.ndarray, ambient_radiance: np.ndarray | float, settings: SensorSettings
) -> tuple[np.ndarray, np.ndarray]:
    """Mean laser and ambient photo-electrons per pixel of radiance maps (no noise, no clipping).

    Parameters
    ----------
    laser_radiance : (H, W) float, W/(mm^2 sr)
    ambient_radiance : (H, W) float or scalar, W/(mm^2 sr)

    Returns
    -------
    laser_e, ambient_e : (H, W) float64 electrons each; ``ambient_e`` is broadcast to the laser's
        shape (a read-only view when the ambient was a scalar).
    """
    k = electrons_per_radiance(settings)
    laser = np.asarray(laser_radiance, dtype=np.float64) * k
    ambient = np.broadcast_to(np.asarray(ambient_radiance, dtype=np.float64) * k, laser.shape)
    return laser, ambient


def speckle_grain_px(settings: SensorSettings) -> float:
    """Mean speckle grain diameter on the sensor, px: ``2.44 lambda (1 + M) N / pitch``."""
    grain_um = 2.44 * settings.wavelength_nm * 1e-3 * (1.0 + settings.magnification) * settings.f_number
    return grain_um / settings.pixel_pitch_um


def speckle_pattern(shape: tuple[int, int], grain_px: float, rng: np.random.Generator) -> np.ndarray:
    """Fully developed speckle intensity, spatially correlated, normalised to mean 1.

    A circular complex Gaussian field is band-limited by a circular pupil in the Fourier domain
    (cut-off ``1.22 / grain_px`` cycles/px, so the amplitude PSF's first zero is at
    ``grain_px / 2``); the intensity ``|field|^2`` then has exponential statistics (contrast 1) and
    an Airy-shaped autocovariance of FWHM ~ 0.42 ``grain_px``. Grains below ~2.4 px exceed the
    pixel grid's Nyquist limit and come out uncorrelated pixel to pixel (pixel averaging of sub-pixel
    grains is not modelled). The pattern is periodic over the frame (FFT); this is harmless for
    stationary statistics. Grains up to ``1.22 * sqrt(2)`` px (~1.73) leave the pupil holding
    every frequency of the grid: the field is then white, and the pattern is drawn as what the
    FFT would give, i.i.d. exponential intensities (the inverse DFT of i.i.d. circular complex
    Gaussians is one again), without the transform (a scan band: ~1 ms against ~4 ms).

    Parameters
    ----------
    shape : (H, W)
        Output shape, px.
    grain_px : float
        Grain diameter, px (> 0).
    rng : numpy.random.Generator

    Returns
    -------
    (H, W) float64
        Intensity multiplier, mean exactly 1.
    """
    if len(shape) != 2 or min(shape) < 1:
        raise ValueError(f"speckle_pattern: shape must be (H, W) with H, W >= 1, got {shape!r}")
    if not _finite(grain_px) or grain_px <= 0:
        raise ValueError(f"speckle_pattern: grain_px must be > 0, got {grain_px!r}")
    h, w = int(shape[0]), int(shape[1])
    cutoff = 1.22 / float(grain_px)  # cycles/px
    fy = np.fft.fftfreq(h)[:, None]
    fx = np.fft.fftfreq(w)[None, :]
    pupil = (fy * fy + fx * fx) <= cutoff * cutoff  # always holds DC
    if pupil.all():  # a white field: |field|^2 is exponential, pixel by pixel independent
        intensity = rng.standard_exponential((h, w))
    else:
        # White complex Gaussian spectrum restricted to the pupil == low-passed white field.
        spectrum = np.zeros((h, w), dtype=np.complex128)
        n = int(pupil.sum())
        spectrum[pupil] = rng.standard_normal(n) + 1j * rng.standard_normal(n)
        field = np.fft.ifft2(spectrum)
        intensity = field.real**2 + field.imag**2
    return intensity / intensity.mean(dtype=np.float64)


def _check_components(laser, ambient, what: str) -> tuple[np.ndarray, np.ndarray]:
    laser = np.asarray(laser, dtype=np.float64)
    if laser.ndim != 2 or laser.size == 0:
        raise ValueError(f"{what}: laser must be a non-empty 2-D (H, W) array, got shape {laser.shape}")
    try:
        ambient = np.broadcast_to(np.asarray(ambient, dtype=np.float64), laser.shape)
    except ValueError:
        raise ValueError(
            f"{what}: ambient shape {np.shape(ambient)} does not match laser shape {laser.shape}"
        ) from None
    for name, arr in (("laser", laser), ("ambient", ambient)):
        if not np.isfinite(arr).all():
            raise ValueError(f"{what}: {name} has NaN or inf values")
        if (arr < 0).any():
            raise ValueError(f"{what}: {name} has negative values")
    return laser, ambient


def _check_settings(settings, what: str) -> None:
    if not isinstance(settings, SensorSettings):
        raise ValueError(f"{what}: settings must be a SensorSettings, got {type(settings).__name__}")


def _streams(seed: int | None) -> tuple[np.random.Generator, np.random.Generator, np.random.Generator]:
    """Independent generators for speckle, shot and read noise from one seed."""
    speckle_ss, shot_ss, read_ss = np.random.SeedSequence(seed).spawn(3)
    return np.random.default_rng(speckle_ss), np.random.default_rng(shot_ss), np.random.default_rng(read_ss)


def _to_counts(electrons: np.ndarray, settings: SensorSettings) -> np.ndarray:
    counts = settings.black_level_counts + gain_counts_per_e(settings) * electrons
    counts = np.clip(np.rint(counts), 0, full_scale(settings))
    return counts.astype(np.uint8 if settings.bits == 8 else np.uint16)


def apply_electrons(
    laser_e: np.ndarray,
    ambient_e: np.ndarray | float,
    settings: SensorSettings,
    seed: int | None = None,
) -> np.ndarray:
    """Turn mean photo-electrons into a noisy digital frame (the core of :func:`expose`).

    Parameters
    ----------
    laser_e : (H, W) float
        Mean laser electrons per pixel (>= 0); multiplied by speckle.
    ambient_e : (H, W) float or scalar
        Mean ambient (incoherent) electrons per pixel (>= 0); never speckled.
    settings : SensorSettings
    seed : int or None
        Overrides ``settings.seed`` when given.

    Returns
    -------
    (H, W) uint8 (bits 8) or uint16 (other depths)
        Counts, clipped to ``0 .. full_scale(settings)``.
    """
    _check_settings(settings, "apply_electrons")
    laser_e, ambient_e = _check_components(laser_e, ambient_e, "apply_electrons")
    speckle_rng, shot_rng, read_rng = _streams(settings.seed if seed is None else seed)

    mean_e = laser_e
    if settings.speckle_contrast > 0:
        c = settings.speckle_contrast
        pattern = speckle_pattern(laser_e.shape, speckle_grain_px(settings), speckle_rng)
        mean_e = laser_e * (1.0 - c + c * pattern)  # mean 1, std c
    # The well clips at full_well_e anyway; capping the Poisson mean far above it changes no
    # output value and keeps absurd exposures from overflowing numpy's Poisson sampler.
    mean_total = np.minimum(mean_e + ambient_e, 100.0 * settings.full_well_e)
    electrons = shot_rng.poisson(mean_total).astype(np.float64)
    np.minimum(electrons, settings.full_well_e, out=electrons)
    if settings.read_noise_e > 0:
        electrons += read_rng.normal(0.0, settings.read_noise_e, size=electrons.shape)
    return _to_counts(electrons, settings)


def expose(
    laser_radiance: np.ndarray,
    ambient_radiance: np.ndarray | float,
    settings: SensorSettings,
    seed: int | None = None,
) -> np.ndarray:
    """Expose radiance maps and read out a noisy digital frame.

    Parameters
    ----------
    laser_radiance, ambient_radiance : (H, W) float, W/(mm^2 sr)
        Laser (coherent, speckled) and ambient components; ambient may be a scalar.
    settings : SensorSettings
    seed : int or None
        Overrides ``settings.seed`` when given.

    Returns
    -------
    (H, W) uint8 or uint16 counts
    """
    _check_settings(settings, "expose")
    laser, ambient = _check_components(laser_radiance, ambient_radiance, "expose")
    k = electrons_per_radiance(settings)
    return apply_electrons(laser * k, ambient * k, settings, seed=seed)


def expected_counts_from_electrons(
    laser_e: np.ndarray, ambient_e: np.ndarray | float, settings: SensorSettings
) -> np.ndarray:
    """Noise-free counts for mean electrons: full-well clip, gain, black level, ADC clip, no rounding.

    Returns
    -------
    (H, W) float64 counts in ``[0, full_scale]``; ``>= full_scale`` marks saturated pixels.
    """
    _check_settings(settings, "expected_counts_from_electrons")
    laser_e, ambient_e = _check_components(laser_e, ambient_e, "expected_counts_from_electrons")
    electrons = np.minimum(laser_e + ambient_e, settings.full_well_e)
    counts = settings.black_level_counts + gain_counts_per_e(settings) * electrons
    return np.clip(counts, 0.0, float(full_scale(settings)))


def expected_counts(
    laser_radiance: np.ndarray, ambient_radiance: np.ndarray | float, settings: SensorSettings
) -> np.ndarray:
    """Noise-free counts for radiance maps (W/(mm^2 sr)); see :func:`expected_counts_from_electrons`.

    Returns
    -------
    (H, W) float64 counts, used for ground-truth saturation flags.
    """
    _check_settings(settings, "expected_counts")
    laser, ambient = _check_components(laser_radiance, ambient_radiance, "expected_counts")
    k = electrons_per_radiance(settings)
    return expected_counts_from_electrons(laser * k, ambient * k, settings)
