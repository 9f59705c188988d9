"""Synthetic laser-line frames: the one generator behind the extractor tests, the property and
contract stress tests, the speed benchmark, the perf harness and the runner's plugin probe.

Row coordinates have pixel centres at integers. A line is a Gaussian across rows whose centre
varies per column. ``pixel_integrated`` images hold the mean of the Gaussian over each pixel's row
extent ``[r - 0.5, r + 0.5]`` (what a renderer and a real sensor deliver); point-sampled images hold
its value at the pixel centre (the model under which log-parabola estimators are exact). Both are
symmetric about the centre, so a symmetric estimator must return it; deviations are estimator bias.
numpy and scipy only.
"""

from __future__ import annotations

import dataclasses

import numpy as np


def gaussian_line(
    centre: np.ndarray,
    sigma: float | np.ndarray,
    *,
    height: int = 64,
    amplitude: float = 200.0,
    background: float = 0.0,
    pixel_integrated: bool = True,
) -> np.ndarray:
    """(height, W) float64 image of a Gaussian line, one column per entry of ``centre``.

    Parameters
    ----------
    centre : (W,) float
        Line row per column, px.
    sigma : float or (W,) float
        Gaussian std across the line, px.
    amplitude, background : float
        Peak above background and background, in image units (counts).
    pixel_integrated : bool
        Mean over each pixel's rows (True) or the value at the pixel centre (False).
    """
    centre = np.asarray(centre, dtype=np.float64)[None, :]
    sigma = np.broadcast_to(np.asarray(sigma, dtype=np.float64), centre.shape[1:])[None, :]
    r = np.arange(height, dtype=np.float64)[:, None]
    if pixel_integrated:
        from scipy.special import erf  # here, not at import: the runner's probe needs no scipy

        s = sigma * np.sqrt(2.0)
        # Mean over the pixel of a unit-peak Gaussian: sqrt(pi/2) sigma [erf(b) - erf(a)].
        prof = np.sqrt(np.pi / 2.0) * sigma * (erf((r + 0.5 - centre) / s) - erf((r - 0.5 - centre) / s))
    else:
        prof = np.exp(-0.5 * ((r - centre) / sigma) ** 2)
    return background + amplitude * prof


def phases(n: int = 21, base: float = 30.0) -> np.ndarray:
    """(n,) centres ``base + phase`` with subpixel phases evenly covering [-0.5, 0.5] px."""
    return base + np.linspace(-0.5, 0.5, n)


# ------------------------------------------------------------------ parametrised frames (stress)

DTYPES = ("uint8", "uint16", "float32")
#: Full scale of each dtype for the synthetic lines (float32 images use the uint16 range).
FULL_SCALE = {"uint8": 255.0, "uint16": 65535.0, "float32": 65535.0}


@dataclasses.dataclass(frozen=True)
class LineSpec:
    """Parameters of one synthetic frame.

    Attributes
    ----------
    height, width : int
        Frame size, px.
    centre : float
        Line row at the middle column, px.
    slope : float
        Row change per column (px/px); keeps every column's line distinct.
    sigma : float
        Gaussian std across the line, px.
    amplitude, background : float
        Peak height above background and background level, as fractions (0..1) of the dtype's
        full scale.
    noise : float
        Noise std as a fraction of the amplitude (0 = noise-free).
    dtype : str
        One of ``DTYPES``.
    seed : int
        Noise seed.
    """

    height: int
    width: int
    centre: float
    slope: float
    sigma: float
    amplitude: float
    background: float
    noise: float
    dtype: str
    seed: int = 0

    def centres(self) -> np.ndarray:
        """(W,) float64 true line row per column."""
        return self.centre + self.slope * (np.arange(self.width) - (self.width - 1) / 2)


def line_frame(spec: LineSpec) -> tuple[np.ndarray, float]:
    """The pixel-integrated frame of ``spec`` and its background value (in the frame's units).

    Returns
    -------
    frame : (H, W) uint8, uint16 or float32
        Rounded and clipped to the dtype's range for integer images.
    background : float
        The exact background value (what padding rows must hold).
    """
    scale = FULL_SCALE[spec.dtype]
    amp = spec.amplitude * scale
    bg = spec.background * scale
    img = gaussian_line(spec.centres(), spec.sigma, height=spec.height, amplitude=amp, background=bg)
    if spec.noise > 0:
        img = img + np.random.default_rng(spec.seed).normal(0.0, spec.noise * amp, img.shape)
    if spec.dtype == "float32":
        return img.astype(np.float32), float(np.float32(bg))
    bg_int = float(np.clip(np.rint(bg), 0, scale))
    return np.clip(np.rint(img), 0, scale).astype(spec.dtype), bg_int


def shift_rows(frame: np.ndarray, k: int, fill: float) -> np.ndarray:
    """Move the content down by ``k`` rows (up for k < 0), padding with ``fill`` (no wrap)."""
    out = np.full_like(frame, fill)
    h = frame.shape[0]
    if k >= 0:
        out[k:] = frame[: h - k]
    else:
        out[: h + k] = frame[-k:]
    return out


# ---------------------------------------------------------------- the speed frame, the probe frame

#: Geometry and line model of the speed benchmark's frame.
SPEED_HEIGHT, SPEED_WIDTH = 480, 640
SPEED_SIGMA = 2.0  # px
SPEED_PEAK = 220.0  # counts
SPEED_BACKGROUND = 30.0  # counts
SPEED_NOISE = 3.0  # counts


def speed_centres() -> np.ndarray:
    """(640,) true rows of the speed frame: a gently curved line."""
    cols = np.arange(SPEED_WIDTH)
    return SPEED_HEIGHT / 2 + 40.0 * np.sin(cols / 90.0) + 0.37


def speed_frame(seed: int = 0) -> np.ndarray:
    """(480, 640) uint8: the speed benchmark's line (sigma 2 px, peak 220) on 30 counts + noise."""
    rng = np.random.default_rng(seed)
    clean = gaussian_line(
        speed_centres(),
        SPEED_SIGMA,
        height=SPEED_HEIGHT,
        amplitude=SPEED_PEAK - SPEED_BACKGROUND,
        background=SPEED_BACKGROUND,
        pixel_integrated=False,
    )
    frame = clean + rng.normal(0.0, SPEED_NOISE, (SPEED_HEIGHT, SPEED_WIDTH))
    return np.clip(np.rint(frame), 0, 255).astype(np.uint8)


def probe_frame() -> np.ndarray:
    """(16, 32) uint8 tiny frame the runner probes plugins with: line near row 7.3 (slowly
    varying), sigma 1.5 px, peak ~200 counts on background 5."""
    centre = 7.3 + 0.02 * np.arange(32, dtype=np.float64)
    frame = gaussian_line(centre, 1.5, height=16, amplitude=195.0, background=5.0, pixel_integrated=False)
    return np.rint(frame).astype(np.uint8)
