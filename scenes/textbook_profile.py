"""Analytic textbook laser-line frame (no Mitsuba): a prism and a bump on a belt.

The frame, 640 x 480 px, 8-bit:

* belt baseline at row 360; a height h (mm) images at row ``360 - 0.8 h`` (k = 0.8 px/mm), and
  columns are 1.25 mm apart (the same 0.8 px/mm scale), x = 0 at the image centre (col 319.5);
* a triangular prism 50 mm tall over columns 140..300 (apex at column 220, row 320);
* a circular-arc bump 30 mm tall over columns 380..540 (chord 200 mm, radius ~181.7 mm);
* the line's cross-section in each column is a Gaussian in row, sigma 2 px, peaking at ``peak``
  = 220 counts *including* the uniform ambient background of 30 counts (amplitude 190), integrated
  over each pixel's row extent so the true centre is unbiased for extractors (the sampled maximum
  is ~1 % below the analytic peak);
* a specular plateau: over 49 columns (196..244) at the prism apex the amplitude is 4x (~790
  counts), far above full scale, so the line is a clipped plateau several rows tall;
* a laser shadow: 37 columns (256..292) on the prism's lower-right slope carry no line;
* multiplicative speckle on the laser component, Poisson shot noise, read noise and 8-bit
  clipping, all through :func:`bench.model.sensor.apply_electrons` (the sensor model of the Mitsuba path).

Intensities are set in counts and converted to expected electrons with the sensor gain; the
``radiance.exr`` written by :func:`write_outputs` holds the matching radiance in W/(mm^2 sr) (via
:func:`bench.model.sensor.electrons_per_radiance`) so the frame can be re-exposed like a rendered one.
The true row of a column is the analytic profile at the column centre (no averaging across the
pixel's column extent).
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

import numpy as np
from scipy.special import ndtr

from bench.fileio import write_exr, write_json, write_png
from bench.model.calibration import Calibration
from bench.model.sensor import (
    SensorSettings,
    apply_electrons,
    electrons_per_radiance,
    expected_counts_from_electrons,
    full_scale,
    gain_counts_per_e,
)
from bench.model.truthtable import TruthTable

__all__ = [
    "SCENE_KIND",
    "SCENE_NAME",
    "TextbookFrame",
    "pixel_integrated_gaussian",
    "profile_height_mm",
    "render",
    "true_rows",
    "write_outputs",
]

SCENE_KIND = "analytic"
SCENE_NAME = "textbook_profile"
GENERATOR_VERSION = "1"

HEIGHT_PX, WIDTH_PX = 480, 640
BASELINE_ROW = 360.0
PX_PER_MM = 0.8
MM_PER_COL = 1.0 / PX_PER_MM
CENTER_COL = (WIDTH_PX - 1) / 2.0

PRISM_COLS = (140, 300)  # base extent, apex midway
PRISM_HEIGHT_MM = 50.0
BUMP_COLS = (380, 540)  # chord extent
BUMP_HEIGHT_MM = 30.0
PLATEAU_COLS = (196, 245)  # half-open: 49 columns around the apex (col 220)
PLATEAU_GAIN = 4.0  # amplitude factor on the plateau: 30 + 4 x 190 >> 255
SHADOW_COLS = (256, 293)  # half-open: 37 columns on the lower-right slope

#: Sensor of the textbook frame. The gain puts full scale (255) at 10 000 e- while the well holds
#: 12 000 e-, so clipping happens in the ADC and the plateau reads a flat 255. Grain ~2.95 px.
TEXTBOOK_SENSOR = SensorSettings(
    exposure_time_us=1000.0,
    quantum_efficiency=0.6,
    pixel_pitch_um=4.8,
    f_number=8.0,
    wavelength_nm=660.0,
    full_well_e=12_000.0,
    read_noise_e=10.0,
    gain_counts_per_e=255.0 / 10_000.0,
    black_level_counts=0.0,
    bits=8,
    speckle_contrast=0.1,
    magnification=0.1,
    seed=0,
)


@dataclasses.dataclass
class TextbookFrame:
    """One rendered textbook frame and its ground truth.

    Attributes
    ----------
    frame : (480, 640) uint8
        Digital frame, counts.
    laser_e, ambient_e : (480, 640) float64
        Expected (noise- and speckle-free) electrons of the laser and ambient components.
    expected : (480, 640) float64
        Noise-free counts (gain and clipping applied, no rounding).
    truth : TruthTable
        One crossing per column: true row (px), height (mm), state, saturated flag.
    calibration : Calibration
        ``Calibration.linear(319.5, 1.25, 360, 0.8)``: height = (360 - row) / 0.8 mm.
    settings : SensorSettings
        Sensor used (speckle contrast and seed as rendered).
    meta : dict
        Scene name, kind, seed, generator version, parameters and geometry.
    """

    frame: np.ndarray
    laser_e: np.ndarray
    ambient_e: np.ndarray
    expected: np.ndarray
    truth: TruthTable
    calibration: Calibration
    settings: SensorSettings
    meta: dict[str, Any]


def profile_height_mm(cols: np.ndarray) -> np.ndarray:
    """Analytic surface height (mm above the belt) at image columns.

    Parameters
    ----------
    cols : (N,) float
        Column positions, px.

    Returns
    -------
    (N,) float64 height, mm (0 on the belt).
    """
    c = np.asarray(cols, dtype=np.float64)
    height = np.zeros(c.shape)
    lo, hi = PRISM_COLS
    half = (hi - lo) / 2.0
    prism = (c >= lo) & (c <= hi)
    height[prism] = PRISM_HEIGHT_MM * (1.0 - np.abs(c[prism] - (lo + half)) / half)
    lo, hi = BUMP_COLS
    half_chord_mm = (hi - lo) / 2.0 * MM_PER_COL
    radius = (half_chord_mm**2 + BUMP_HEIGHT_MM**2) / (2.0 * BUMP_HEIGHT_MM)
    dx_mm = (c - (lo + hi) / 2.0) * MM_PER_COL
    bump = np.abs(dx_mm) <= half_chord_mm
    height[bump] = np.sqrt(radius**2 - dx_mm[bump] ** 2) - (radius - BUMP_HEIGHT_MM)
    return height


def true_rows(cols: np.ndarray) -> np.ndarray:
    """True line row (px) at columns: ``360 - 0.8 * profile_height_mm(cols)``."""
    return BASELINE_ROW - PX_PER_MM * profile_height_mm(cols)


def _pixel_integrated_gaussian(centres: np.ndarray, sigma_px: float) -> np.ndarray:
    """(H, W) mean of a unit-amplitude Gaussian over each pixel's row extent [r - 0.5, r + 0.5]."""
    edges = np.arange(HEIGHT_PX + 1, dtype=np.float64)[:, None] - 0.5  # (H+1, 1)
    cdf = ndtr((edges - centres[None, :]) / sigma_px)  # (H+1, W)
    return np.sqrt(2.0 * np.pi) * sigma_px * np.diff(cdf, axis=0)


#: Public name of the line cross-section, for generators built on this frame (the chapter's scan).
pixel_integrated_gaussian = _pixel_integrated_gaussian


def render(
    seed: int = 0,
    *,
    peak: float = 220.0,
    background: float = 30.0,
    sigma_px: float = 2.0,
    speckle_contrast: float = TEXTBOOK_SENSOR.speckle_contrast,
    noise: bool = True,
) -> TextbookFrame:
    """Render the textbook frame.

    Parameters
    ----------
    seed : int
        Noise and speckle seed (>= 0).
    peak : float
        Analytic peak level of the line, counts, background included (> background); the
        amplitude ``peak - background`` is 4x on the specular plateau.
    background : float
        Uniform ambient level, counts (>= 0).
    sigma_px : float
        Gaussian sigma of the line cross-section, px (> 0).
    speckle_contrast : float
        Speckle contrast of the laser component, 0..1.
    noise : bool
        False: the frame is the rounded noise-free image (no speckle, shot or read noise).

    Returns
    -------
    TextbookFrame
    """
    for name, value, ok in (
        ("background", background, background >= 0),
        ("peak", peak, peak > background),
        ("sigma_px", sigma_px, sigma_px > 0),
        ("speckle_contrast", speckle_contrast, 0 <= speckle_contrast <= 1),
    ):
        if not np.isfinite(value) or not ok:
            raise ValueError(f"render: {name} out of range, got {value!r}")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"render: seed must be an int >= 0, got {seed!r}")

    settings = dataclasses.replace(TEXTBOOK_SENSOR, speckle_contrast=float(speckle_contrast), seed=int(seed))
    gain = gain_counts_per_e(settings)
    cols = np.arange(WIDTH_PX)
    rows = true_rows(cols)
    height = profile_height_mm(cols)

    amplitude = np.full(WIDTH_PX, float(peak) - float(background))
    amplitude[PLATEAU_COLS[0] : PLATEAU_COLS[1]] *= PLATEAU_GAIN
    amplitude[SHADOW_COLS[0] : SHADOW_COLS[1]] = 0.0
    laser_counts = _pixel_integrated_gaussian(rows, float(sigma_px)) * amplitude[None, :]
    laser_e = laser_counts / gain
    ambient_e = np.full((HEIGHT_PX, WIDTH_PX), float(background) / gain)

    expected = expected_counts_from_electrons(laser_e, ambient_e, settings)
    if noise:
        frame = apply_electrons(laser_e, ambient_e, settings, seed=int(seed))
    else:
        frame = np.clip(np.rint(expected), 0, full_scale(settings)).astype(np.uint8)

    state = np.full(WIDTH_PX, "valid", dtype="<U12")
    state[SHADOW_COLS[0] : SHADOW_COLS[1]] = "laser_shadow"
    # Saturated: the noise-free column maximum reaches full scale (only valid columns are flagged).
    saturated = (expected.max(axis=0) >= full_scale(settings)) & (state == "valid")
    truth = TruthTable.from_columns(rows, height, state, saturated)
    calibration = Calibration.linear(CENTER_COL, MM_PER_COL, BASELINE_ROW, PX_PER_MM)

    meta = {
        "scene": SCENE_NAME,
        "kind": SCENE_KIND,
        "seed": int(seed),
        "generator": "scenes.textbook_profile",
        "generator_version": GENERATOR_VERSION,
        "image_size": [WIDTH_PX, HEIGHT_PX],
        "parameters": {
            "peak_counts": float(peak),
            "background_counts": float(background),
            "sigma_px": float(sigma_px),
            "speckle_contrast": float(speckle_contrast),
            "noise": bool(noise),
            "plateau_gain": PLATEAU_GAIN,
        },
        "geometry": {
            "baseline_row": BASELINE_ROW,
            "px_per_mm": PX_PER_MM,
            "mm_per_col": MM_PER_COL,
            "center_col": CENTER_COL,
            "prism_cols": list(PRISM_COLS),
            "prism_height_mm": PRISM_HEIGHT_MM,
            "bump_cols": list(BUMP_COLS),
            "bump_height_mm": BUMP_HEIGHT_MM,
            "plateau_cols_half_open": list(PLATEAU_COLS),
            "shadow_cols_half_open": list(SHADOW_COLS),
        },
        "sensor": dataclasses.asdict(settings),
        "radiance_units": "W/(mm^2 sr)",
    }
    return TextbookFrame(
        frame=frame,
        laser_e=laser_e,
        ambient_e=ambient_e,
        expected=expected,
        truth=truth,
        calibration=calibration,
        settings=settings,
        meta=meta,
    )


def write_outputs(frame: TextbookFrame, out_dir: str | os.PathLike) -> dict[str, Path]:
    """Write the files a rendered scene produces, each atomically.

    ``frame.png`` (8-bit counts), ``truth.csv``, ``calibration.json``, ``meta.json`` and
    ``radiance.exr`` (float32 channels ``laser`` and ``ambient``, noise-free, W/(mm^2 sr)).

    Returns
    -------
    dict of str -> Path
        File name -> written path.
    """
    if not isinstance(frame, TextbookFrame):
        raise ValueError(f"write_outputs: frame must be a TextbookFrame, got {type(frame).__name__}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    per_radiance = electrons_per_radiance(frame.settings)
    return {
        "frame.png": write_png(out / "frame.png", frame.frame),
        "truth.csv": frame.truth.write(out / "truth.csv"),
        "calibration.json": write_json(out / "calibration.json", frame.calibration.to_json()),
        "meta.json": write_json(out / "meta.json", frame.meta),
        "radiance.exr": write_exr(
            out / "radiance.exr",
            {
                "laser": (frame.laser_e / per_radiance).astype(np.float32),
                "ambient": (frame.ambient_e / per_radiance).astype(np.float32),
            },
        ),
    }
